"""KISS-SLAM's poses of a folder of KITTI scans (velodyne/*.bin), for bench/loop_drive.py: run by
the interpreter of KISS-SLAM's own environment (it pins an older numpy than dfgat's), so it
imports nothing of dfgat.

    .venv-kiss-slam/bin/python bench/kiss_slam_poses.py DRIVE/velodyne OUT.npy
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def main(velodyne: str, out: str) -> None:
    from kiss_slam.config import load_config
    from kiss_slam.slam import KissSLAM

    slam = KissSLAM(load_config(None))  # its defaults, as its own pipeline loads them
    scans = sorted(Path(velodyne).glob("*.bin"))
    for path in scans:
        points = np.fromfile(path, dtype=np.float32).reshape(-1, 4)[:, :3].astype(np.float64)
        slam.process_scan(points, np.zeros(0))
    # as KISS-SLAM's own pipeline ends a run: the last local map closed, then every pose optimised
    slam.generate_new_node()
    slam.local_map_graph.erase_last_local_map()
    poses, _ = slam.fine_grained_optimization()
    np.save(out, np.stack([np.asarray(pose, dtype=np.float64) for pose in poses]))


if __name__ == "__main__":
    main(*sys.argv[1:3])
