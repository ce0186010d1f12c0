"""How far the ground truth of an imported drive's pair lists (odometry + ICP) is from the true
relative poses, for a synthetic drive imported as a user's folder (its true poses never read by the
import): median and 90th percentile RTE (cm) and RRE (deg) per split.
    python bench/own_pairs_vs_truth.py data/synthetic_os0_drive data/pairs/own_os0_drive/own_finetune
With --write-poses FILE it only writes the drive's true LiDAR poses as a "SLAM poses" file (KITTI
rows, scan 0's frame) for `dfgat-recipe recipe=finetune data.poses=FILE ...` where KISS-ICP drifts too far:
    python bench/own_pairs_vs_truth.py data/synthetic_os0_indoor --write-poses logs/os0_indoor_slam_poses.txt
"""

from __future__ import annotations

import argparse

import numpy as np

from dfgat.data.kitti import KittiOdometry
from dfgat.data.pairs import pair_list_path, read_pair_list
from dfgat.geometry.se3 import invert
from dfgat.metrics.registration import transform_errors


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("truth_root", help="the KITTI root holding the drive's true poses (sequence 00)")
    parser.add_argument("pairs_dir", nargs="?", help="the imported drive's pair lists")
    parser.add_argument("--write-poses", help="write the true LiDAR poses (KITTI rows) to this file and stop")
    parser.add_argument("--splits", nargs="+", default=["train", "val", "test"])
    args = parser.parse_args()
    poses = KittiOdometry(args.truth_root)[0].lidar_poses
    if args.write_poses:
        relative = invert(poses[0]) @ poses  # (F, 4, 4): each scan in scan 0's frame
        np.savetxt(args.write_poses, relative[:, :3, :4].reshape(len(poses), 12), fmt="%.9e")
        print(f"{len(poses)} poses -> {args.write_poses}")
        return
    if args.pairs_dir is None:
        parser.error("pairs_dir is needed unless --write-poses is given")
    for split in args.splits:
        pairs = read_pair_list(pair_list_path(args.pairs_dir, split))
        errors = np.array(
            [transform_errors(p.transform, invert(poses[p.ref_frame]) @ poses[p.src_frame]) for p in pairs]
        )
        rte_cm, rre_deg = errors[:, 0] * 100.0, errors[:, 1]
        print(
            f"{split}: {len(pairs)} pairs, RTE median {np.median(rte_cm):.2f} cm p90 {np.percentile(rte_cm, 90):.2f} cm "
            f"max {rte_cm.max():.2f} cm; RRE median {np.median(rre_deg):.3f} deg p90 {np.percentile(rre_deg, 90):.3f} deg"
        )


if __name__ == "__main__":
    main()
