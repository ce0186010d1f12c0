"""When a registration is not to be trusted: scans too sparse at the backbone's voxel size, or a pose
resting on too few inlier candidates. dfgat-register exits 3 on it, a drive marks the edge untrusted."""

from __future__ import annotations

import numpy as np

from dfgat.geometry.neighbors import cell_keys
from dfgat.pipelines.poses import RegistrationResult

# a pose resting on fewer inlier candidates, or scans with fewer occupied voxels, is not to be
# trusted: random poses of unrelated scans reach a few chance inliers among the matcher's 128
# candidates, real pairs 30+ (MIN_POSE_INLIERS); the dense candidates are several hundred, so chance
# gathers more of them (MIN_DENSE_INLIERS, calibrated by bench/untrusted_calibration.py on real
# pairs and unrelated real scans: docs/benchmarks.md)
MIN_POSE_INLIERS = 10
MIN_DENSE_INLIERS = 15
MIN_VOXELS = 200


def untrusted_reasons(
    result: RegistrationResult,
    src_scan: np.ndarray,
    ref_scan: np.ndarray,
    voxel_size: float,
    min_inliers: int = MIN_POSE_INLIERS,
) -> list[str]:
    """Why a registration cannot be trusted (empty when it can): too few occupied voxels at the
    backbone's voxel size, or fewer than `min_inliers` candidates behind the pose."""
    reasons = []
    for name, scan in (("source", src_scan), ("target", ref_scan)):
        voxels = occupied_voxels(scan, voxel_size)
        if voxels < MIN_VOXELS:
            reasons.append(
                f"the {name} scan fills {voxels} voxels of {voxel_size:g} m, at least {MIN_VOXELS} expected"
            )
    if result.num_inliers < min_inliers:
        reasons.append(
            f"the pose rests on {result.num_inliers} inlier correspondences, at least {min_inliers} expected"
        )
    return reasons


def occupied_voxels(scan: np.ndarray, voxel_size: float) -> int:
    """How many cubic cells of `voxel_size` the points (N, 3) occupy, by one key per cell
    (`cell_keys`: a row unique of a 100k-point scan sorts ten times longer, and a drive checks every
    scan in four edges)."""
    cells = np.floor(np.asarray(scan, dtype=np.float64).reshape(-1, 3) / voxel_size).astype(np.int64)
    if len(cells) == 0:
        return 0
    keys = cell_keys(cells)
    return len(np.unique(cells, axis=0)) if keys is None else len(np.unique(keys))
