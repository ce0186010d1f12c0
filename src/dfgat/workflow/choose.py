"""Which of several matcher runs goes into a bundle: the one whose best checkpoint scores highest on a
val metric the runs share (the campaign's matcher at 256 and at 512 keypoints, compared by val
registration, which does not depend on the keypoint count the way matching F1 does).

Each run's best checkpoint is the one its ModelCheckpoint kept (dfgat.workflow.handover, rule
`best`); its score is the metric's value at that checkpoint's epoch in the run's CSV log. A tie goes
to the run listed first (list the cheaper one first). The winner is bundled with the backbone, under
the keypoint count it was trained on (its run's `datamodule.num_keypoints`), with a JSON record of
every run's figure beside the bundle.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from dfgat.checkpoints import read_checkpoint
from dfgat.files.atomic import atomic_write_text
from dfgat.workflow.handover import chosen_checkpoint
from dfgat.workflow.job import log


def logged_value(run_dir: str | Path, metric: str, epoch: int) -> float:
    """The value of `metric` that the run's CSV logger wrote at `epoch` (the last one written, when a
    resumed run wrote it twice). Raises ValueError naming the run when it never logged it there."""
    found = math.nan
    for metrics in sorted(Path(run_dir).glob("csv/**/metrics.csv")):
        with metrics.open(newline="") as handle:
            for row in csv.DictReader(handle):
                if row.get(metric) and row.get("epoch") and int(float(row["epoch"])) == epoch:
                    found = float(row[metric])
    if math.isnan(found):
        raise ValueError(f"{run_dir}: no {metric} logged at epoch {epoch} (csv/**/metrics.csv)")
    return found


def trained_keypoints(run_dir: str | Path) -> int:
    """The keypoints per cloud a matcher run trained on: its recorded config's datamodule.num_keypoints."""
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise ValueError(f"{run_dir}: no config.yaml (not a dfgat-train run folder)")
    return int(OmegaConf.load(path).datamodule.num_keypoints)


def choose_run(
    candidates: Mapping[str, str | Path], monitor: str
) -> tuple[str, dict[str, float], dict[str, Path]]:
    """{name: run folder} (in order of preference on a tie), a val metric every run logged ->
    (the chosen name, each run's score at its best checkpoint, each run's best checkpoint)."""
    if not candidates:
        raise ValueError("choose: `candidates` is empty; expected {name: training run folder}")
    scores: dict[str, float] = {}
    checkpoints: dict[str, Path] = {}
    for name, folder in candidates.items():
        checkpoints[name] = chosen_checkpoint(folder, "best")
        epoch = int(read_checkpoint(checkpoints[name])["epoch"])
        scores[name] = logged_value(folder, monitor, epoch)
    order = list(candidates)
    chosen = max(scores, key=lambda name: (scores[name], -order.index(name)))
    return chosen, scores, checkpoints


def bundle_best(options: Mapping[str, Any]) -> dict[str, Any]:
    """The recipe stage: options `candidates` ({name: matcher run folder}), `monitor`, `backbone` (a
    checkpoint or bundle), `out`, and the bundle's `keypoint_radius`, `data`, `commands`.
    -> {"chosen", "scores", "path", "say": one line naming the choice}."""
    from dfgat.weights import export_weights

    candidates = {str(name): Path(str(folder)) for name, folder in dict(options["candidates"]).items()}
    monitor = str(options["monitor"])
    chosen, scores, checkpoints = choose_run(candidates, monitor)
    inference: dict[str, Any] = {"num_keypoints": trained_keypoints(candidates[chosen])}
    if options.get("keypoint_radius") is not None:
        inference["keypoint_radius"] = float(options["keypoint_radius"])
    metadata = {key: options[key] for key in ("data", "commands") if options.get(key)}
    out = export_weights(
        options["backbone"], checkpoints[chosen], options["out"], inference=inference, metadata=metadata
    )
    record = {
        "monitor": monitor,
        "chosen": chosen,
        "scores": scores,
        "checkpoints": {name: str(path) for name, path in checkpoints.items()},
        "num_keypoints": inference["num_keypoints"],
    }
    atomic_write_text(out.with_name(out.name + ".choice.json"), json.dumps(record, indent=2) + "\n")
    figures = ", ".join(f"{name} {value:.4f}" for name, value in scores.items())
    say = f"bundled the {chosen} matcher, the best by {monitor} ({figures}): {out}"
    log.info(say)
    return {"chosen": chosen, "scores": scores, "path": out, "say": say}
