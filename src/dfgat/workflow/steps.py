"""A recipe's steps and their records: each step folder's settings kept in <runs>/.recipe/<step>.json
(secrets read from the environment written as their interpolation), so that a rerun with other
settings is refused before anything runs and a finished step is skipped."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dfgat.files.atomic import atomic_write_text
from dfgat.files.settings import describe_differences, settings_differences
from dfgat.workflow.job import without_secrets

STEP_RECORDS = ".recipe"  # <runs>/.recipe/<step>.json: each step's settings and state (dfgat-report skips it)


@dataclass
class Step:
    """One step of a recipe, its settings resolved (the recipe's config with every interpolation)."""

    name: str
    stage: str
    folder: Path
    record: Path
    overrides: list[str] = field(default_factory=list)
    checkpoints: dict[str, str] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)
    title: str = ""
    multirun: bool = False  # a Hydra sweep (the step's overrides hold comma lists): jobs in folder/<n>
    secrets: dict[str, str] = field(default_factory=dict, repr=False)  # kept out of the record

    @property
    def settings(self) -> dict[str, Any]:
        """What the step's outputs depend on: compared with the record of an earlier run."""
        return {
            "stage": self.stage,
            "overrides": self.overrides,
            "checkpoints": self.checkpoints,
            "options": self.options,
            **({"multirun": True} if self.multirun else {}),
        }

    @property
    def recorded_settings(self) -> dict[str, Any]:
        """The settings as the step record keeps them: `${oc.env:NAME}` in place of a secret's value."""
        return json.loads(without_secrets(json.dumps(self.settings), self.secrets))


def stored_record(step: Step) -> dict[str, Any] | None:
    path = step.record
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(f"{path}: unreadable step record ({error}); remove it to redo the step") from error


def check_settings(steps: list[Step]) -> None:
    """Refuse, before anything runs, a step whose folder was made with other settings."""
    for step in steps:
        stored = stored_record(step)
        if stored is None:
            continue
        before, now = stored.get("settings", {}), step.recorded_settings
        differences = settings_differences(before, now)
        if "overrides" in differences:  # name the overrides that changed, not both whole lists
            old, new = before.get("overrides") or [], now["overrides"]
            differences["overrides"] = (
                [value for value in old if value not in new] or old,
                [value for value in new if value not in old] or new,
            )
        if differences:
            raise ValueError(
                f"{step.folder}: recipe step {step.name!r} was made with other settings "
                f"({describe_differences(differences)}; stored = the folder's, now = this run's); "
                f"give the recipe another runs= folder, or remove {step.folder} to redo it"
            )


def is_done(step: Step) -> bool:
    stored = stored_record(step)
    return stored is not None and bool(stored.get("done"))


def record_step(step: Step, done: bool, seconds: float | None = None) -> None:
    step.record.parent.mkdir(parents=True, exist_ok=True)
    record = {"step": step.name, "folder": str(step.folder), "settings": step.recorded_settings, "done": done}
    if seconds is not None:
        record["seconds"] = round(seconds, 1)
    atomic_write_text(step.record, json.dumps(record, indent=2) + "\n")
