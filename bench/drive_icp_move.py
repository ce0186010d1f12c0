"""How far an edge's ICP may move DFGAT's pose before the drive refuses it
(`odometry.registration.max_icp_move_m`): consecutive keyframes (every 5th scan) of synthetic drives,
each registered by the shipped weights, refined by the drive's ICP rounds (1.0 m, then 0.3 m), and
the pose error against the truth when the ICP pose is taken only where it moved DFGAT's by at most
each threshold (and 2 deg).

    python bench/loop_drive.py --frames 1200                       # the VLP-16 drives first
    python bench/drive_icp_move.py data/loop_drives/out_and_back_vlp16_1200_s0:0 data/synthetic:8

A 16-beam sensor's rings slide ICP towards no motion (tens of cm at 4 m keyframes): a large
threshold lets the slides in; a tiny one refuses the centimetre corrections ICP brings to a 64-beam
scan (HDL-64E: 5 cm -> 0.3 cm).
"""

from __future__ import annotations

import argparse

import numpy as np

THRESHOLDS_M = (float("inf"), 0.5, 0.2, 0.15, 0.1, 0.05, -1.0)  # -1: ICP never taken


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("drives", nargs="+", help="ROOT:SEQUENCE of KITTI-layout drives with poses")
    parser.add_argument("--pairs", type=int, default=20, help="keyframe pairs per drive, spread over it")
    parser.add_argument("--stride", type=int, default=5, help="keyframes: every N-th scan")
    args = parser.parse_args()
    from dfgat.data.kitti import KittiOdometry
    from dfgat.geometry.se3 import invert, pose_difference
    from dfgat.pipelines.drive_odometry import DriveOdometrySettings, refine_edge
    from dfgat.pipelines.register import DFGATRegistration
    from dfgat.weights import load_weights

    pipeline = DFGATRegistration(load_weights())
    distances = DriveOdometrySettings().icp_distances
    print("| drive | ICP taken when it moves dfgat's pose by at most | median cm / deg | mean cm | p90 cm |")
    print("|---|---|---|---:|---:|")
    for spec in args.drives:
        root, sequence = spec.rsplit(":", 1)
        drive = KittiOdometry(root)[int(sequence)]
        truth = invert(drive.lidar_poses[0]) @ drive.lidar_poses
        frames = np.arange(0, len(drive), args.stride)
        found = []
        for k in np.linspace(0, len(frames) - 2, args.pairs).astype(int):
            source, target = int(frames[k + 1]), int(frames[k])
            src = drive.read_scan(source).xyz.astype(np.float64)
            ref = drive.read_scan(target).xyz.astype(np.float64)
            true = invert(truth[target]) @ truth[source]
            result, _ = pipeline.register(src, ref)
            refined, _ = refine_edge(src, ref, result.transformation, distances)
            found.append(
                (
                    pose_difference(result.transformation, true),
                    pose_difference(refined, true),
                    pose_difference(refined, result.transformation),
                )
            )
        for threshold in THRESHOLDS_M:
            errors = np.array(
                [icp if move[0] <= threshold and move[1] <= 2.0 else own for own, icp, move in found]
            )
            label = (
                "always" if threshold == float("inf") else ("never" if threshold < 0 else f"{threshold:g} m")
            )
            print(
                f"| {spec} | {label} | {100 * np.median(errors[:, 0]):.1f} / {np.median(errors[:, 1]):.3f} | "
                f"{100 * errors[:, 0].mean():.1f} | {100 * np.percentile(errors[:, 0], 90):.1f} |"
            )


if __name__ == "__main__":
    main()
