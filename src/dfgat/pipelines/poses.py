"""From matches to a pose: RANSAC over the matches, a weighted Kabsch refit on its inliers, and an
optional ICP refinement on the scans, in one result object with per-stage timings."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dfgat.geometry.features import ransac_on_correspondences
from dfgat.geometry.registration import icp, weighted_kabsch
from dfgat.geometry.se3 import apply


@dataclass
class RegistrationResult:
    """Like Open3D's: transformation (4, 4) src -> ref, fitness (fraction of matches that are inliers
    of the final pose), inlier_rmse (metres, over those inliers), num_matches, and seconds per stage."""

    transformation: np.ndarray
    fitness: float
    inlier_rmse: float
    num_matches: int
    timings: dict[str, float] = field(default_factory=dict)


def _inlier_statistics(
    src_xyz: np.ndarray, ref_xyz: np.ndarray, transform: np.ndarray, distance: float
) -> tuple[np.ndarray, float, float]:
    residual = np.linalg.norm(apply(transform, src_xyz.astype(np.float64)) - ref_xyz, axis=1)
    inliers = residual < distance
    rmse = float(np.sqrt(np.mean(residual[inliers] ** 2))) if inliers.any() else 0.0
    return inliers, float(inliers.mean()) if len(residual) else 0.0, rmse


def pose_from_matches(
    src_xyz: np.ndarray,
    ref_xyz: np.ndarray,
    confidence: np.ndarray | None = None,
    method: str = "ransac",
    inlier_distance: float = 0.6,
    ransac_iterations: int = 50_000,
) -> RegistrationResult:
    """Matched points src_xyz: (K, 3), ref_xyz: (K, 3) row by row, confidence: (K,) >= 0 (e.g. the
    assignment's probabilities) -> the src -> ref pose.

    method 'kabsch': one weighted Kabsch over every match (for clean matches); 'ransac': RANSAC on the
    matches, then a weighted Kabsch refit on RANSAC's inliers, kept when it does not lose inliers.
    """
    start = time.perf_counter()
    num_matches = len(src_xyz)
    weights = np.ones(num_matches) if confidence is None else np.asarray(confidence, dtype=np.float64)
    if num_matches < 3:
        return RegistrationResult(np.eye(4), 0.0, 0.0, num_matches, {"pose": time.perf_counter() - start})
    if method == "kabsch":
        transform = weighted_kabsch(src_xyz, ref_xyz, weights)
    elif method == "ransac":
        pairs = np.stack([np.arange(num_matches), np.arange(num_matches)], axis=1)
        transform = ransac_on_correspondences(
            src_xyz, ref_xyz, pairs, distance=inlier_distance, max_iteration=ransac_iterations
        ).transformation
        inliers, fitness, _ = _inlier_statistics(src_xyz, ref_xyz, transform, inlier_distance)
        if inliers.sum() >= 3 and weights[inliers].sum() > 0:
            refit = weighted_kabsch(src_xyz[inliers], ref_xyz[inliers], weights[inliers])
            if _inlier_statistics(src_xyz, ref_xyz, refit, inlier_distance)[1] >= fitness:
                transform = refit
    else:
        raise ValueError(f"pose method {method!r}: expected 'ransac' or 'kabsch'")
    _, fitness, rmse = _inlier_statistics(src_xyz, ref_xyz, transform, inlier_distance)
    return RegistrationResult(transform, fitness, rmse, num_matches, {"pose": time.perf_counter() - start})


def refine_with_icp(
    result: RegistrationResult,
    src_scan: np.ndarray,
    ref_scan: np.ndarray,
    voxel_size: float = 0.3,
    max_correspondence_distance: float = 0.6,
    max_iteration: int = 50,
) -> RegistrationResult:
    """Point-to-plane ICP of the scans (N, 3), (M, 3) from `result`'s pose; fitness and RMSE become
    ICP's, the match count stays."""
    start = time.perf_counter()
    refined = icp(
        src_scan,
        ref_scan,
        init=result.transformation,
        max_correspondence_distance=max_correspondence_distance,
        max_iteration=max_iteration,
        voxel_size=voxel_size,
        method="point_to_plane",
    )
    timings = {**result.timings, "icp": time.perf_counter() - start}
    return RegistrationResult(
        refined.transformation, refined.fitness, refined.inlier_rmse, result.num_matches, timings
    )
