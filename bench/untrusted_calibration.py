"""Calibrating the untrusted-result rule of dfgat-register: how many inlier correspondences the
default pose rests on for real pairs (registered or not) and for unrelated scans (of different
drives, where no pose is right), at the rule's threshold.

    python bench/untrusted_calibration.py [--root ../shared/data/real/dev] [--pairs 10] [--unrelated 30]

Prints the inlier counts of each group and, for the threshold in use and a few others, the share of
unrelated pairs refused and of registered real pairs kept.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from dfgat.data.scan_folders import PairFolderDataset
from dfgat.eval.pairs import BenchmarkPairs
from dfgat.metrics.registration import transform_errors
from dfgat.pipelines.register import DFGATRegistration
from dfgat.weights import load_weights

DEFAULT_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "dev"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", default=str(DEFAULT_ROOT))
    parser.add_argument("--pairs", type=int, default=10, help="real pairs per drive")
    parser.add_argument("--unrelated", type=int, default=30, help="pairs of scans of different drives")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    dataset = PairFolderDataset(args.root, 0.3, args.pairs)
    pipeline = DFGATRegistration(load_weights())
    registered, failed, unrelated = [], [], []
    # the real pairs as dfgat-eval robustness=true turns them (the same seeded headings)
    for pair in BenchmarkPairs(dataset, dataset.pairs(), args.seed, robustness=True):
        result, _ = pipeline.register(pair.src.astype(np.float64), pair.ref.astype(np.float64))
        rte, rre = transform_errors(result.transformation, pair.transform)
        (registered if rte < 2.0 and rre < 5.0 else failed).append(result.num_inliers)
    rng = np.random.default_rng(args.seed)
    sets = len(dataset.set_names)
    while len(unrelated) < args.unrelated:
        a, b = rng.choice(sets, 2, replace=False)
        scans = [dataset[int(k)].read_scan(int(rng.integers(len(dataset[int(k)])))).xyz for k in (a, b)]
        result, _ = pipeline.register(scans[0].astype(np.float64), scans[1].astype(np.float64))
        unrelated.append(result.num_inliers)
    print(
        f"candidates={pipeline.candidates}, solver={type(pipeline.solver).__name__}, threshold {pipeline.min_inliers}"
    )
    for name, values in (("registered real", registered), ("failed real", failed), ("unrelated", unrelated)):
        v = np.sort(values)
        print(
            f"{name} ({len(v)}): min {v.min() if len(v) else '-'}, median {np.median(v) if len(v) else '-'}, "
            f"max {v.max() if len(v) else '-'}; lowest {v[:8].tolist()}, highest {v[-5:].tolist()}"
        )
    print("| threshold | unrelated refused (%) | registered real kept (%) | failed real refused (%) |")
    print("|---:|---:|---:|---:|")
    for threshold in sorted({10, 15, 20, 25, 30, pipeline.min_inliers}):
        print(
            f"| {threshold}{' (in use)' if threshold == pipeline.min_inliers else ''} | "
            f"{100 * np.mean(np.asarray(unrelated) < threshold):.1f} | "
            f"{100 * np.mean(np.asarray(registered) >= threshold):.1f} | "
            f"{100 * np.mean(np.asarray(failed) < threshold) if failed else float('nan'):.1f} |"
        )


if __name__ == "__main__":
    main()
