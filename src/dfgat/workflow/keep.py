"""A fine-tune that never hands back worse weights than it started with.

Each network a fine-tune trains is kept only when it beats, on the drive's own val pairs (sources at
random headings, the full default registration), the bundle the stage started from by more than
chance: pair by pair, the val pairs only the fine-tuned network registers must outnumber those only
the start registers so clearly that a coin would do it at most `max_chance` of the time (an exact
one-sided sign test, McNemar's, on the pairs where the two disagree). A short drive's val part holds
4-40 pairs, where one pair more or less is noise: on the real indoor drive a backbone that registered
one more of its 4 val pairs registered 3 fewer of its 14 test pairs. Otherwise the starting bundle
goes on, byte for byte. A matcher that abstains (val matching F1 of 0: it sends every
keypoint to the dustbin) is never kept, whatever its registration figures, because the pose then
comes from the dense stage alone and the matcher would be dead weight that the next fine-tune starts
from. Each decision is a small JSON record beside the kept bundle; the recipe's last line and its
report read them back.

The pose stage is chosen for the drive the same way (`choose_refinement`): DFGAT's pose refined by
point-to-plane ICP (`dfgat-register --icp`, the eval row dfgat_icp) is recommended when, on the val
pairs, it registers no fewer of them and brings the pose closer to the ground truth on more pairs
than a coin would (the same sign test, on each pair's error in units of the success thresholds). In
small scenes the backbone's 0.5 m first voxel grid leaves the coarse pose about a degree off (the
synthetic indoor walks: median RRE 0.7-1.7 deg, some pairs past 5), which ICP on the full clouds
removes; on a drive whose ground truth is itself ICP-refined the errors favour ICP somewhat, the
success counts do not.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dfgat.files.atomic import atomic_output, atomic_write_text
from dfgat.metrics.registration import SUCCESS_RRE_DEG, SUCCESS_RTE_M
from dfgat.workflow.job import log

NETWORKS = ("backbone", "matcher")
METHOD = "dfgat"  # the row of dfgat-eval's summary the decision reads: the full default pose
REFINED_METHOD = "dfgat_icp"  # the same pose refined by ICP (dfgat-register --icp)
MAX_CHANCE = 0.1  # the largest chance that a gain this size is a coin's, for a fine-tuned network to be kept


@dataclass(frozen=True)
class ValFigures:
    """What one val evaluation (a dfgat-eval folder) says of the dfgat row."""

    success: float  # percent of the val pairs registered
    f1: float  # matching F1 in percent; nan when no pair could be scored
    pairs: int
    registered: frozenset[tuple[int, int, int]] = frozenset()  # (sequence, src, ref) of each success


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
    """A dfgat-eval folder -> the dfgat row's success, matching F1, pair count and which pairs it
    registered (pairs.csv); ValueError naming the file when it holds no such row."""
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
        registered_pairs(Path(eval_dir) / "pairs.csv"),
    )


def _pair_rows(path: Path) -> dict[str, dict[tuple[int, int, int], dict[str, str]]]:
    """pairs.csv of an evaluation -> {method: {(sequence, src_frame, ref_frame): its row}}."""
    try:
        with path.open(newline="") as handle:
            rows = list(csv.DictReader(handle))
    except OSError as error:
        raise ValueError(f"{path}: no readable per-pair results ({error})") from error
    by_method: dict[str, dict[tuple[int, int, int], dict[str, str]]] = {}
    for row in rows:
        key = (int(row["sequence"]), int(row["src_frame"]), int(row["ref_frame"]))
        by_method.setdefault(row.get("method", ""), {})[key] = row
    return by_method


def _succeeded(row: Mapping[str, str]) -> bool:
    return row.get("success") in ("1", "True", "true")


def registered_pairs(path: Path, method: str = METHOD) -> frozenset[tuple[int, int, int]]:
    """pairs.csv of an evaluation -> (sequence, src_frame, ref_frame) of every pair `method` registered."""
    return frozenset(key for key, row in _pair_rows(path).get(method, {}).items() if _succeeded(row))


def abstains(figures: ValFigures) -> bool:
    """A matcher that matches nothing correctly on val: F1 0, or no pair it could be scored on."""
    return math.isnan(figures.f1) or figures.f1 <= 0.0


def chance_of_gain(gained: int, lost: int) -> float:
    """The exact one-sided sign test on the pairs two networks disagree on: the chance that a fair
    coin gives the fine-tuned one at least `gained` of the `gained + lost` (1.0 when they agree)."""
    trials = gained + lost
    if trials == 0:
        return 1.0
    return sum(math.comb(trials, k) for k in range(gained, trials + 1)) / 2.0**trials


def decide(
    network: str, start: ValFigures, candidate: ValFigures, max_chance: float = MAX_CHANCE
) -> tuple[bool, str]:
    """-> (keep the fine-tuned network, why). Kept when the val pairs only it registers outnumber
    those only the start registers with a chance of at most `max_chance` of being luck
    (`chance_of_gain`); a matcher that abstains never."""
    if network not in NETWORKS:
        raise ValueError(f"network={network!r}: expected one of {', '.join(NETWORKS)}")
    if network == "matcher" and abstains(candidate):
        return False, f"the fine-tuned matcher abstains (val F1 {candidate.f1:.1f} %)"
    gained = len(candidate.registered - start.registered)
    lost = len(start.registered - candidate.registered)
    chance = chance_of_gain(gained, lost)
    figures = (
        f"val success {start.success:.1f} -> {candidate.success:.1f} % "
        f"({gained} pair{'' if gained == 1 else 's'} gained, {lost} lost, chance {chance:.2f})"
    )
    if gained > lost and chance <= max_chance:
        return True, figures
    return False, f"no clear gain on val: {figures}"


def threshold_error(row: Mapping[str, str]) -> float:
    """A pair's pose error in units of the success thresholds: RTE / 2 m + RRE / 5 deg (a failure
    that left no pose counts as infinitely far)."""
    try:
        error = float(row["rte_cm"]) / (100.0 * SUCCESS_RTE_M) + float(row["rre_deg"]) / SUCCESS_RRE_DEG
    except (KeyError, TypeError, ValueError):
        return math.inf
    return error if math.isfinite(error) else math.inf


def decide_refinement(eval_dir: str | Path, max_chance: float = MAX_CHANCE) -> tuple[bool, str]:
    """A val evaluation with the rows dfgat and dfgat_icp -> (recommend the ICP refinement, why):
    recommended when it registers at least as many of the val pairs and its pose is closer to the
    ground truth on clearly more pairs than it is farther (`chance_of_gain` at most `max_chance`)."""
    path = Path(eval_dir) / "pairs.csv"
    rows = _pair_rows(path)
    plain, refined = rows.get(METHOD), rows.get(REFINED_METHOD)
    if not plain or not refined:
        raise ValueError(
            f"{path}: needs the rows {METHOD} and {REFINED_METHOD} (methods=[{METHOD},{REFINED_METHOD}])"
        )
    shared = sorted(set(plain) & set(refined))
    plain_done = {key for key in shared if _succeeded(plain[key])}
    refined_done = {key for key in shared if _succeeded(refined[key])}
    gained, lost = len(refined_done - plain_done), len(plain_done - refined_done)
    closer = sum(threshold_error(refined[key]) < threshold_error(plain[key]) for key in shared)
    farther = sum(threshold_error(refined[key]) > threshold_error(plain[key]) for key in shared)
    chance = chance_of_gain(closer, farther)
    median_rre = [
        float(np.nanmedian([float(rows[key]["rre_deg"]) for key in shared])) for rows in (plain, refined)
    ]
    figures = (
        f"val success {100.0 * len(plain_done) / len(shared):.1f} -> {100.0 * len(refined_done) / len(shared):.1f} % "
        f"({gained} gained, {lost} lost), median RRE {median_rre[0]:.2f} -> {median_rre[1]:.2f} deg, "
        f"closer on {closer} of {len(shared)} pairs, farther on {farther}, chance {chance:.2f}"
    )
    if gained >= lost and closer > farther and chance <= max_chance:
        return True, figures
    return False, f"no clear gain on val: {figures}"


def choose_refinement(options: Mapping[str, Any]) -> dict[str, Any]:
    """The recipe stage `refinement`: read the val evaluation `eval` (rows dfgat and dfgat_icp of the
    kept bundle; or `verdict`, the keep record whose kept bundle's val evaluation it is) and write to
    `out` (JSON) whether the drive's pose should be refined by ICP, and why."""
    if not options.get("out") or not (options.get("eval") or options.get("verdict")):
        raise ValueError(f"refinement stage: needs out and eval or verdict (got {sorted(options)})")
    eval_dir = options.get("eval") or read_verdict(str(options["verdict"])).kept_eval
    refine, reason = decide_refinement(str(eval_dir), float(options.get("max_chance", MAX_CHANCE)))
    record = {"refine": refine, "reason": reason, "eval": str(eval_dir)}
    atomic_write_text(Path(str(options["out"])), json.dumps(record, indent=2) + "\n")
    log.info("pose: %s (%s)", "with ICP" if refine else "without ICP", reason)
    return record


def describe_refinement(record: Mapping[str, Any]) -> str:
    """The pose part of the recipe's last line."""
    if record["refine"]:
        return f"pose refined by ICP (dfgat-register --icp; {record['reason']})"
    return f"pose without ICP ({record['reason']})"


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
    evaluation of what it kept is the start's), out (where the kept bundle goes), max_chance
    (default MAX_CHANCE)."""
    from dfgat.weights import weights_path

    missing = [
        key for key in ("network", "start", "candidate", "candidate_eval", "out") if not options.get(key)
    ]
    if not (options.get("start_eval") or options.get("start_verdict")):
        missing.append("start_eval or start_verdict")
    if missing:
        raise ValueError(f"keep stage: needs {', '.join(missing)} (got {sorted(options)})")
    network = str(options["network"])
    start = weights_path(str(options["start"]))
    candidate, out = Path(str(options["candidate"])), Path(str(options["out"]))
    start_eval = str(options.get("start_eval") or read_verdict(str(options["start_verdict"])).kept_eval)
    start_figures = read_val_figures(start_eval)
    candidate_figures = read_val_figures(str(options["candidate_eval"]))
    max_chance = float(options.get("max_chance", MAX_CHANCE))
    keep_candidate, reason = decide(network, start_figures, candidate_figures, max_chance)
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
    refinement = None
    if options.get("refinement"):
        path = Path(str(options["refinement"]))
        try:
            refinement = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise ValueError(f"{path}: not a readable refinement record ({error})") from error
        line += "; " + describe_refinement(refinement)
    out = options.get("out")
    if out:
        atomic_write_text(Path(str(out)), line + "\n")
    return {"say": line, "verdicts": [asdict(v) for v in verdicts], "refinement": refinement}
