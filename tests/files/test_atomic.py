"""Output files are written whole or not at all, and a full disk names the file it could not write."""

from __future__ import annotations

import builtins
import errno

import numpy as np
import pytest

from dfgat.data.keypoint_cache import CacheEntry, KeypointCache
from dfgat.data.pairs import Pair, PairProtocol, write_pair_list
from dfgat.files.atomic import atomic_output, atomic_write_text
from dfgat.report.formats import write_rows


@pytest.fixture
def full_disk(monkeypatch):
    """Every file opened for writing from now on fails on write with ENOSPC (no file name)."""
    real_open = builtins.open

    class FullFile:
        def __init__(self, handle):
            self.handle = handle

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

        def __getattr__(self, name):
            return getattr(self.handle, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.handle.close()
            return False

    def fake_open(file, mode="r", *args, **kwargs):
        handle = real_open(file, mode, *args, **kwargs)
        return FullFile(handle) if any(m in mode for m in "wa") else handle

    monkeypatch.setattr(builtins, "open", fake_open)


def test_an_interrupted_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "table.csv"
    target.write_text("old\n")
    with pytest.raises(RuntimeError, match="stopped"):
        with atomic_output(target) as handle:
            handle.write("half of the new")
            raise RuntimeError("stopped")
    assert target.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["table.csv"]
    atomic_write_text(target, "new\n")
    assert target.read_text() == "new\n" and sorted(p.name for p in tmp_path.iterdir()) == ["table.csv"]


def test_a_full_disk_names_the_file_and_loses_nothing(tmp_path, full_disk):
    """Before: `[Errno 28] No space left on device` naming no file, and CSVs cut in half."""
    csv_path = tmp_path / "pairs.csv"
    csv_path.write_text("a\n1\n")
    with pytest.raises(OSError, match=r"could not write .*pairs\.csv \(No space left on device\)") as raised:
        write_rows(csv_path, [{"a": 2}])
    assert raised.value.errno == errno.ENOSPC and raised.value.filename == str(csv_path)
    assert csv_path.read_text() == "a\n1\n"

    protocol = PairProtocol(name="standard", splits={"test": [0]})
    with pytest.raises(OSError, match=r"could not write .*test\.tsv"):
        write_pair_list(tmp_path, protocol, "test", [Pair(0, 1, 0, 10.0, np.eye(4))], data="x")

    cache = KeypointCache(tmp_path / "cache", {"checkpoint_sha1": "x"})
    (tmp_path / "cache").mkdir()
    entry = CacheEntry(
        sequence=0,
        frame=1,
        heading=0,
        xyz=np.zeros((4, 3), np.float32),
        scores=np.zeros(4, np.float32),
        descriptors=np.zeros((4, 8), np.float32),
        fpfh=np.zeros((4, 33), np.float32),
        patches=np.zeros((4, 2, 3), np.float32),
        global_feature=np.zeros(8, np.float32),
        rotation=np.eye(4, dtype=np.float32),
    )
    with pytest.raises(OSError, match=r"could not write .*00_000001_h0\.npz"):
        cache.write(entry)
    assert not cache.has(0, 1, 0)
    assert [p.name for p in tmp_path.rglob("*tmp*")] == []


def test_csv_floats_keep_nine_digits_so_last_bit_noise_gives_the_same_file(tmp_path):
    """Open3D's parallel ICP varies in the last bits from run to run (1e-16..1e-11 relative)."""
    first = write_rows(tmp_path / "a.csv", [{"rte_cm": 704.1830916128941, "rre_deg": 0.07677054068345575}])
    second = write_rows(tmp_path / "b.csv", [{"rte_cm": 704.1830916128945, "rre_deg": 0.07677054067396084}])
    assert first.read_bytes() == second.read_bytes() == b"rte_cm,rre_deg\r\n704.183092,0.0767705407\r\n"
    nan = write_rows(tmp_path / "c.csv", [{"x": float("nan"), "n": 3, "name": "dfgat"}])
    assert nan.read_text().splitlines() == ["x,n,name", ",3,dfgat"]


def test_the_new_file_replaces_the_old_one_whole_and_a_reader_of_the_old_one_keeps_it(tmp_path):
    """The target is renamed onto, never rewritten in place: a reader that opened the earlier file
    still reads all of it after the write, and the target is a new file (its own inode)."""
    path = tmp_path / "summary.json"
    path.write_text("old content " * 1000)
    with path.open() as reader:
        inode = path.stat().st_ino
        atomic_write_text(path, "new")
        assert reader.read() == "old content " * 1000
    assert path.read_text() == "new" and path.stat().st_ino != inode


def test_two_writers_of_the_same_file_at_once_both_finish_and_one_whole_version_remains(tmp_path):
    # the ranks of a DDP run write the same run record at the same moment: each has its own temporary,
    # so neither renames the other's away (a shared `.NAME.tmp` failed with FileNotFoundError)
    target = tmp_path / "overrides.yaml"
    first = atomic_output(target, "w", encoding="utf-8")
    second = atomic_output(target, "w", encoding="utf-8")
    first_handle, second_handle = first.__enter__(), second.__enter__()
    first_handle.write("first\n")
    second_handle.write("second\n")
    first.__exit__(None, None, None)
    assert target.read_text() == "first\n"
    second.__exit__(None, None, None)
    assert target.read_text() == "second\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["overrides.yaml"]


def test_a_folder_of_files_appears_whole_or_not_at_all(tmp_path):
    from dfgat.files.atomic import folder_written_whole

    out = tmp_path / "report"
    with pytest.raises(RuntimeError):
        with folder_written_whole(out) as folder:
            (folder / "report.md").write_text("half")
            raise RuntimeError("killed midway")
    assert list(tmp_path.iterdir()) == []  # no folder, no temporary
    with folder_written_whole(out) as folder:
        (folder / "report.md").write_text("new")
        (folder / "table.csv").write_text("a,b\n")
        assert not out.exists()  # nothing appears before the whole set is written
    assert sorted(p.name for p in out.iterdir()) == ["report.md", "table.csv"]
    # an existing folder keeps the user's other files; an error midway changes none of its files
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OSError):
        with folder_written_whole(out) as folder:
            (folder / "report.md").write_text("newer")
            raise OSError(28, "No space left on device")
    assert (out / "report.md").read_text() == "new"
    with folder_written_whole(out) as folder:
        (folder / "report.md").write_text("newer")
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "report.md", "table.csv"]
    assert (out / "report.md").read_text() == "newer"
