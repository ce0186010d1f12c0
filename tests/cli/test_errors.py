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


# ---------------------------------------------------------------------------------------------
# what Hydra refuses before the job runs, and a refused run leaving its folder as it was


@pytest.mark.parametrize(
    ("command", "override", "expected"),
    [
        (
            "dfgat-eval",
            "num_pair=2",
            "num_pair=2: the eval config has no key or group 'num_pair' (did you mean num_pairs?)",
        ),
        ("dfgat-eval", "settings.icp_distanc=1", "(did you mean settings.icp_distance"),
        (
            "dfgat-eval",
            "protocol=standrd",
            "protocol=standrd: no such option in the config group protocol (did you mean protocol=standard?)",
        ),
        (
            "dfgat-synth",
            "sensor=hdl65",
            "sensor=hdl65: no such option in the config group sensor (did you mean sensor=hdl64?)",
        ),
        ("dfgat-pairs", "num_workers=[", "num_workers=[: not an override Hydra can read"),
        (
            "dfgat-eval",
            "hydra.run.dir=/dev/null/run",
            "Not a directory: '/dev/null/run' (while setting up the run folder",
        ),
    ],
)
def test_hydra_refusals_are_one_line_with_exit_status_2(command, override, expected, tmp_path):
    """Before: Hydra's 6-17 lines and exit status 1, a traceback for a run folder it cannot make."""
    refused = run(command, override, cwd=tmp_path)
    assert refused.returncode == 2, refused.stderr
    assert refused.stderr.startswith(f"{command}: error: ") and refused.stderr.count("\n") == 1, (
        refused.stderr
    )
    assert expected in refused.stderr
    assert not list(tmp_path.iterdir())  # nothing made, not even a run folder


@pytest.mark.parametrize(
    ("command", "group", "option"),
    [("dfgat-eval", "data", "data=mine"), ("dfgat-recipe", "recipe", "recipe=mine")],
)
def test_a_user_config_that_is_not_yaml_is_one_line_naming_file_and_line(
    command, group, option, tmp_path, monkeypatch
):
    """Hydra lets PyYAML's error through (about 70 lines of traceback before, 106 from dfgat-recipe)."""
    configs = tmp_path / "configs" / group
    configs.mkdir(parents=True)
    (configs / "mine.yaml").write_text("name: mine\n  root: [1, 2\nsplits: : :\n")
    monkeypatch.setenv("DFGAT_CONFIG_DIR", str(tmp_path / "configs"))
    refused = run(command, option, f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1, refused.stderr
    assert (
        f'a config file is not valid YAML: mapping values are not allowed here in "{configs / "mine.yaml"}", line 2'
        in (refused.stderr)
    )
    assert not (tmp_path / "run").exists()


def test_hydra_full_error_still_gives_the_traceback_and_help_still_works(tmp_path):
    env = {**os.environ, "HYDRA_FULL_ERROR": "1"}
    full = subprocess.run(
        [str(BIN / "dfgat-eval"), "num_pair=2"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
    )
    assert full.returncode == 1 and "Traceback" in full.stderr and "ConfigCompositionException" in full.stderr
    shown = run("dfgat-eval", "--cfg", "job", "num_pairs=3", cwd=tmp_path)
    assert shown.returncode == 0 and "num_pairs: 3" in shown.stdout
    helped = run("dfgat-eval", "--help", cwd=tmp_path)
    assert helped.returncode == 0 and "dfgat-eval: the registration benchmark" in helped.stdout


@pytest.fixture(scope="module")
def one_drive(tmp_path_factory) -> list[str]:
    """Twelve synthetic scans of sequence 10 and their pair lists (one test pair): the overrides of a
    dfgat-eval on them."""
    from dfgat.data.pairs import PairProtocol, build_pair_lists
    from dfgat.data.synthetic.generate import generate_dataset
    from helpers.configs import compose_config

    root = tmp_path_factory.mktemp("one_drive")
    synth = compose_config("synth", ["data=synthetic_mini"])
    generate_dataset(
        root=root / "data",
        sequences=[10],
        frames_per_sequence=12,
        seed=int(synth.data.generator.seed),
        sensor_cfg=OmegaConf.to_container(synth.sensor, resolve=True),
        scene_cfg=OmegaConf.to_container(synth.data.generator.scene, resolve=True),
        motion_skew=False,
        progress=False,
    )
    overrides = [
        "data=synthetic_mini",
        f"data.root={root / 'data'}",
        f"paths.pairs_dir={root / 'pairs'}",
        "protocol.splits={train:[10],val:[10],test:[10]}",
        "torch_threads=1",
    ]
    protocol = compose_config("eval", overrides).protocol
    build_pair_lists(
        root / "data",
        PairProtocol.from_config(OmegaConf.to_container(protocol, resolve=True)),
        root / "pairs",
        num_workers=1,
        progress=False,
        splits=["test"],
    )
    return overrides


def folder_bytes(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_refused_eval_leaves_the_run_folder_byte_identical(one_drive, tmp_path):
    """Before: Hydra rewrote .hydra/overrides.yaml before the settings were checked, so the finished
    run was then reported under the refused run's settings."""
    from dfgat.data.folder_lock import folder_lock

    folder = tmp_path / "run"
    done = run("dfgat-eval", *one_drive, "methods=[icp_identity]", f"hydra.run.dir={folder}", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "methods=[icp_identity]" in (folder / ".hydra" / "overrides.yaml").read_text()
    before = folder_bytes(folder)
    assert {".hydra/config.yaml", ".hydra/hydra.yaml", "records.jsonl", "summary.json"} <= set(before)
    other = run("dfgat-eval", *one_drive, "methods=[dfgat]", f"hydra.run.dir={folder}", cwd=tmp_path)
    assert other.returncode == 2 and "other settings" in other.stderr and other.stderr.count("\n") == 1
    assert folder_bytes(folder) == before
    with folder_lock(folder, "a test"):
        before = folder_bytes(folder)
        busy = run(
            "dfgat-eval", *one_drive, "methods=[icp_identity]", f"hydra.run.dir={folder}", cwd=tmp_path
        )
        assert busy.returncode == 2 and "in use by a test" in busy.stderr, busy.stderr
        assert folder_bytes(folder) == before


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        (
            "data.generator.frames_per_sequence=-3",
            "data.generator.frames_per_sequence=-3: expected a whole number",
        ),
        ("data.sequences=[-1]", "data.sequences=[-1]: -1 is not a sequence number"),
        ("data.sequences=[10,10]", "data.sequences=[10, 10]: a sequence is named twice"),
    ],
)
def test_synth_checks_its_request_before_writing(override, expected, one_drive, tmp_path):
    """Before: "negative dimensions are not allowed" and a dataset.json recording -3 frames; a
    sequences/-1/ folder. Here over an existing dataset, which stays as it was, and into a new root."""
    existing = Path(next(o for o in one_drive if o.startswith("data.root=")).split("=", 1)[1])
    before = folder_bytes(existing)
    for root in (existing, tmp_path / "new"):
        refused = run("dfgat-synth", "data=synthetic_mini", f"data.root={root}", override, cwd=tmp_path)
        assert refused.returncode == 2 and refused.stderr.count("\n") == 1, refused.stderr
        assert refused.stderr.startswith("dfgat-synth: error: ") and expected in refused.stderr
    assert folder_bytes(existing) == before and not (tmp_path / "new").exists()
