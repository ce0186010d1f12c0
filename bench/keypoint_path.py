"""The keypoint path examined: does the detector earn its place, and does the matcher?

For every pair of an evaluation's data (the same pairs and seeded headings as dfgat-eval), each scan
is described once by the bundle's backbone; then for N in --keypoints:
- which N points: the detector (the backbone's score with its non-maximum suppression, as the
  matcher is trained) or a plain voxel-grid sample of N points (`dfgat.geometry.dense_matching`);
- repeatability of those points (one-way, 0.5 m: D3Feat's);
- the matcher on those points (its assignment's `pose_matches` rows -> dfgat's RANSAC, no fine
  stage): registration success and the inlier share of its mutual matches (1 m);
- the matcher's input as a re-ranker of the dense stage: the same voxel sample given to the matcher
  is the dense stage's candidate set, so the voxel rows compare the matcher's pose against dense
  mutual nearest neighbours + RANSAC over the same points (column `dense`).
Prints one table per data set.

    python bench/keypoint_path.py data=synthetic split=val robustness=true
    python bench/keypoint_path.py data=real_dev data.max_pairs_per_set=20 robustness=true
"""

from __future__ import annotations

import sys
import time

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from dfgat.cli.common import config_dir
from dfgat.data.described_scan import DescribedScan
from dfgat.eval.pairs import BenchmarkPairs, read_eval_pairs
from dfgat.eval.settings import eval_settings
from dfgat.geometry.dense_matching import voxel_grid_sample
from dfgat.geometry.registration import voxel_downsample
from dfgat.metrics.keypoints import keypoint_repeatability
from dfgat.metrics.registration import matched_inlier_ratio, transform_errors
from dfgat.models.keypoints import select_keypoints
from dfgat.pipelines.describe import describe_voxels
from dfgat.pipelines.register import DFGATRegistration
from dfgat.weights import load_weights

COUNTS = (256, 512, 1024)


def entry(points: np.ndarray, described: dict, keep: np.ndarray) -> DescribedScan:
    """A described scan restricted to the points `keep` as its keypoints (the dense arrays kept)."""
    return DescribedScan(
        xyz=points[keep].astype(np.float32),
        scores=described["scores"][keep].astype(np.float32),
        descriptors=described["descriptors"][keep].astype(np.float32),
        fpfh=np.zeros((len(keep), 33), dtype=np.float32),
        patches=np.zeros((len(keep), 32, 3), dtype=np.float32),
        global_feature=described["global_feature"].astype(np.float32),
        dense_points=points,
        dense_descriptors=described["descriptors"],
        dense_scores=described["scores"],
    )


def main(overrides: list[str]) -> None:
    torch.set_num_threads(1)
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("eval", overrides=overrides)
    dataset, pairs = read_eval_pairs(eval_settings(OmegaConf.to_container(cfg, resolve=True)))
    if cfg.num_pairs:
        pairs = pairs[: int(cfg.num_pairs)]
    weights = load_weights(cfg.weights)
    if weights.matcher.encoder.input_dims.keys() & {"fpfh", "patches"}:
        raise SystemExit("this bench feeds the matcher without FPFH or patches: use a dfgat-encoder bundle")
    matcher_pose = DFGATRegistration(weights, candidates="matcher", fine_radius=0.0)
    dense_pose = matcher_pose.variant(candidates="dense")
    radius = float(weights.inference["keypoint_radius"])
    rows: dict[tuple[str, int], list[tuple]] = {}
    start = time.perf_counter()
    for pair in BenchmarkPairs(dataset, pairs, int(cfg.seed), bool(cfg.robustness)):
        truth = pair.transform
        scans = []
        for scan in (pair.src, pair.ref):
            points = voxel_downsample(scan, weights.backbone.first_voxel_size)
            scans.append((points, describe_voxels(weights.backbone, points)))
        for count in COUNTS:
            for sampler in ("detector", "voxel"):
                entries = []
                for points, described in scans:
                    if sampler == "detector":
                        keep = select_keypoints(
                            points, described["features"], described["scores"], radius, count
                        ).numpy()
                    else:
                        keep = voxel_grid_sample(points, count)
                    entries.append(entry(points, described, keep))
                a, b = entries
                repeat = keypoint_repeatability(a.xyz, b.xyz, truth)
                matches = matcher_pose.match(a, b)
                result = matcher_pose.pose(matches)
                rte, rre = transform_errors(result.transformation, truth)
                inliers = matched_inlier_ratio(a.xyz, b.xyz, matches.mutual, truth, 1.0)
                dense_ok = np.nan
                if sampler == "voxel":
                    dense_pose.dense.samples = count
                    dense = dense_pose.pose(None, a, b)
                    d_rte, d_rre = transform_errors(dense.transformation, truth)
                    dense_ok = float(d_rte < 2.0 and d_rre < 5.0)
                rows.setdefault((sampler, count), []).append(
                    (repeat, float(rte < 2.0 and rre < 5.0), inliers, rre, dense_ok)
                )
    print(
        f"{cfg.data.name} {cfg.split}, {len(pairs)} pairs, robustness={cfg.robustness} "
        f"({time.perf_counter() - start:.0f} s); success and medians in %, RRE median in deg"
    )
    print(
        "| points | N | repeatability | matcher success | matcher inlier share | matcher median RRE | dense success (same points) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for (sampler, count), values in rows.items():
        v = np.array(values, dtype=float)
        ok = v[:, 1] == 1
        dense = "" if sampler == "detector" else f"{100 * np.nanmean(v[:, 4]):.1f}"
        print(
            f"| {sampler} | {count} | {100 * v[:, 0].mean():.1f} | {100 * v[:, 1].mean():.1f} | "
            f"{100 * np.nanmean(v[:, 2]):.1f} | {np.median(v[ok, 3]) if ok.any() else float('nan'):.3f} | {dense} |"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
