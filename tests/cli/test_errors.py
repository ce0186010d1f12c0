"""Bad input on the command line: one line that names the value or file and what was expected, exit
status 2, no traceback, and nothing done before the arguments are checked."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from dfgat.cli.common import one_line, optional_count, reports_user_errors, required_value
from dfgat.data.folder_lock import FolderInUseError

BIN = Path(sys.executable).parent


def run(command: str, *overrides: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "HYDRA_FULL_ERROR": "0"}
    return subprocess.run(
        [str(BIN / command), *overrides], capture_output=True, text=True, cwd=cwd, env=env, timeout=120
    )


@pytest.mark.parametrize(
    ("error", "expected"),
    [
        (ValueError("num_pairs='abc': expected a positive whole number or null"), "num_pairs='abc'"),
        (
            PermissionError(errno.EACCES, "Permission denied", "/data/x.bin"),
            "Permission denied: '/data/x.bin'",
        ),
        (
            OSError(errno.ENOSPC, "No space left on device"),
            "No space left on device (errno 28) while writing",
        ),
        (FolderInUseError("run: in use by dfgat-eval (pid 7)"), "run: in use by dfgat-eval"),
    ],
)
def test_a_user_error_becomes_one_line_and_exit_status_2(error, expected, capsys, monkeypatch):
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)

    @reports_user_errors("dfgat-x")
    def task(cfg):
        raise error

    with pytest.raises(SystemExit) as stopped:
        task(OmegaConf.create({}))
    assert stopped.value.code == 2
    message = capsys.readouterr().err
    assert message.startswith("dfgat-x: error: ") and expected in message and message.count("\n") == 1


def test_a_bug_keeps_its_traceback():
    @reports_user_errors("dfgat-x")
    def task(cfg):
        raise TypeError("a bug")

    with pytest.raises(TypeError, match="a bug"):
        task(OmegaConf.create({}))


def test_counts_and_required_values_are_checked_by_name():
    cfg = OmegaConf.create({"num_pairs": "abc", "n": 3, "off": None, "neg": -2, "flag": True, "ckpt": "???"})
    with pytest.raises(ValueError, match="num_pairs='abc': expected a positive whole number or null"):
        optional_count(cfg, "num_pairs")
    assert optional_count(cfg, "n") == 3 and optional_count(cfg, "off") is None
    for key in ("neg", "flag"):
        with pytest.raises(ValueError, match=key):
            optional_count(cfg, key)
    with pytest.raises(ValueError, match="ckpt is not set: pass ckpt=X"):
        required_value(cfg, "ckpt", "pass ckpt=X")
    assert one_line(ValueError("a\n  b")) == "a b"


def test_commands_refuse_bad_arguments_before_any_work(tmp_path):
    """Before: `num_pairs=abc` failed with a traceback after reading the data; `dfgat-extract` without
    ckpt_path after reading the pair lists (here there are none: the argument is checked first)."""
    evaluated = run("dfgat-eval", "num_pairs=abc", "hydra.run.dir=run", cwd=tmp_path)
    assert evaluated.returncode == 2, evaluated.stderr
    assert "dfgat-eval: error: num_pairs='abc': expected a positive whole number or null" in evaluated.stderr
    assert "Traceback" not in evaluated.stderr
    assert not (tmp_path / "run" / "records.jsonl").exists()
    extracted = run("dfgat-extract", "hydra.run.dir=run2", cwd=tmp_path)
    assert extracted.returncode == 2 and "Traceback" not in extracted.stderr
    assert "dfgat-extract: error: ckpt_path is not set" in extracted.stderr
    missing = run("dfgat-pairs", "data.root=nowhere", "hydra.run.dir=run3", cwd=tmp_path)
    assert missing.returncode == 2 and "Traceback" not in missing.stderr
    assert "nowhere" in missing.stderr
