"""The recipes' plain stages that need no Hydra config: a weights bundle of two checkpoints (`bundle`)
and a report of a folder of runs (`report`)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dfgat.workflow.job import log


def bundle(options: Mapping[str, Any]) -> Path:
    """A weights bundle of a backbone and a matcher checkpoint, either of them also a bundle
    (`shipped`, `multisensor`: a bundle dfgat ships) whose network is taken (python -m dfgat.weights export)."""
    from dfgat.weights import export_weights, weights_path

    def named(key: str) -> str:
        return str(weights_path(str(options[key])))

    metadata = {key: options[key] for key in ("data", "commands") if options.get(key)}
    inference = (
        {}
        if options.get("keypoint_radius") is None
        else {"keypoint_radius": float(options["keypoint_radius"])}
    )
    path = export_weights(
        named("backbone"), named("matcher"), options["out"], inference=inference, metadata=metadata
    )
    log.info("wrote %s (%.1f MiB)", path, path.stat().st_size / 2**20)
    return path


def report(options: Mapping[str, Any]) -> dict:
    """dfgat-report of a folder of runs: the tables printed, the files written; `notes_from` (a text
    file, e.g. the keep stages' line) adds its lines under the title."""
    from dfgat.report import build_report

    notes = None
    if options.get("notes_from"):
        notes = [line for line in Path(str(options["notes_from"])).read_text().splitlines() if line]
    result = build_report(options["of"], out=options.get("out"), title=options.get("heading"), notes=notes)
    for path in result["paths"].values():
        log.info("report: %s", path)
    return result
