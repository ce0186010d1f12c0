"""The before / after table of fine-tunes on own drives (bench/own_sensor_finetune.sh): for every
recipe run folder under ROOT, its pairs per split, the test success of FPFH + RANSAC, KISS-Matcher and
DFGAT before (the starting weights) and after (what the recipe kept), and the recipe's choice.
    python bench/own_sensor_figures.py logs/own_sensor
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

SPLITS = ("train", "val", "test")


def methods(eval_dir: Path) -> dict:
    path = eval_dir / "summary.json"
    return json.loads(path.read_text())["methods"] if path.is_file() else {}


def pair_counts(run: Path) -> dict[str, int]:
    """Pairs per split, from the pair lists the run's recipe built (the pairs step's Hydra record)."""
    overrides = run / "pairs" / ".hydra" / "config.yaml"
    counts = {}
    if overrides.is_file():
        import yaml

        config = yaml.safe_load(overrides.read_text())
        pairs_dir = Path(config["paths"]["pairs_dir"])
        for split in SPLITS:
            path = pairs_dir / f"{split}.tsv"
            if path.is_file():
                counts[split] = sum(
                    1 for line in path.read_text().splitlines() if line and not line.startswith("#")
                )
    return counts


def success(row: dict | None) -> str:
    return "" if not row else f"{row['success']:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("root", type=Path)
    args = parser.parse_args()
    print(
        "| drive | train / val / test pairs | FPFH + RANSAC | KISS-Matcher | DFGAT before | DFGAT after | kept |"
    )
    print("|---|---|---:|---:|---:|---:|---|")
    for run in sorted(path for path in args.root.iterdir() if (path / "eval_before").is_dir()):
        before, after = methods(run / "eval_before"), methods(run / "eval_after")
        counts = pair_counts(run)
        kept = (run / "kept.txt").read_text().strip() if (run / "kept.txt").is_file() else "(not finished)"
        print(
            f"| {run.name} | {' / '.join(str(counts.get(s, '?')) for s in SPLITS)} "
            f"| {success(before.get('fpfh_ransac'))} | {success(before.get('kiss_matcher'))} "
            f"| {success(before.get('dfgat'))} | {success(after.get('dfgat'))} | {kept} |"
        )


if __name__ == "__main__":
    main()
