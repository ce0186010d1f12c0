"""The one reader of checkpoints, bundles and weights files: what it refuses and how it says so, and
that nothing else in dfgat opens such a file."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

from dfgat.checkpoints import CheckpointError, build_recorded, read_checkpoint, require_keys

SRC = Path(__file__).resolve().parents[1] / "src" / "dfgat"


class RunsCode:
    """A pickle that would run a shell command when loaded by the full unpickler."""

    def __reduce__(self):
        import os

        return os.system, ("echo this should never run",)


def test_a_missing_truncated_or_code_running_file_is_refused_by_name(tmp_path):
    with pytest.raises(CheckpointError, match=r"gone\.ckpt: no such backbone checkpoint"):
        read_checkpoint(tmp_path / "gone.ckpt", "backbone checkpoint")
    (tmp_path / "cut.ckpt").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(CheckpointError, match=r"cut\.ckpt: not a readable checkpoint \("):
        read_checkpoint(tmp_path / "cut.ckpt")
    torch.save({"state_dict": {}, "payload": RunsCode()}, tmp_path / "evil.ckpt")
    with pytest.raises(
        CheckpointError, match=r"evil\.ckpt: refused: it holds a pickled Python object \(\w+\.system\)"
    ):
        read_checkpoint(tmp_path / "evil.ckpt")
    torch.save({"state_dict": {"w": torch.ones(2)}}, tmp_path / "fine.ckpt")
    assert torch.equal(read_checkpoint(tmp_path / "fine.ckpt")["state_dict"]["w"], torch.ones(2))


def test_what_a_file_holds_is_checked_with_the_same_error():
    with pytest.raises(CheckpointError, match=r"x\.pt: holds a list, not a bundle"):
        require_keys("x.pt", [], ("a",), "bundle")
    with pytest.raises(CheckpointError, match=r"x\.pt: this bundle lacks \['b'\] \(it holds \['a'\]\)"):
        require_keys("x.pt", {"a": 1}, ("a", "b"), "bundle")
    with pytest.raises(CheckpointError, match=r"x\.pt: its config is not valid .* it records \{'c': 1\}"):
        build_recorded("x.pt", lambda a: a, {"c": 1}, "config")
    with pytest.raises(CheckpointError, match=r"x\.pt: its config is a int, expected a mapping"):
        build_recorded("x.pt", lambda a: a, 3, "config")


def test_one_function_reads_checkpoint_files_and_models_read_no_file():
    """torch.load is called in read_checkpoint alone; the networks are built from what it returned."""
    loads = [
        f"{path.relative_to(SRC)}:{number}"
        for path in sorted(SRC.rglob("*.py"))
        for number, line in enumerate(path.read_text().splitlines(), 1)
        if "torch.load(" in line
    ]
    assert len(loads) == 1 and loads[0].startswith("checkpoints.py:"), loads
    reading = re.compile(r"read_checkpoint\(|torch\.load\(|np\.load\(|open\(|\.read_bytes\(|\.read_text\(")
    in_models = [
        f"{path.name}: {line.strip()}"
        for path in sorted((SRC / "models").rglob("*.py"))
        for line in path.read_text().splitlines()
        if reading.search(line)
    ]
    assert in_models == []
