"""Recipes: chains of dfgat stages composed by Hydra (conf/recipe.yaml, conf/recipe/<name>.yaml), run in
one process as resumable steps.

A recipe names its run folder (`runs`) and its steps, in order; each step runs one stage into
`runs/<step>` (or `runs/<dir>`; a step marked `shared: true` into the recipe's `shared` folder, for
data several runs reuse; a folder outside these, by '..' or an absolute path, is refused):

    steps:
      backbone:                                   # the step's name and, by default, its folder
        stage: train_backbone                     # a stage of STAGES
        overrides: [experiment=backbone_demo, data=synthetic_demo]   # the stage command's overrides
      extract:
        stage: extract
        overrides: [data=synthetic_demo, cache_name=demo_train]
        checkpoints: {ckpt_path: backbone/last}   # a setting given a checkpoint of an earlier step
      bundle:
        stage: bundle                             # a stage without a Hydra config: its options
        checkpoints: {backbone: backbone/last, matcher: matcher/best}
        out: ${runs}/weights.pt

Every step with a Hydra config is the same job its entry point runs (`dfgat-<command> <overrides>
hydra.run.dir=<folder>`): the same config, outputs, logs and journals. What the recipe adds:
- the device chosen once: `trainer=gpu` reaches every training stage, and extraction and evaluation
  run on `device` (cuda when the trainer is not the CPU one);
- the checkpoint a step hands on, chosen by a rule in code (dfgat.workflow.handover: best or last);
- resuming: a finished training or bundle step is skipped, a killed training run resumes from its
  last.ckpt, and the data and evaluation stages skip their own finished work (their manifests,
  fingerprints and journals);
- refusing a changed setting: each step folder records the settings it was made with
  (<runs>/.recipe/<step>.json), and a rerun whose step settings differ is refused before anything runs.
"""

from __future__ import annotations

import shlex
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from dfgat.workflow.bundling import bundle, report
from dfgat.workflow.choose import bundle_best
from dfgat.workflow.evaluation import evaluate_registration
from dfgat.workflow.handover import chosen_checkpoint
from dfgat.workflow.job import env_secrets, secrets_handed_down, without_secrets
from dfgat.workflow.keep import choose_refinement, keep_better, kept_summary
from dfgat.workflow.matcher_metrics import test_matcher
from dfgat.workflow.stages import build_pairs, extract_keypoints, synthesise
from dfgat.workflow.steps import STEP_RECORDS, Step, check_settings, is_done, record_step
from dfgat.workflow.training import train

# `${concat:[a, b],${more}}`: one list of overrides from several (a recipe's own and its user's)
OmegaConf.register_new_resolver(
    "concat", lambda *lists: [item for items in lists for item in items], replace=True
)


@dataclass(frozen=True)
class Stage:
    """A kind of step. A Hydra stage runs `task` on the composed `config` (a root config of conf/), as
    the entry point `command` does; a plain stage calls `task(options)`."""

    task: Callable[[Any], Any]
    config: str | None = None
    command: str | None = None
    trains: bool = False  # resumes from its last.ckpt
    takes_trainer: bool = False  # takes `trainer=` (and runs without a progress bar)
    on_device: bool = False  # takes `device=`
    skip_when_done: bool = False


STAGES: dict[str, Stage] = {
    "synthesise": Stage(synthesise, config="synth", command="dfgat-synth"),
    "pairs": Stage(build_pairs, config="pairs", command="dfgat-pairs"),
    "train_backbone": Stage(
        train,
        config="train_backbone",
        command="dfgat-train-backbone",
        trains=True,
        takes_trainer=True,
        skip_when_done=True,
    ),
    "extract": Stage(extract_keypoints, config="extract", command="dfgat-extract", on_device=True),
    "train_matcher": Stage(
        train, config="train", command="dfgat-train", trains=True, takes_trainer=True, skip_when_done=True
    ),
    "test_matcher": Stage(
        test_matcher,
        config="test_matcher",
        command="dfgat-test-matcher",
        takes_trainer=True,
        skip_when_done=True,
    ),
    "evaluate": Stage(evaluate_registration, config="eval", command="dfgat-eval", on_device=True),
    "bundle": Stage(bundle, skip_when_done=True),
    "keep": Stage(keep_better),
    "kept": Stage(kept_summary),
    "refinement": Stage(choose_refinement),
    "bundle_best": Stage(bundle_best, skip_when_done=True),
    "report": Stage(report),
}


def recipe_steps(recipe: DictConfig) -> list[Step]:
    """The steps of a composed recipe config, in order, with the recipe-wide settings (trainer,
    device, extra overrides) applied; unknown stages and malformed steps are refused by name."""
    # the settings left `???` for the user (Hydra's node and the trainer option belong to the jobs)
    own = {
        key: OmegaConf.to_container(recipe, resolve=False)[key]
        for key in recipe
        if key not in ("hydra", "trainer")
    }
    missing = sorted(_unset(own))
    if missing:
        given = " ".join(f"{key}=..." for key in missing)
        raise ValueError(
            f"recipe {recipe.get('name')!r} needs {', '.join(missing)}: e.g. dfgat-recipe recipe={recipe.get('name')} {given}"
        )
    if not recipe.get("steps"):
        raise ValueError(f"recipe {recipe.get('name')!r} has no steps")
    runs = Path(str(recipe.runs))
    # the recipe's `trainer` option (conf/trainer), handed to every training step by name
    trainer = str(OmegaConf.select(recipe, "hydra.runtime.choices.trainer", default=None) or "cpu")
    device = recipe.get("device") or ("cpu" if trainer == "cpu" else "cuda")
    extra = [str(value) for key in ("common", "overrides") for value in recipe.get(key) or []]
    secrets = env_secrets(recipe)
    steps = []
    for name, entry in recipe.steps.items():
        if entry is None:  # a step switched off (recipe.steps.<name>=null)
            continue
        body = OmegaConf.to_container(entry, resolve=True)
        stage_name = body.pop("stage", None)
        if stage_name not in STAGES:
            raise ValueError(
                f"recipe step {name!r}: stage={stage_name!r}; expected one of {', '.join(STAGES)}"
            )
        stage = STAGES[stage_name]
        # a step writes under `runs`, or with `shared: true` under the recipe's `shared` folder (data
        # that several runs of the recipe reuse, such as an ablation's drives and keypoint cache)
        base = runs
        if body.pop("shared", False):
            if not recipe.get("shared"):
                raise ValueError(
                    f"recipe step {name!r}: shared: true, and the recipe names no `shared` folder"
                )
            base = Path(str(recipe.shared))
        folder = base / _inside_runs(str(body.pop("dir", name)), f"recipe step {name!r}: dir")
        record = runs / STEP_RECORDS / f"{_inside_runs(str(name), 'recipe step name')}.json"
        title = str(body.pop("title", ""))
        multirun = bool(body.pop("multirun", False))
        # a value interpolated from a null setting reads `key=None`: Hydra's null is `key=null`
        overrides = [_null_spelt(str(value)) for value in body.pop("overrides", None) or []]
        checkpoints = {str(key): str(value) for key, value in (body.pop("checkpoints", None) or {}).items()}
        for key, reference in checkpoints.items():
            if reference.count("/") != 1:
                raise ValueError(
                    f"recipe step {name!r}: checkpoints.{key}={reference!r}; expected <step>/<best|last>"
                )
        if stage.config is None:
            steps.append(
                Step(
                    name,
                    stage_name,
                    folder,
                    record,
                    checkpoints=checkpoints,
                    options=body,
                    title=title,
                    secrets=secrets,
                )
            )
            continue
        if body:
            raise ValueError(f"recipe step {name!r} ({stage_name}): unknown keys {sorted(body)}")
        # the recipe-wide settings come first, so that a step's own overrides win
        chosen = list(extra)
        if stage.takes_trainer and trainer != "cpu":
            chosen.append(f"trainer={trainer}")
        if stage.on_device and device != "cpu":
            chosen.append(f"device={device}")
        steps.append(
            Step(
                name,
                stage_name,
                folder,
                record,
                overrides=chosen + overrides,
                checkpoints=checkpoints,
                title=title,
                multirun=multirun,
                secrets=secrets,
            )
        )
    return steps


def _inside_runs(part: str, what: str) -> str:
    """A step's folder name, refused when it would leave the recipe's `runs` (or `shared`) folder
    (an absolute path, a `..`) or is empty."""
    path = Path(part)
    if not part or path.is_absolute() or ".." in path.parts or part.startswith("~"):
        raise ValueError(
            f"{what}={part!r}: expected a folder name inside the recipe's runs folder (no absolute path, no '..')"
        )
    return part


def _unset(tree: Any, prefix: str = "") -> list[str]:
    """The keys of an unresolved config tree whose value is Hydra's `???`."""
    if isinstance(tree, dict):
        return [key for name, value in tree.items() for key in _unset(value, f"{prefix}{name}.")]
    return [prefix[:-1]] if tree == "???" else []


def _null_spelt(override: str) -> str:
    return override[: -len("None")] + "null" if override.endswith("=None") else override


def _resolved_checkpoints(step: Step, steps: list[Step]) -> dict[str, str]:
    folders = {earlier.name: earlier.folder for earlier in steps}
    resolved = {}
    for key, reference in step.checkpoints.items():
        source, rule = reference.split("/")
        if source not in folders:
            raise ValueError(
                f"recipe step {step.name!r}: checkpoints.{key} names step {source!r}, which the recipe does not have"
            )
        resolved[key] = str(chosen_checkpoint(folders[source], rule))
    return resolved


def hydra_overrides(step: Step, checkpoints: Mapping[str, str]) -> list[str]:
    """The overrides of the step's job as its entry point would take them, resume included."""
    stage = STAGES[step.stage]
    overrides = list(step.overrides) + [f"{key}={value}" for key, value in checkpoints.items()]
    if stage.trains:
        last = step.folder / "checkpoints" / "last.ckpt"
        if last.is_file() and not step.multirun:  # a killed sweep starts again from its first job
            overrides.append(f"ckpt_path={last}")
    if stage.takes_trainer:
        overrides.append("callbacks.progress_bar=null")
    if step.multirun:
        return overrides + [f"hydra.sweep.dir={step.folder}"]
    return overrides + [f"hydra.run.dir={step.folder}"]


def command_line(step: Step, checkpoints: Mapping[str, str] | None = None) -> str:
    """The step as one shell command (what --dry-run prints)."""
    stage = STAGES[step.stage]
    if stage.config is None:
        options = {
            **step.options,
            **{key: f"<{ref}>" for key, ref in step.checkpoints.items()},
            **(checkpoints or {}),
        }
        return f"{step.stage} " + " ".join(
            f"{key}={shlex.quote(str(value))}" for key, value in options.items()
        )
    references = checkpoints or {key: f"<{ref}>" for key, ref in step.checkpoints.items()}
    command = [str(stage.command)] + (["-m"] if step.multirun else [])
    return " ".join(command + [shlex.quote(value) for value in hydra_overrides(step, references)])


def run_hydra_job(
    config_dir: str,
    config_name: str,
    task: Callable[[DictConfig], Any],
    overrides: list[str],
    multirun: bool = False,
) -> Any:
    """One job as `@hydra.main` runs it (config composed, run folder made, logging set up, .hydra/
    written once the task has run, the task's exception raised here), in this process."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from dfgat.workflow.job import save_hydra_record

    def recorded_task(cfg: DictConfig) -> Any:
        result = task(cfg)
        save_hydra_record(cfg)  # what Hydra no longer writes before the job (conf/hydra/default.yaml)
        return result

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=config_dir, version_base="1.3", job_name=config_name):
            hydra = GlobalHydra.instance().hydra
            if multirun:
                returns = hydra.multirun(
                    config_name=config_name, task_function=recorded_task, overrides=overrides
                )
                # every job's exception is raised here, as with one run
                return [job.return_value for batch in returns for job in batch]
            return hydra.run(
                config_name=config_name, task_function=recorded_task, overrides=overrides
            ).return_value
    finally:
        GlobalHydra.instance().clear()


def run_recipe(
    recipe: DictConfig, config_dir: str, dry_run: bool = False, echo: Callable[[str], None] = print
) -> list[Step]:
    """Run the steps of a composed recipe config (see the module docstring); returns the steps."""
    name = str(recipe.get("name") or "recipe")
    steps = recipe_steps(recipe)
    check_settings(steps)
    start = time.monotonic()

    def stamp(message: str) -> None:
        echo(f"[{name}] {message} ({time.monotonic() - start:.0f} s)")

    said: list[str] = []  # what plain stages ask to be told last (the kept networks of a fine-tune)
    for number, step in enumerate(steps, start=1):
        stage = STAGES[step.stage]
        heading = f"{number}/{len(steps)} {step.name}" + (f": {step.title}" if step.title else "")
        if dry_run:
            echo(f"[{name}] {heading}\n  {without_secrets(command_line(step), step.secrets)}")
            continue
        if stage.skip_when_done and is_done(step):
            stamp(f"{heading} (finished before, skipped)")
            continue
        stamp(heading)
        began = time.monotonic()
        checkpoints = _resolved_checkpoints(step, steps)
        record_step(step, done=False)
        if stage.config is None:
            result = stage.task({**step.options, **checkpoints})
            if isinstance(result, dict) and result.get("say"):
                said.append(str(result["say"]))
        else:
            with secrets_handed_down(step.secrets):  # its overrides hand the job the values
                run_hydra_job(
                    config_dir, stage.config, stage.task, hydra_overrides(step, checkpoints), step.multirun
                )
        record_step(step, done=True, seconds=time.monotonic() - began)
    if not dry_run:
        stamp("done")
        if recipe.get("done_message"):
            echo(f"[{name}] {recipe.done_message}")
        for line in said:
            echo(f"[{name}] {line}")
    return steps
