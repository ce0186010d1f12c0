"""A fine-tune that never hands back worse weights than it started with.

Each network a fine-tune trains is kept only when it beats, on the drive's own val pairs (sources at
random headings, the full default registration), the bundle the stage started from; otherwise the
starting bundle goes on, byte for byte. A matcher that abstains (val matching F1 of 0: it sends every
keypoint to the dustbin) is never kept, whatever its registration figures, because the pose then
comes from the dense stage alone and the matcher would be dead weight that the next fine-tune starts
from. Each decision is a small JSON record beside the kept bundle; the recipe's last line and its
report read them back.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from dfgat.files.atomic import atomic_output, atomic_write_text
from dfgat.workflow.job import log

NETWORKS = ("backbone", "matcher")
METHOD = "dfgat"  # the row of dfgat-eval's summary the decision reads: the full default pose


@dataclass(frozen=True)
class ValFigures:
    """What one val evaluation (a dfgat-eval folder) says of the dfgat row."""

    success: float  # percent of the val pairs registered
    f1: float  # matching F1 in percent; nan when no pair could be scored
    pairs: int
    inlier_ratio: float = math.nan  # percent of the pose's matches within 1 m under the truth


@dataclass(frozen=True)
class Verdict:
    """Which bundle a stage kept, and why."""

    network: str  # backbone | matcher
    kept: str  # "fine-tuned" or "start"
    reason: str
    start: str  # the bundle the stage started from
    candidate: str  # the bundle of the fine-tuned network
    start_success: float
    candidate_success: float
    candidate_f1: float
    val_pairs: int
    kept_eval: str  # the val evaluation of the kept bundle: the next stage's baseline


def read_val_figures(eval_dir: str | Path) -> ValFigures:
    """A dfgat-eval folder -> the dfgat row's success, matching F1 and pair count; ValueError naming
    the file when it holds no such row."""
    path = Path(eval_dir) / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(f"{path}: no readable evaluation summary ({error})") from error
    row = (summary.get("methods") or {}).get(METHOD)
    if not isinstance(row, dict) or "success" not in row:
        raise ValueError(f"{path}: no '{METHOD}' row (evaluate with methods=[{METHOD}])")
    matching = row.get("matching") or {}
    return ValFigures(
        float(row["success"]),
        float(matching.get("f1", math.nan)),
        int(row.get("pairs", 0)),
        float(row.get("inlier_ratio", math.nan)),
    )


def abstains(figures: ValFigures) -> bool:
    """A matcher that matches nothing correctly on val: F1 0, or no pair it could be scored on."""
    return math.isnan(figures.f1) or figures.f1 <= 0.0


# at equal val success, what the fine-tuned network must improve to be kept (as the training's own
# best epoch is chosen: dfgat.metrics.registration.selection_score): a short drive's few val pairs
# are often all registered by both
TIE_BREAKS = {"backbone": ("inlier_ratio", "inlier ratio"), "matcher": ("f1", "matching F1")}


def decide(network: str, start: ValFigures, candidate: ValFigures) -> tuple[bool, str]:
    """-> (keep the fine-tuned network, why). It must register more val pairs than the start, or as
    many with a better tie-break figure (TIE_BREAKS); anything else keeps the start."""
    if network not in NETWORKS:
        raise ValueError(f"network={network!r}: expected one of {', '.join(NETWORKS)}")
    if network == "matcher" and abstains(candidate):
        return False, f"the fine-tuned matcher abstains (val F1 {candidate.f1:.1f} %)"
    if candidate.success > start.success:
        return True, f"val success {start.success:.1f} -> {candidate.success:.1f} %"
    if candidate.success < start.success:
        return False, f"no gain on val ({candidate.success:.1f} % against {start.success:.1f} %)"
    key, name = TIE_BREAKS[network]
    before, after = getattr(start, key), getattr(candidate, key)
    tied = f"val success tied at {start.success:.1f} %, {name}"
    if not math.isnan(after) and (math.isnan(before) or after > before):
        return True, f"{tied} {before:.1f} -> {after:.1f} %"
    return False, f"no gain on val ({tied} {after:.1f} % against {before:.1f} %)"


def verdict_path(out: str | Path) -> Path:
    """The decision record beside a kept bundle: weights.pt -> weights.json."""
    return Path(out).with_suffix(".json")


def read_verdict(path: str | Path) -> Verdict:
    path = Path(path)
    try:
        return Verdict(**json.loads(path.read_text()))
    except (OSError, json.JSONDecodeError, TypeError) as error:
        raise ValueError(f"{path}: not a readable keep record ({error})") from error


def keep_better(options: Mapping[str, Any]) -> dict[str, Any]:
    """The recipe stage `keep`: copy the better of two bundles to `out` and record why.

    options: network (backbone | matcher), start and candidate (bundle paths; `shipped` is the
    shipped bundle), candidate_eval (the candidate's val evaluation folder) and either start_eval
    (the start's) or start_verdict (the record of the stage that kept the start: the val
    evaluation of what it kept is the start's), out (where the kept bundle goes)."""
    from dfgat.weights import DEFAULT_WEIGHTS

    missing = [
        key for key in ("network", "start", "candidate", "candidate_eval", "out") if not options.get(key)
    ]
    if not (options.get("start_eval") or options.get("start_verdict")):
        missing.append("start_eval or start_verdict")
    if missing:
        raise ValueError(f"keep stage: needs {', '.join(missing)} (got {sorted(options)})")
    network = str(options["network"])
    start = DEFAULT_WEIGHTS if str(options["start"]) == "shipped" else Path(str(options["start"]))
    candidate, out = Path(str(options["candidate"])), Path(str(options["out"]))
    start_eval = str(options.get("start_eval") or read_verdict(str(options["start_verdict"])).kept_eval)
    start_figures = read_val_figures(start_eval)
    candidate_figures = read_val_figures(str(options["candidate_eval"]))
    keep_candidate, reason = decide(network, start_figures, candidate_figures)
    source = candidate if keep_candidate else start
    out.parent.mkdir(parents=True, exist_ok=True)
    # a byte copy: the start kept is the start's file itself, its hash unchanged
    with source.open("rb") as reader, atomic_output(out, "wb") as writer:
        shutil.copyfileobj(reader, writer)
    verdict = Verdict(
        network=network,
        kept="fine-tuned" if keep_candidate else "start",
        reason=reason,
        start=str(start),
        candidate=str(candidate),
        start_success=start_figures.success,
        candidate_success=candidate_figures.success,
        candidate_f1=candidate_figures.f1,
        val_pairs=candidate_figures.pairs,
        kept_eval=str(options["candidate_eval"]) if keep_candidate else start_eval,
    )
    atomic_write_text(verdict_path(out), json.dumps(asdict(verdict), indent=2, allow_nan=True) + "\n")
    log.info("%s: kept the %s one (%s) -> %s", network, verdict.kept, reason, out)
    return asdict(verdict)


def describe_kept(verdicts: Sequence[Verdict], start_name: str) -> str:
    """One line: which network of each stage was kept and why, e.g.
    "kept: backbone fine-tuned (val success 40.0 -> 62.0 %); matcher of shipped (the fine-tuned
    matcher abstains (val F1 0.0 %))"."""
    parts = []
    for verdict in verdicts:
        which = "fine-tuned" if verdict.kept == "fine-tuned" else f"of {start_name}"
        parts.append(f"{verdict.network} {which} ({verdict.reason})")
    return "kept: " + "; ".join(parts)


def kept_summary(options: Mapping[str, Any]) -> dict[str, Any]:
    """The recipe stage `kept`: read the keep records named in `verdicts` and say, in one line, which
    networks the fine-tune kept; the line is the recipe's last (`say`)."""
    verdicts = [read_verdict(verdict_path(path)) for path in options.get("verdicts") or []]
    if not verdicts:
        raise ValueError("kept stage: needs verdicts (the kept bundles of the keep steps)")
    line = describe_kept(verdicts, str(options.get("start_name") or "the start"))
    out = options.get("out")
    if out:
        atomic_write_text(Path(str(out)), line + "\n")
    return {"say": line, "verdicts": [asdict(v) for v in verdicts]}
