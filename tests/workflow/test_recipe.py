"""Recipes (dfgat-recipe): every shipped recipe composes and each of its steps is a valid job of its
command; a killed recipe resumes where it stopped, a finished step is skipped, a changed setting is
refused with one line before anything runs; the checkpoint a step hands on is chosen by its rule."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml
from omegaconf import OmegaConf

from dfgat.checkpoints import CheckpointError
from dfgat.data.pairs import PairProtocol
from dfgat.workflow.handover import chosen_checkpoint
from dfgat.workflow.recipe import STAGES, recipe_steps
from helpers.configs import CONFIG_DIR, compose_config
from helpers.matcher import PAIRS, tiny_overrides, write_fake_cache

# what each shipped recipe needs from its user
REQUIRED = {
    "finetune": ["data.scans=/scans", "data.drive=lab"],
    "matcher": ["backbone=src/dfgat/weights/dfgat_synthetic.pt"],
}
RECIPES = sorted(path.stem for path in (Path(CONFIG_DIR) / "recipe").glob("*.yaml"))


def compose_recipe(name: str, extra: list[str] | None = None):
    return compose_config("recipe", [f"recipe={name}", *REQUIRED.get(name, []), *(extra or [])])


@pytest.mark.parametrize("name", RECIPES)
def test_every_step_of_every_recipe_composes_as_its_command(name):
    """A typo in a recipe (a key, a group option) is found here, not an hour into a run."""
    steps = recipe_steps(compose_recipe(name))
    assert steps, name
    for step in steps:
        stage = STAGES[step.stage]
        if stage.config is None:
            continue
        handed_on = [f"{key}=/runs/{reference}.ckpt" for key, reference in step.checkpoints.items()]
        overrides = step.overrides
        if step.multirun:  # a sweep's job: the first value of each swept setting
            overrides = [o.split(",")[0] if "=" in o and "[" not in o else o for o in overrides]
        cfg = compose_config(stage.config, overrides + handed_on)
        assert cfg.task_name, (name, step.name)


def test_the_trainer_is_chosen_once_for_every_stage():
    steps = {step.name: step for step in recipe_steps(compose_recipe("demo_train", ["trainer=gpu"]))}
    assert "trainer=gpu" in steps["backbone"].overrides and "trainer=gpu" in steps["matcher"].overrides
    assert "device=cuda" in steps["extract"].overrides and "device=cuda" in steps["eval"].overrides
    assert not any(o.startswith(("trainer=", "device=")) for o in steps["synth"].overrides)
    on_cpu = {step.name: step for step in recipe_steps(compose_recipe("demo_train"))}
    assert not any(o.startswith(("trainer=", "device=")) for s in on_cpu.values() for o in s.overrides)


def test_the_dry_run_prints_each_command(capsys):
    from dfgat.cli.recipe import main

    assert main(["recipe=demo", "--dry-run", "runs=/tmp/demo_runs"]) == 0
    out = capsys.readouterr().out
    assert (
        "dfgat-synth data=synthetic_demo 'data.sequences=[8,9,10]' hydra.run.dir=/tmp/demo_runs/synth" in out
    )
    assert (
        "dfgat-eval data=synthetic_demo torch_threads=1 other_settings=set_aside hydra.run.dir=/tmp/demo_runs/eval"
        in out
    )


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["recipe=dmo"], "Could not find 'recipe/dmo'"),
        (["recipe=finetune"], "recipe 'finetune' needs data.drive, data.scans"),
        (["torch_thread=2"], "Could not override 'torch_thread'"),
        (["recipe=demo", "runs=/tmp/r", "+steps.synth.dir=/etc/x"], "dir='/etc/x': expected a folder name"),
        (["recipe=demo", "runs=/tmp/r", "+steps.synth.dir=../../x"], "inside the recipe's runs folder"),
    ],
)
def test_a_bad_recipe_setting_is_one_line_and_exit_2(overrides, message, capsys):
    from dfgat.cli.recipe import main

    assert main(overrides) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dfgat-recipe: error: ") and message in err and "\n" not in err


def test_a_step_name_that_leaves_the_runs_folder_is_refused(tmp_path):
    from dfgat.workflow.recipe import recipe_steps

    recipe = OmegaConf.create(
        {"name": "x", "runs": str(tmp_path), "steps": {"../outside": {"stage": "bundle", "out": "w.pt"}}}
    )
    with pytest.raises(
        ValueError, match=r"recipe step '../outside': dir='../outside': expected a folder name inside"
    ):
        recipe_steps(recipe)


# a recipe of one training step on the fake keypoint cache: seconds an epoch, so that it can be
# killed mid-run
EPOCHS = 40


@pytest.fixture()
def tiny_recipe(tmp_path) -> tuple[Path, dict]:
    """A folder of the user's own configs holding recipe/tiny.yaml (DFGAT_CONFIG_DIR puts it beside
    the shipped tree), and the environment that selects it."""
    protocol = PairProtocol.from_config(
        OmegaConf.to_container(compose_config("train").protocol, resolve=True)
    )
    fake_cache = write_fake_cache(tmp_path / "cache", protocol)
    config_dir = tmp_path / "conf"
    (config_dir / "recipe").mkdir(parents=True)
    recipe = {
        "name": "tiny",
        "runs": str(tmp_path / "runs"),
        "epochs": EPOCHS,
        "steps": {
            "matcher": {
                "stage": "train_matcher",
                "overrides": [
                    "experiment=demo",
                    *tiny_overrides(fake_cache),
                    "datamodule.batch_size=1",
                    "trainer.max_epochs=${epochs}",
                    "trainer.check_val_every_n_epoch=10",
                    "test=false",
                    "logger=csv",
                    "~callbacks.model_summary",
                    "~callbacks.match_pictures",
                ],
            }
        },
    }
    (config_dir / "recipe" / "tiny.yaml").write_text("# @package _global_\n" + yaml.safe_dump(recipe))
    env = dict(os.environ, DFGAT_CONFIG_DIR=str(config_dir), OMP_NUM_THREADS="1")
    return tmp_path / "runs", env


def run_recipe(env: dict, *overrides: str) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "dfgat.cli.recipe", "recipe=tiny", *overrides]
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)


def test_a_killed_recipe_resumes_skips_what_is_done_and_refuses_a_changed_setting(tiny_recipe):
    runs, env = tiny_recipe
    last = runs / "matcher" / "checkpoints" / "last.ckpt"
    process = subprocess.Popen(
        [sys.executable, "-m", "dfgat.cli.recipe", "recipe=tiny"],
        env=env,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 300
    while time.time() < deadline and not last.is_file():
        assert process.poll() is None, "the recipe ended before it could be killed"
        time.sleep(0.05)
    time.sleep(0.5)  # last.ckpt is written atomically; let the run go on a little past it
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    killed_at = torch.load(last, map_location="cpu", weights_only=True)["epoch"]
    assert killed_at < EPOCHS - 1, "the training finished before it was killed"

    resumed = run_recipe(env)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    overrides = yaml.safe_load((runs / "matcher" / ".hydra" / "overrides.yaml").read_text())
    assert f"ckpt_path={last}" in overrides, "the rerun did not resume from the killed run's last.ckpt"
    finished = torch.load(last, map_location="cpu", weights_only=True)
    steps_per_epoch = len(PAIRS["train"][1])
    assert finished["epoch"] == EPOCHS - 1 and finished["global_step"] == EPOCHS * steps_per_epoch

    again = run_recipe(env)
    assert again.returncode == 0 and "matcher (finished before, skipped)" in again.stdout
    assert torch.load(last, map_location="cpu", weights_only=True)["global_step"] == finished["global_step"]

    record = runs / ".recipe" / "matcher.json"
    before = record.read_text()
    changed = run_recipe(env, f"epochs={EPOCHS + 1}")
    lines = changed.stderr.strip().splitlines()
    assert changed.returncode == 2 and len(lines) == 1, changed.stderr
    assert "recipe step 'matcher' was made with other settings" in lines[0]
    assert f"trainer.max_epochs={EPOCHS}" in lines[0] and f"trainer.max_epochs={EPOCHS + 1}" in lines[0]
    assert record.read_text() == before

    # the handed-on checkpoint: by rule, never by listing the folder
    assert chosen_checkpoint(runs / "matcher", "last") == last
    best = chosen_checkpoint(runs / "matcher", "best")
    assert best.parent == last.parent and best.name.startswith("epoch_")
    assert (
        best.name
        == Path(
            next(
                s["best_model_path"]
                for k, s in finished["callbacks"].items()
                if k.startswith("ModelCheckpoint")
            )
        ).name
    )


def test_the_checkpoint_rule_is_named_and_a_missing_run_is_refused(tmp_path):
    with pytest.raises(ValueError, match="checkpoint rule 'newest': expected one of best, last"):
        chosen_checkpoint(tmp_path, "newest")
    with pytest.raises(CheckpointError, match=f"{tmp_path / 'checkpoints'}: no last.ckpt"):
        chosen_checkpoint(tmp_path, "best")


def test_a_recipe_step_record_keeps_an_environment_secret_out(tmp_path, monkeypatch):
    from dfgat.workflow.recipe import recipe_steps
    from dfgat.workflow.steps import check_settings, record_step

    monkeypatch.setenv("MY_TOKEN", "t0ken-value-123")
    recipe = OmegaConf.create(
        {
            "name": "x",
            "runs": str(tmp_path),
            "steps": {"eval": {"stage": "evaluate", "overrides": ["+token=${oc.env:MY_TOKEN}"]}},
        }
    )
    steps = recipe_steps(recipe)
    assert steps[0].overrides == ["+token=t0ken-value-123"]  # the job gets the value
    record_step(steps[0], done=True)
    text = steps[0].record.read_text()
    assert "t0ken-value-123" not in text and "+token=${oc.env:MY_TOKEN}" in text
    check_settings(steps)  # the record still matches the step it was made by


def test_the_job_a_recipe_step_runs_keeps_the_secret_out_of_its_records(tmp_path, monkeypatch):
    """The step's overrides hand the job the value (no interpolation left in the job's config): its
    config.yaml and .hydra/ used to keep the secret in plain text."""
    from dfgat.workflow import recipe as recipes
    from dfgat.workflow.job import save_run_info

    monkeypatch.setenv("MY_TOKEN", "t0ken-value-123")
    seen = []

    def record_the_job(cfg):
        from hydra.core.hydra_config import HydraConfig

        seen.append(cfg.token)
        save_run_info(cfg, HydraConfig.get().runtime.output_dir)

    monkeypatch.setitem(recipes.STAGES, "recorded", recipes.Stage(record_the_job, config="eval"))
    recipe = OmegaConf.create(
        {
            "name": "x",
            "runs": str(tmp_path / "runs"),
            "steps": {"eval": {"stage": "recorded", "overrides": ["+token=${oc.env:MY_TOKEN}"]}},
        }
    )
    recipes.run_recipe(recipe, str(CONFIG_DIR), echo=lambda line: None)
    assert seen == ["t0ken-value-123"]  # the job had the value
    written = [p for p in (tmp_path / "runs").rglob("*") if p.is_file()]
    assert {"config.yaml", "overrides.yaml", "hydra.yaml", "eval.json"} <= {p.name for p in written}
    leaks = [p.name for p in written if b"t0ken-value-123" in p.read_bytes()]
    assert not leaks, leaks
