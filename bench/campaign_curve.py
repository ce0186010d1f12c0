"""The campaign's val curve (recipe=campaign, issue 30): the backbone being trained, judged as it goes.

Each call evaluates the backbone's current last.ckpt once (a point per global step; a step already
on the curve is not evaluated again), bundled with the shipped matcher, on the shared real dev drives
(`data=real_dev`, 20 pairs a drive at most, every source at a seeded random heading): success per
drive of the backbone's keypoints + RANSAC and of the full default (dfgat); beside it the synthetic
val success the training logged at that epoch (keypoints + RANSAC on 60 campaign val pairs, random
headings). `--start` adds the starting point: the shipped weights themselves, at step 0. With
`--presets`, also the test pairs of the new sensor kinds' drives that bench/own_sensor_finetune.sh
imported (data/own/<drive>: the solid-state walk, the rosette walk and street drive; DFGAT at random
headings, as issue 29's zero-shot column). The table is printed in Markdown (docs/benchmarks.md)
from <runs>/curve/curve.jsonl.
    python bench/campaign_curve.py logs/campaign --start      # once: the shipped weights
    python bench/campaign_curve.py logs/campaign              # every hour or so while it trains
    python bench/campaign_curve.py logs/campaign --table      # print only
    python bench/campaign_curve.py logs/campaign --matcher matcher_k256   # the matcher step's curve
With `--matcher RUN` the point is the matcher being trained (<runs>/RUN/checkpoints/last.ckpt) on
the new backbone (the recipe's backbone/best), bundled as the recipe's bundle step bundles it, and
the synthetic val figures are the matcher's (val/success of the full matcher, val/f1); its curve is
<runs>/curve/RUN.jsonl.
The dev drives are a yardstick here, never the selection: the recipe keeps its checkpoint by the
synthetic val split.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import torch

DRIVES = ("balm_os0_indoor", "kitti_raw_city_1", "kitti_raw_city_2", "mulls_kitti16")  # data=real_dev's order
SHIPPED = Path(__file__).resolve().parents[1] / "src" / "dfgat" / "weights" / "dfgat_synthetic.pt"
METHODS = ("keypoints_ransac", "dfgat")
PRESET_DRIVES = ("solid_state_indoor", "rosette_indoor", "rosette_drive")  # data/own/<drive>, issue 29


def run(command: list[str]) -> None:
    print("$", " ".join(command), flush=True)
    subprocess.run(command, check=True)


def checkpoint_step(path: Path) -> tuple[int, int]:
    """(global step, epoch) of a Lightning checkpoint."""
    checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    return int(checkpoint["global_step"]), int(checkpoint["epoch"])


def per_drive_success(eval_dir: Path) -> dict[str, dict[str, float]]:
    """method -> {drive: success %, 'all': success %} from an evaluation's pairs.csv."""
    rows = list(csv.DictReader((eval_dir / "pairs.csv").open()))
    table: dict[str, dict[str, float]] = {}
    for method in METHODS:
        mine = [row for row in rows if row["method"] == method]
        by_drive = {
            drive: [float(row["success"]) for row in mine if int(row["sequence"]) == index]
            for index, drive in enumerate(DRIVES)
        }
        table[method] = {drive: 100.0 * sum(v) / len(v) for drive, v in by_drive.items() if v}
        table[method]["all"] = 100.0 * sum(float(row["success"]) for row in mine) / max(len(mine), 1)
        table[method]["pairs"] = len(mine)
    summary = json.loads((eval_dir / "summary.json").read_text())["methods"]
    table["dfgat"]["rre_deg_median"] = summary["dfgat"]["rre_deg_median"]
    return table


def synthetic_val(runs: Path, epoch: int, run: str = "backbone") -> dict[str, float]:
    """The training log's val/success and val/selection (and a matcher's val/f1, precision) at
    `epoch` (the CSV logger's metrics)."""
    found: dict[str, float] = {}
    for metrics in sorted((runs / run / "csv").glob("**/metrics.csv")):
        for row in csv.DictReader(metrics.open()):
            if row.get("epoch") and int(float(row["epoch"])) == epoch:
                for key in ("val/success", "val/selection", "real/success", "val/f1", "val/precision"):
                    if row.get(key):
                        found[key] = float(row[key])
    return found


def evaluate(
    runs: Path,
    label: str,
    weights: Path,
    step: int,
    epoch: int | None,
    threads: int,
    presets: bool = False,
    run_name: str = "backbone",
) -> dict:
    folder = runs / "curve" / label
    eval_dir = folder / "real_dev"
    if not (eval_dir / "summary.json").is_file():
        run(
            [
                str(Path(sys.executable).with_name("dfgat-eval")),
                "data=real_dev",
                "data.max_pairs_per_set=20",
                "robustness=true",
                f"methods=[{','.join(METHODS)}]",
                f"weights={weights}",
                f"torch_threads={threads}",
                f"hydra.run.dir={eval_dir}",
            ]
        )
    point = {"label": label, "step": step, "epoch": epoch, "real_dev": per_drive_success(eval_dir)}
    if presets:
        point["presets"] = {}
        for drive in PRESET_DRIVES:
            if not (Path("data/own") / drive).is_dir():
                continue
            drive_dir = folder / drive
            if not (drive_dir / "summary.json").is_file():
                run(
                    [
                        str(Path(sys.executable).with_name("dfgat-eval")),
                        "data=own",
                        f"data.drive={drive}",
                        "protocol=own_finetune",
                        "split=test",
                        "robustness=true",
                        "methods=[keypoints_ransac,dfgat]",
                        f"weights={weights}",
                        f"torch_threads={threads}",
                        f"hydra.run.dir={drive_dir}",
                    ]
                )
            rows = json.loads((drive_dir / "summary.json").read_text())["methods"]
            point["presets"][drive] = {method: rows[method]["success"] for method in METHODS}
    if epoch is not None:
        point["synthetic_val"] = synthetic_val(runs, epoch, run_name)
    point["evaluated_at"] = time.strftime("%Y-%m-%d %H:%M")
    return point


def export(folder: Path, last: Path) -> Path:
    """A copy of last.ckpt (training may replace it meanwhile) bundled with the shipped matcher."""
    folder.mkdir(parents=True, exist_ok=True)
    frozen = folder / "last.ckpt"
    frozen.write_bytes(last.read_bytes())
    weights = folder / "weights.pt"
    if not weights.is_file():
        run(
            [
                sys.executable,
                "-m",
                "dfgat.weights",
                "export",
                "--backbone",
                str(frozen),
                "--matcher",
                str(SHIPPED),
                "--out",
                str(weights),
                "--keypoint-radius",
                "1.5",
                "--data",
                "synthetic_campaign (backbone); the shipped matcher",
                "--commands",
                "bench/campaign_curve.py",
            ]
        )
    return weights


def export_matcher(folder: Path, runs: Path, run_name: str) -> Path:
    """A copy of the matcher's last.ckpt bundled with the recipe's chosen backbone, with the
    inference settings the recipe's bundle step would give it (its keypoint count, radius 1.5 m)."""
    from dfgat.weights import export_weights
    from dfgat.workflow.choose import trained_keypoints
    from dfgat.workflow.handover import chosen_checkpoint

    folder.mkdir(parents=True, exist_ok=True)
    frozen = folder / "last.ckpt"
    frozen.write_bytes((runs / run_name / "checkpoints" / "last.ckpt").read_bytes())
    weights = folder / "weights.pt"
    if not weights.is_file():
        export_weights(
            chosen_checkpoint(runs / "backbone", "best"),
            frozen,
            weights,
            inference={"num_keypoints": trained_keypoints(runs / run_name), "keypoint_radius": 1.5},
            metadata={
                "data": "synthetic_campaign (backbone and matcher)",
                "commands": "bench/campaign_curve.py",
            },
        )
    return weights


def read_curve(path: Path) -> list[dict]:
    return (
        [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []
    )


def print_table(points: list[dict]) -> None:
    print(
        "| point | evaluated | step | synthetic val (kp + RANSAC) | dev kp + RANSAC: all / balm / city 1 / city 2 / mulls "
        "| dev default: all / balm / city 1 / city 2 / mulls | default median RRE "
        "| new kinds, kp + RANSAC: solid-state walk / rosette walk / rosette street "
        "| new kinds, default: solid-state walk / rosette walk / rosette street |"
    )
    print("|---|---|---:|---:|---|---|---:|---|---|")
    for point in sorted(points, key=lambda p: p["step"]):
        dev = point["real_dev"]
        cells = []
        for method in METHODS:
            row = dev[method]
            cells.append(" / ".join(f"{row[key]:.1f}" if key in row else "-" for key in ("all", *DRIVES)))
        val = point.get("synthetic_val", {}).get("val/success")
        val = None if val is None else 100.0 * val  # logged as a share
        f1 = point.get("synthetic_val", {}).get("val/f1")
        shown = "-" if val is None else f"{val:.1f}" + ("" if f1 is None else f" (F1 {100.0 * f1:.1f})")
        presets = point.get("presets", {})
        print(
            f"| {point['label']} | {point.get('evaluated_at', '-')} | {point['step']} | {shown} | {cells[0]} | {cells[1]} "
            f"| {dev['dfgat']['rre_deg_median']:.2f} deg "
            + "".join(
                f"| {' / '.join(f'{presets[d][m]:.1f}' if d in presets else '-' for d in PRESET_DRIVES)} "
                for m in METHODS
            )
            + "|"
        )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("runs", type=Path, help="the campaign's run folder (recipe=campaign runs=...)")
    parser.add_argument("--start", action="store_true", help="evaluate the shipped weights as step 0")
    parser.add_argument("--table", action="store_true", help="print the curve, evaluate nothing")
    parser.add_argument("--threads", type=int, default=1, help="torch threads of the evaluation")
    parser.add_argument("--presets", action="store_true", help="also the new sensor kinds' drives (data/own)")
    parser.add_argument("--matcher", default=None, help="the matcher step's run (matcher_k256, matcher_k512)")
    args = parser.parse_args()
    run_name = args.matcher or "backbone"
    curve_path = args.runs / "curve" / ("curve.jsonl" if args.matcher is None else f"{args.matcher}.jsonl")
    points = read_curve(curve_path)
    if not args.table:
        by_step = {point["step"]: point for point in points}
        if args.start:
            by_step.setdefault(0, None)
            labels = {0: ("shipped", SHIPPED, None)}
        else:
            last = args.runs / run_name / "checkpoints" / "last.ckpt"
            if not last.is_file():
                raise SystemExit(f"error: {last} does not exist yet: {run_name} has not finished an epoch")
            step, epoch = checkpoint_step(last)
            label = f"epoch_{epoch:03d}" if args.matcher is None else f"{args.matcher}_epoch_{epoch:03d}"
            if step not in by_step:
                by_step[step] = None
                if args.matcher is None:
                    export(args.runs / "curve" / label, last)
                else:
                    export_matcher(args.runs / "curve" / label, args.runs, args.matcher)
            labels = {step: (label, args.runs / "curve" / label / "weights.pt", epoch)}
        for step, point in sorted(by_step.items()):
            if point is not None and (not args.presets or "presets" in point):
                continue  # on the curve already
            label, weights, epoch = labels.get(step) or (
                point["label"],
                SHIPPED
                if point["label"] == "shipped"
                else args.runs / "curve" / point["label"] / "weights.pt",
                point["epoch"],
            )
            by_step[step] = evaluate(
                args.runs, label, weights, step, epoch, args.threads, args.presets, run_name
            )
        points = [by_step[step] for step in sorted(by_step)]
        curve_path.parent.mkdir(parents=True, exist_ok=True)
        curve_path.write_text("".join(json.dumps(point) + "\n" for point in points))
    print_table(points)


if __name__ == "__main__":
    main()
