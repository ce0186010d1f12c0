"""Find the jobs under a folder of Hydra runs and read what they wrote: the CSVLogger history
(csv/version_*/metrics.csv), the final metrics (metrics.json) and the evaluation files of dfgat-eval
(summary.json, pairs.csv, thresholds.csv)."""

from __future__ import annotations

import csv
import json
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

log = logging.getLogger("dfgat")

EXPECTED_FILES = "csv/version_*/metrics.csv or metrics.json (dfgat-train, dfgat-train-backbone) or summary.json (dfgat-eval)"
# folders inside a job or beside it that never hold a job
_NOT_JOBS = {"checkpoints", "csv", "wandb", "tensorboard", "__pycache__"}


class ReportError(Exception):
    """A folder or file the report cannot use, named in the message."""


@dataclass
class MetricsHistory:
    """A Lightning CSVLogger file: one dict per row holding only the values logged at that step."""

    path: Path
    rows: list[dict[str, float]]

    def last_values(self) -> dict[str, float]:
        """Each column's last logged value (the CSVLogger leaves the others empty)."""
        last: dict[str, float] = {}
        for row in self.rows:
            last.update(row)
        last.pop("step", None)
        return last

    def per_epoch(self, name: str) -> dict[int, float]:
        """epoch -> the last value of `name` logged in that epoch."""
        return {int(row["epoch"]): row[name] for row in self.rows if name in row and "epoch" in row}

    def epoch_values(self, epoch: int, prefix: str) -> dict[str, float]:
        """Every `prefix`* value logged in `epoch` (the last one where logged twice)."""
        values: dict[str, float] = {}
        for row in self.rows:
            if row.get("epoch") == epoch:
                values.update({k: v for k, v in row.items() if k.startswith(prefix)})
        return values

    @property
    def epochs_trained(self) -> int | None:
        """How many epochs ran: the test row after fit carries epoch = max_epochs, so only train and
        val rows count."""
        epochs = [
            int(row["epoch"])
            for row in self.rows
            if "epoch" in row and any(k.startswith(("train/", "val/")) for k in row)
        ]
        return max(epochs) + 1 if epochs else None


@dataclass
class Evaluation:
    """What dfgat-eval wrote: summary.json, and pairs.csv / thresholds.csv when present."""

    summary: dict[str, Any]
    pairs: list[dict[str, Any]] = field(default_factory=list)
    thresholds: list[dict[str, Any]] = field(default_factory=list)

    def method_label(self, key: str) -> str:
        return (self.summary["methods"].get(key) or {}).get("label") or key


@dataclass
class Job:
    """One Hydra job folder and what it left."""

    path: Path
    name: str  # the folder relative to the report's input, e.g. "3" or "2026-12-14_01-24-52"
    task: str
    overrides: list[str]
    monitor: str | None
    history: MetricsHistory | None
    final_metrics: dict[str, float]
    evaluation: Evaluation | None
    label: str = ""


@dataclass
class Collection:
    directory: Path
    layout: str  # "run", "multirun" or "runs"
    jobs: list[Job]
    skipped: list[str]  # one line per job folder left out, with the reason


def _number(text: str, where: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ReportError(f"{where}: {text!r} is not a number") from None


def read_metrics_csv(path: Path) -> MetricsHistory:
    """A CSVLogger metrics.csv -> its sparse rows; a file that is not one raises ReportError."""
    try:
        with path.open(newline="") as handle:
            lines = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise ReportError(f"{path}: unreadable ({error})") from error
    if not lines:
        raise ReportError(f"{path}: empty file")
    header = lines[0]
    if "epoch" not in header or "step" not in header:
        raise ReportError(f"{path}: header lacks 'epoch' and 'step', not a Lightning CSVLogger file")
    rows = []
    for line_number, line in enumerate(lines[1:], start=2):
        if not line:
            continue
        if len(line) != len(header):
            raise ReportError(f"{path}, line {line_number}: {len(line)} fields, the header has {len(header)}")
        rows.append(
            {
                name: _number(text, f"{path}, line {line_number}, column {name}")
                for name, text in zip(header, line)
                if text != ""
            }
        )
    return MetricsHistory(path, rows)


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ReportError(f"{path}: not readable JSON ({error})") from error


def _as_float(value: Any) -> float:
    return math.nan if value is None or value == "" else float(value)


def read_metrics_json(path: Path) -> dict[str, float]:
    """metrics.json: the job's final metrics, name -> value (null -> NaN)."""
    data = _read_json(path)
    if not isinstance(data, dict):
        raise ReportError(f"{path}: expected a JSON object of metric name -> value")
    try:
        return {str(name): _as_float(value) for name, value in data.items()}
    except (TypeError, ValueError) as error:
        raise ReportError(f"{path}: a metric value is not a number ({error})") from error


def read_table_csv(path: Path, text_columns: tuple[str, ...]) -> list[dict[str, Any]]:
    """A CSV with a header -> one dict per row; columns outside `text_columns` become floats
    (empty -> NaN)."""
    try:
        with path.open(newline="") as handle:
            reader = csv.DictReader(handle)
            rows = list(reader)
            header = reader.fieldnames or []
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise ReportError(f"{path}: unreadable ({error})") from error
    if not header:
        raise ReportError(f"{path}: empty file")
    parsed = []
    for line_number, row in enumerate(rows, start=2):
        if None in row or None in row.values():
            raise ReportError(f"{path}, line {line_number}: the field count differs from the header's")
        parsed.append(
            {
                name: text
                if name in text_columns
                else (math.nan if text == "" else _number(text, f"{path}, line {line_number}, column {name}"))
                for name, text in row.items()
            }
        )
    return parsed


def read_evaluation(job_dir: Path) -> Evaluation:
    summary = _read_json(job_dir / "summary.json")
    if not isinstance(summary, dict) or not isinstance(summary.get("methods"), dict):
        raise ReportError(f"{job_dir / 'summary.json'}: expected an object with a 'methods' mapping")
    evaluation = Evaluation(summary)
    if (job_dir / "pairs.csv").is_file():
        evaluation.pairs = read_table_csv(job_dir / "pairs.csv", ("method", "sequence"))
    if (job_dir / "thresholds.csv").is_file():
        evaluation.thresholds = read_table_csv(job_dir / "thresholds.csv", ("method",))
    return evaluation


def metrics_csv_path(job_dir: Path) -> Path | None:
    """The newest CSVLogger version's metrics.csv, or None."""
    candidates = list(job_dir.glob("csv/version_*/metrics.csv"))

    def version(path: Path) -> int:
        number = path.parent.name.removeprefix("version_")
        return int(number) if number.isdigit() else -1

    return max(candidates, key=version) if candidates else None


def has_results(job_dir: Path) -> bool:
    return (
        (job_dir / "summary.json").is_file()
        or (job_dir / "metrics.json").is_file()
        or metrics_csv_path(job_dir) is not None
    )


def is_job_folder(folder: Path) -> bool:
    return (folder / ".hydra").is_dir() or has_results(folder)


def _job_config(job_dir: Path) -> dict[str, Any]:
    """The few keys the report needs from the job's config (resolved config.yaml first)."""
    for path in (job_dir / "config.yaml", job_dir / ".hydra" / "config.yaml"):
        if path.is_file():
            try:
                config = yaml.safe_load(path.read_text())
            except (OSError, yaml.YAMLError):
                continue  # the config only names the task and monitor: the results still count
            if isinstance(config, dict):
                return config
    return {}


def _task_from_path(job_dir: Path) -> str:
    """logs/<task>/runs/<time> or logs/<task>/multirun/<time>/<n> -> <task>."""
    parts = job_dir.resolve().parts
    for marker in ("runs", "multirun"):
        if marker in parts:
            index = len(parts) - 1 - parts[::-1].index(marker)
            if index > 0:
                return parts[index - 1]
    return ""


def read_job(job_dir: Path, name: str) -> Job:
    """Read one job folder that has results; ReportError names a corrupt file."""
    overrides_path = job_dir / ".hydra" / "overrides.yaml"
    overrides: list[str] = []
    if overrides_path.is_file():
        try:
            loaded = yaml.safe_load(overrides_path.read_text())
        except yaml.YAMLError as error:
            raise ReportError(f"{overrides_path}: not YAML ({error})") from error
        overrides = [str(item) for item in loaded or []]
    config = _job_config(job_dir)
    csv_path = metrics_csv_path(job_dir)
    history = read_metrics_csv(csv_path) if csv_path else None
    json_path = job_dir / "metrics.json"
    # metrics.json is the job's own final word; the CSV's last values stand in for it
    if json_path.is_file():
        final_metrics = read_metrics_json(json_path)
    else:
        final_metrics = history.last_values() if history else {}
    evaluation = read_evaluation(job_dir) if (job_dir / "summary.json").is_file() else None
    return Job(
        path=job_dir,
        name=name,
        task=str(config.get("task_name") or _task_from_path(job_dir)),
        overrides=overrides,
        monitor=config.get("monitor"),
        history=history,
        final_metrics=final_metrics,
        evaluation=evaluation,
    )


def _job_number(folder: Path) -> int | None:
    """A multirun job folder is named by its job number, alone or followed by '_<choice>' (0, 3_gap)."""
    head = folder.name.split("_", 1)[0]
    return int(head) if head.isdigit() else None


def _numbered_jobs(folder: Path) -> list[Path]:
    jobs = [p for p in folder.iterdir() if p.is_dir() and _job_number(p) is not None]
    return sorted(jobs, key=_job_number)


def _is_multirun(folder: Path) -> bool:
    return (folder / "multirun.yaml").is_file() or any(is_job_folder(p) for p in _numbered_jobs(folder))


def find_job_folders(directory: Path, exclude: Path | None = None) -> tuple[str, list[Path]]:
    """The layout of `directory` ("run", "multirun" or "runs") and its job folders in order."""
    if is_job_folder(directory):
        return "run", [directory]
    if _is_multirun(directory):
        return "multirun", _numbered_jobs(directory)
    found: list[Path] = []

    def walk(folder: Path) -> None:
        for child in sorted(folder.iterdir()):
            if not child.is_dir() or child.name.startswith(".") or child.name in _NOT_JOBS:
                continue
            if exclude is not None and child.resolve() == exclude.resolve():
                continue
            if is_job_folder(child):
                found.append(child)
            elif _is_multirun(child):
                found.extend(_numbered_jobs(child))
            else:
                walk(child)

    walk(directory)
    return "runs", found


def _split_override(override: str) -> tuple[str, str]:
    key, _, value = override.partition("=")
    return key.lstrip("+~"), value


def _label_group(jobs: list[Job]) -> None:
    if len(jobs) == 1:
        jobs[0].label = ", ".join(jobs[0].overrides) or jobs[0].name
        return
    parsed = [dict(_split_override(o) for o in job.overrides) for job in jobs]
    keys = list(dict.fromkeys(key for overrides in parsed for key in overrides))
    differing = [key for key in keys if len({overrides.get(key) for overrides in parsed}) > 1]
    for job, overrides in zip(jobs, parsed):
        job.label = ", ".join(f"{key}={overrides[key]}" for key in differing if key in overrides) or job.name


def label_jobs(jobs: list[Job]) -> None:
    """Name each job by what sets it apart from the other jobs of its task: the overrides whose
    values differ (e.g. model/loss=gap); a lone job by all its overrides; the folder name when
    nothing differs. Jobs of several tasks get the task in front."""
    tasks = list(dict.fromkeys(job.task for job in jobs))
    for task in tasks:
        _label_group([job for job in jobs if job.task == task])
    if len(tasks) > 1:
        for job in jobs:
            job.label = f"{job.task}: {job.label}" if job.task else job.label
    counts: dict[str, int] = {}
    for job in jobs:
        counts[job.label] = counts.get(job.label, 0) + 1
    for job in jobs:
        if counts[job.label] > 1 and job.label != job.name:
            job.label = f"{job.label} ({job.name})"


def collect(directory: str | Path, exclude: Path | None = None) -> Collection:
    """Every readable job under `directory`, labelled; a job with a corrupt file is skipped with a
    warning. Raises FileNotFoundError / ReportError when nothing usable is there."""
    directory = Path(directory).expanduser()
    if not directory.exists():
        raise FileNotFoundError(f"{directory}: no such folder")
    if not directory.is_dir():
        raise NotADirectoryError(f"{directory}: not a folder (expected a run, multirun or logs folder)")
    layout, folders = find_job_folders(directory, exclude)
    jobs, skipped, without_results = [], [], []
    for folder in folders:
        name = folder.relative_to(directory).as_posix() if folder != directory else folder.name
        if not has_results(folder):
            without_results.append(name)
            continue
        try:
            jobs.append(read_job(folder, name))
        except ReportError as error:
            log.warning("skipping job %s: %s", folder, error)
            skipped.append(f"{folder}: {error}")
    if without_results:
        # one line for them all: a logs/ folder holds many synth/pairs/extract runs with no metrics
        log.warning(
            "left out %d job folder(s) without %s: %s",
            len(without_results),
            EXPECTED_FILES,
            ", ".join(without_results),
        )
        skipped += [f"{directory / name}: no {EXPECTED_FILES}" for name in without_results]
    if not jobs:
        reason = f"; skipped: {'; '.join(skipped)}" if skipped else ""
        raise ReportError(
            f"{directory}: no recognisable run: expected a job folder holding {EXPECTED_FILES}, "
            f"as a single run, the numbered jobs of a multirun, or run folders below it{reason}"
        )
    label_jobs(jobs)
    return Collection(directory, layout, jobs, skipped)


def threshold_columns(metrics: dict[str, float], stage: str) -> list[tuple[float, float]]:
    """The F1 logged at each confidence threshold ('val/f1@0.2' -> (0.2, value)), by threshold."""
    pattern = re.compile(rf"^{re.escape(stage)}/f1@([0-9.eE+-]+)$")
    points = []
    for name, value in metrics.items():
        match = pattern.match(name)
        if match:
            points.append((float(match.group(1)), value))
    return sorted(points)
