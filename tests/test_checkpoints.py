"""The one reader of checkpoints, bundles and weights files: what it refuses and how it says so, and
that nothing else in dfgat opens such a file."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

from dfgat.checkpoints import (
    CheckpointError,
    Entry,
    build_recorded,
    check_entries,
    check_state_dict,
    read_checkpoint,
    require_keys,
)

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


def test_a_number_that_is_not_finite_is_refused_naming_the_entry():
    """An infinite size passes a lower bound (inf >= 0) and NaN fails no comparison at all: both are
    refused as not finite, before any bound is checked."""
    schema = {"voxel_size": Entry("number", low=0.0)}
    check_entries("x.pt", {"voxel_size": 0.3}, schema, where="inference.")
    for value in (float("inf"), float("-inf"), float("nan")):
        with pytest.raises(
            CheckpointError, match=r"x\.pt: entry inference\.voxel_size=\S+: expected a finite number"
        ):
            check_entries("x.pt", {"voxel_size": value}, schema, where="inference.")


def test_a_state_dict_that_does_not_fit_its_model_is_refused_by_parameter():
    """The state of another network (a parameter the model lacks, one it has missing, another shape)
    is refused naming the file and the parameters, before torch loads any (its own error is a
    multi-line RuntimeError that names neither the file nor the entry)."""
    model = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Linear(4, 2))
    state = dict(model.state_dict())
    check_state_dict("m.pt", "state_dict", state, model)
    wrong = {
        "has parameters its config does not 2.weight": {**state, "2.weight": torch.zeros(2, 2)},
        "lacks 1.bias": {k: v for k, v in state.items() if k != "1.bias"},
        r"has the shapes 0.weight \(4, 2\) for \(4, 3\)": {**state, "0.weight": torch.zeros(4, 2)},
    }
    for problem, tensors in wrong.items():
        with pytest.raises(
            CheckpointError, match=rf"m\.pt: entry state_dict {problem} \(the model its config"
        ):
            check_state_dict("m.pt", "state_dict", tensors, model)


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
