"""Issue 30's acceptance figures for a weights bundle, beside the same figures of another bundle
(default: the shipped one), on the same pairs and headings.

    python bench/campaign_acceptance.py logs/campaign/dfgat_campaign.pt
    python bench/campaign_acceptance.py NEW.pt --baseline OLD.pt --out logs/acceptance
    python bench/campaign_acceptance.py - --baseline-only     # the shipped weights' side alone, first

For each bundle, in <out>/<label>/ (a finished evaluation is reused):
  real_dev        dfgat-eval data=real_dev data.max_pairs_per_set=20 robustness=true
                  'methods=[fpfh_ransac,kiss_matcher,dfgat]' (64 pairs, every source turned)
  standard        the synthetic HDL-64E standard test split (dfgat-synth data=synthetic, sequences
                  08-10, dfgat-pairs), 'methods=[dfgat,dfgat_icp]', as is and turned
  table1          dfgat-recipe recipe=bench_table1 (the paper's protocol and rule, and the standard split)
  presets         the new sensor kinds' test pairs that bench/own_sensor_finetune.sh imported
                  (data/own/<drive>: the solid-state walk, the rosette walk and street drive; also
                  the HDL-64E street drive), turned, FPFH + RANSAC and KISS-Matcher beside
Then one line per acceptance line of issue 30 with the figures and whether it holds, and a table of
every outdoor row with both bundles' pair counts (line 6: none falls by more than one pair).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SHIPPED = REPO / "src" / "dfgat" / "weights" / "dfgat_synthetic.pt"
DEV_DRIVES = ("balm_os0_indoor", "kitti_raw_city_1", "kitti_raw_city_2", "mulls_kitti16")
OUTDOOR_DEV = DEV_DRIVES[1:]
PRESET_DRIVES = ("solid_state_indoor", "rosette_indoor", "rosette_drive")  # issue 29's new kinds
OUTDOOR_OWN = ("rosette_drive", "hdl64_drive")


def run(command: list[str]) -> None:
    print("$", " ".join(command), flush=True)
    subprocess.run(command, check=True, cwd=REPO)


def evaluate(folder: Path, *overrides: str) -> dict:
    """dfgat-eval into `folder` (reused when finished) -> its summary.json."""
    if not (folder / "summary.json").is_file():
        run([str(BIN / "dfgat-eval"), *overrides, f"hydra.run.dir={folder}"])
    return json.loads((folder / "summary.json").read_text())


def figures(weights: Path, out: Path, threads: int) -> dict:
    """Every evaluation of one bundle -> {name: summary}."""
    common = [f"weights={weights}", f"torch_threads={threads}"]
    found = {
        "real_dev": evaluate(
            out / "real_dev",
            "data=real_dev",
            "data.max_pairs_per_set=20",
            "robustness=true",
            "methods=[fpfh_ransac,kiss_matcher,dfgat]",
            *common,
        )
    }
    for turned in (False, True):
        found["standard_turned" if turned else "standard"] = evaluate(
            out / ("standard_turned" if turned else "standard"),
            "data=synthetic",
            "methods=[dfgat,dfgat_icp]",
            f"robustness={str(turned).lower()}",
            *common,
        )
    table1 = out / "table1"
    run([str(BIN / "dfgat-recipe"), "recipe=bench_table1", f"weights={weights}", f"runs={table1}"])
    for step in ("eval_mdgat", "eval_standard"):
        found[f"table1_{step}"] = json.loads((table1 / step / "summary.json").read_text())
    for drive in (*PRESET_DRIVES, "hdl64_drive"):
        if (REPO / "data" / "own" / drive).is_dir():
            found[f"own_{drive}"] = evaluate(
                out / f"own_{drive}",
                "data=own",
                f"data.drive={drive}",
                "protocol=own_finetune",
                "split=test",
                "robustness=true",
                "methods=[fpfh_ransac,kiss_matcher,dfgat]",
                *common,
            )
    return found


def successes(summary: dict, method: str = "dfgat", drive: str | None = None) -> tuple[int, int]:
    """(successful pairs, pairs) of `method`, over the whole evaluation or one of its sets."""
    row = (summary["sets"][drive] if drive else summary["methods"])[method]
    return round(row["success"] * row["pairs"] / 100.0), int(row["pairs"])


def ensure_synthetic_standard(threads: int) -> None:
    """The synthetic HDL-64E test drives and their standard test pairs (made once)."""
    if not (REPO / "data" / "synthetic" / "sequences" / "10").is_dir():
        run([str(BIN / "dfgat-synth"), "data=synthetic", "data.sequences=[8,9,10]", "birds_eye_png=false"])
    run([str(BIN / "dfgat-pairs"), "data=synthetic", "splits=[test]", f"num_workers={max(threads, 1)}"])


def percent(count: tuple[int, int]) -> str:
    return f"{100.0 * count[0] / max(count[1], 1):.1f} % ({count[0]}/{count[1]})"


def report(new: dict, old: dict, labels: tuple[str, str]) -> bool:
    holds = []

    def line(number: int, text: str, ok: bool) -> None:
        holds.append(ok)
        print(f"{number}. {'HOLDS' if ok else 'FALLS SHORT'}: {text}")

    dev = new["real_dev"]
    overall = successes(dev)
    drives = {drive: successes(dev, drive=drive) for drive in DEV_DRIVES}
    rre = dev["methods"]["dfgat"]["rre_deg_median"]
    line(
        1,
        f"dev default {percent(overall)} (>= 95), per drive "
        + ", ".join(f"{d} {percent(c)}" for d, c in drives.items())
        + f" (each >= 90), median RRE {rre:.3f} deg (<= 0.25)",
        100 * overall[0] >= 95 * overall[1]
        and all(100 * c[0] >= 90 * c[1] for c in drives.values())
        and rre <= 0.25,
    )
    parts, ok = [], True
    for name in ("standard", "standard_turned"):
        row_new, row_old = new[name]["methods"]["dfgat"], old[name]["methods"]["dfgat"]
        parts.append(
            f"{name} {row_new['success']:.1f} % (>= 99), RTE {row_new['rte_cm_mean']:.2f} cm, RRE "
            f"{row_new['rre_deg_mean']:.3f} deg ({labels[1]} {row_old['success']:.1f} %, "
            f"{row_old['rte_cm_mean']:.2f} cm, {row_old['rre_deg_mean']:.3f} deg)"
        )
        ok &= row_new["success"] >= 99.0
        ok &= (
            row_new["rte_cm_mean"] <= row_old["rte_cm_mean"]
            and row_new["rre_deg_mean"] <= row_old["rre_deg_mean"]
        )
    line(2, "; ".join(parts), ok)
    matching = new["table1_eval_mdgat"]["methods"]["dfgat"]["matching"]
    before = old["table1_eval_mdgat"]["methods"]["dfgat"]["matching"]
    line(
        3,
        f"Table 1 (protocol=mdgat, ground_truth=mdgat) F1 {matching['f1']:.1f} % (>= 55), P "
        f"{matching['precision']:.1f} % (>= 60) ({labels[1]} F1 {before['f1']:.1f}, P {before['precision']:.1f})",
        matching["f1"] >= 55.0 and matching["precision"] >= 60.0,
    )
    presets = {d: successes(new[f"own_{d}"]) for d in PRESET_DRIVES if f"own_{d}" in new}
    line(
        4,
        "new kinds zero-shot " + ", ".join(f"{d} {percent(c)}" for d, c in presets.items()) + " (each >= 90)",
        len(presets) == len(PRESET_DRIVES) and all(100 * c[0] >= 90 * c[1] for c in presets.values()),
    )
    rows = [(f"dev {d}", new["real_dev"], old["real_dev"], d) for d in OUTDOOR_DEV]
    rows += [(name, new[name], old[name], None) for name in ("standard", "standard_turned")]
    rows += [("table1 mdgat", new["table1_eval_mdgat"], old["table1_eval_mdgat"], None)]
    rows += [("table1 standard", new["table1_eval_standard"], old["table1_eval_standard"], None)]
    rows += [(f"own {d}", new[f"own_{d}"], old[f"own_{d}"], None) for d in OUTDOOR_OWN if f"own_{d}" in new]
    print(f"\n| outdoor row | {labels[0]} | {labels[1]} | change (pairs) |\n|---|---:|---:|---:|")
    worst = 0
    for name, a, b, drive in rows:
        count_new, count_old = successes(a, drive=drive), successes(b, drive=drive)
        worst = min(worst, count_new[0] - count_old[0])
        print(f"| {name} | {percent(count_new)} | {percent(count_old)} | {count_new[0] - count_old[0]:+d} |")
    line(6, f"outdoor rows: the largest fall is {-worst} pair(s) (<= 1)", worst >= -1)
    print("(line 5, the shipped file equal to the recipe's bundle: `cmp` them)")
    return all(holds)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("weights", type=Path, help="the bundle to judge ('-' with --baseline-only)")
    parser.add_argument(
        "--baseline", type=Path, default=SHIPPED, help="the bundle beside it (the shipped one)"
    )
    parser.add_argument("--out", type=Path, default=REPO / "logs" / "campaign" / "acceptance")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--baseline-only", action="store_true", help="evaluate the baseline alone (a later run reuses it)"
    )
    args = parser.parse_args()
    ensure_synthetic_standard(args.threads)
    labels = ("new", "baseline")
    old = figures(args.baseline.resolve(), args.out / labels[1], args.threads)
    if args.baseline_only:
        return 0
    new = figures(args.weights.resolve(), args.out / labels[0], args.threads)
    return 0 if report(new, old, labels) else 1


if __name__ == "__main__":
    sys.exit(main())
