"""undone_on_error: a refused run's writes into its folder are undone, a killed run's kept."""

from __future__ import annotations

import pytest

from dfgat.files.undo import folder_undone_on_error, undone_on_error
from helpers.paths import every_file


def test_a_refused_run_leaves_an_existing_folder_byte_identical(tmp_path):
    folder = tmp_path / "out"
    (folder / "kept").mkdir(parents=True)
    (folder / "manifest.json").write_text('{"complete": true}')
    (folder / "kept" / "000000.bin").write_bytes(b"\1" * 300_000)  # larger than the bytes kept
    before = every_file(folder)
    with pytest.raises(ValueError, match="scan 3"):
        with folder_undone_on_error(folder, errors=(ValueError,)):
            (folder / "manifest.json").write_text('{"complete": false}')
            (folder / "new" / "deep").mkdir(parents=True)
            (folder / "new" / "deep" / "000001.bin").write_bytes(b"\2")
            (folder / "kept" / "000002.bin").write_bytes(b"\3")
            raise ValueError("scan 3: refused")
    assert every_file(folder) == before
    assert not (folder / "new").exists()


def test_a_folder_made_by_a_refused_run_is_removed_and_other_errors_keep_the_work(tmp_path):
    @undone_on_error("out", errors=(ValueError,))
    def run(out, error):
        (out / "sub").mkdir(parents=True)
        (out / "sub" / "scan.bin").write_bytes(b"\0")
        raise error

    with pytest.raises(ValueError):
        run(tmp_path / "made", ValueError("bad input"))
    assert not (tmp_path / "made").exists()
    with pytest.raises(KeyboardInterrupt):  # a kill: the work stays, to resume
        run(tmp_path / "killed", KeyboardInterrupt())
    assert (tmp_path / "killed" / "sub" / "scan.bin").is_file()
