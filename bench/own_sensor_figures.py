"""The before / after table of fine-tunes on own drives (bench/own_sensor_finetune.sh): for every
recipe run folder under ROOT, its pairs per split, the test success of FPFH + RANSAC, KISS-Matcher and
DFGAT before (the starting weights, without and with ICP) and after (what the recipe kept: its
networks without ICP, and with the pose the recipe chose for the drive), and the recipe's choice.
    python bench/own_sensor_figures.py logs/own_sensor
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

SPLITS = ("train", "val", "test")


def methods(eval_dir: Path) -> dict:
    path = eval_dir / "summary.json"
    return json.loads(path.read_text())["methods"] if path.is_file() else {}


def pair_counts(run: Path) -> dict[str, int]:
    """Pairs per split, as the run's pairs step logged them ("train: 363 pairs (built, ...)")."""
    log = run / "pairs" / "pairs.log"
    text = log.read_text() if log.is_file() else ""
    return {split: int(count) for split, count in re.findall(r"\b(train|val|test): (\d+) pairs \(", text)}


def success(row: dict | None, errors: bool = False) -> str:
    """'92.2', or with `errors` '92.2 (14.4 cm, 0.71 deg)': success and the median errors of its successes."""
    if not row:
        return ""
    text = f"{row['success']:.1f}"
    return text + (f" ({row['rte_cm_median']:.1f} cm, {row['rre_deg_median']:.2f} deg)" if errors else "")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("root", type=Path)
    args = parser.parse_args()
    print(
        "| drive | train / val / test pairs | FPFH + RANSAC | KISS-Matcher | DFGAT before | DFGAT + ICP before "
        "| DFGAT after | DFGAT after, the recipe's pose | kept |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---|")
    for run in sorted(path for path in args.root.iterdir() if (path / "eval_before").is_dir()):
        before, after = methods(run / "eval_before"), methods(run / "eval_after")
        counts = pair_counts(run)
        kept = (run / "kept.txt").read_text().strip() if (run / "kept.txt").is_file() else "(not finished)"
        refinement = run / "refinement.json"
        refine = refinement.is_file() and json.loads(refinement.read_text())["refine"]
        print(
            f"| {run.name} | {' / '.join(str(counts.get(s, '?')) for s in SPLITS)} "
            f"| {success(before.get('fpfh_ransac'))} | {success(before.get('kiss_matcher'))} "
            f"| {success(before.get('dfgat'), True)} | {success(before.get('dfgat_icp'), True)} "
            f"| {success(after.get('dfgat'), True)} "
            f"| {success(after.get('dfgat_icp' if refine else 'dfgat'), True)} | {kept} |"
        )


if __name__ == "__main__":
    main()
