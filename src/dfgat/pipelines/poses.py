"""From matches to a pose: RANSAC over the matches, a weighted Kabsch refit on its inliers, a dense
fine stage on the backbone's per-point descriptors, and an optional ICP refinement on the scans, in one
result object with per-stage timings."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from dfgat.geometry.registration import icp, weighted_kabsch
from dfgat.geometry.se3 import apply
from dfgat.geometry.solvers import PoseSolver, RansacSolver


@dataclass
class RegistrationResult:
    """Like Open3D's: transformation (4, 4) src -> ref, fitness (fraction of matches that are inliers
    of the final pose), inlier_rmse (metres, over those inliers), num_matches, and seconds per stage;
    num_inliers of num_candidates: the correspondences the pose was solved from that agree with it
    (a pipeline's untrusted-result rule reads them)."""

    transformation: np.ndarray
    fitness: float
    inlier_rmse: float
    num_matches: int
    timings: dict[str, float] = field(default_factory=dict)
    num_inliers: int = 0
    num_candidates: int = 0


def _inlier_statistics(
    src_xyz: np.ndarray, ref_xyz: np.ndarray, transform: np.ndarray, distance: float
) -> tuple[np.ndarray, float, float]:
    residual = np.linalg.norm(apply(transform, src_xyz.astype(np.float64)) - ref_xyz, axis=1)
    inliers = residual < distance
    rmse = float(np.sqrt(np.mean(residual[inliers] ** 2))) if inliers.any() else 0.0
    return inliers, float(inliers.mean()) if len(residual) else 0.0, rmse


def solve_and_refit(
    solver: PoseSolver,
    src_xyz: np.ndarray,
    ref_xyz: np.ndarray,
    weights: np.ndarray,
    src_cloud: np.ndarray | None = None,
    ref_cloud: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Candidates src_xyz (K, 3), ref_xyz (K, 3) row by row with weights (K,) >= 0 -> (the src -> ref
    pose (4, 4), its inliers (K,) within the solver's distance, their RMSE): the solver's pose (the
    clouds, when given, are what it scores overlap on), then one weighted Kabsch refit on its
    inliers, kept when it loses no inlier. Fewer than 3 candidates give the identity."""
    src_xyz = np.asarray(src_xyz, dtype=np.float64)
    transform = np.eye(4)
    if len(src_xyz) >= 3:
        transform = solver.solve(src_xyz, ref_xyz, src_cloud, ref_cloud).transformation
        inliers, fitness, _ = _inlier_statistics(src_xyz, ref_xyz, transform, solver.distance)
        if inliers.sum() >= 3 and weights[inliers].sum() > 0:
            refit = weighted_kabsch(src_xyz[inliers], ref_xyz[inliers], weights[inliers])
            if _inlier_statistics(src_xyz, ref_xyz, refit, solver.distance)[1] >= fitness:
                transform = refit
    inliers, _, rmse = _inlier_statistics(src_xyz, ref_xyz, transform, solver.distance)
    return transform, inliers, rmse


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
        solver = RansacSolver(distance=inlier_distance, iterations=ransac_iterations)
        transform, _, _ = solve_and_refit(solver, src_xyz, ref_xyz, weights)
    else:
        raise ValueError(f"pose method {method!r}: expected 'ransac' or 'kabsch'")
    _, fitness, rmse = _inlier_statistics(src_xyz, ref_xyz, transform, inlier_distance)
    return RegistrationResult(transform, fitness, rmse, num_matches, {"pose": time.perf_counter() - start})


def dense_patch_matches(
    src_points: np.ndarray,
    src_descriptors: np.ndarray,
    ref_points: np.ndarray,
    ref_descriptors: np.ndarray,
    src_centres: np.ndarray,
    ref_centres: np.ndarray,
    radius: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Dense correspondences inside matched keypoint patches (GeoTransformer's fine matching, with
    nearest neighbours in descriptor space instead of its optimal transport).

    src_points: (V, 3), src_descriptors: (V, D) L2-normalised, the same for the reference (W, 3),
    (W, D); src_centres, ref_centres: (P, 3) matched keypoints row by row -> pairs (C, 2) of
    (src, ref) point indices, each a mutual descriptor nearest neighbour among the points within
    `radius` of its patch's centres (duplicates across patches kept once), and their similarity (C,).
    The pose plays no part in choosing them: only the descriptors do."""
    src_patches = cKDTree(src_points).query_ball_point(src_centres, radius, workers=-1)
    ref_patches = cKDTree(ref_points).query_ball_point(ref_centres, radius, workers=-1)
    pairs, similarity = [np.zeros((0, 2), dtype=np.int64)], [np.zeros(0)]
    for src_patch, ref_patch in zip(src_patches, ref_patches):
        if not src_patch or not ref_patch:
            continue
        src_patch, ref_patch = np.asarray(src_patch), np.asarray(ref_patch)
        scores = src_descriptors[src_patch] @ ref_descriptors[ref_patch].T  # (a, b)
        best_ref, best_src = scores.argmax(axis=1), scores.argmax(axis=0)
        mutual = np.flatnonzero(best_src[best_ref] == np.arange(len(src_patch)))
        pairs.append(np.stack([src_patch[mutual], ref_patch[best_ref[mutual]]], axis=1))
        similarity.append(scores[mutual, best_ref[mutual]])
    pairs_all, similarity_all = np.concatenate(pairs), np.concatenate(similarity)
    _, first = np.unique(pairs_all, axis=0, return_index=True)
    return pairs_all[first], similarity_all[first]


def refine_with_dense_matches(
    transform: np.ndarray,
    src_points: np.ndarray,
    ref_points: np.ndarray,
    pairs: np.ndarray,
    weights: np.ndarray,
    distances: tuple[float, ...] = (0.3, 0.3),
    min_correspondences: int = 10,
) -> tuple[np.ndarray, int]:
    """A coarse pose (4, 4) and dense correspondences (C, 2) into src_points (V, 3), ref_points
    (W, 3) with weights (C,) -> the refined pose and how many correspondences made it.

    Each round keeps the correspondences whose residual under the current pose is below its distance
    and refits a weighted Kabsch on them. The pose stays when fewer than `min_correspondences`
    survive: a handful of survivors means the coarse pose is poor, and a few clustered points can fit
    a wild rotation, where a good pair keeps hundreds (docs/benchmarks.md, "Notes moved from the
    code")."""
    used = 0
    src = src_points[pairs[:, 0]].astype(np.float64)
    ref = ref_points[pairs[:, 1]].astype(np.float64)
    weights = np.clip(np.asarray(weights, dtype=np.float64), 1e-3, None)

    for distance in distances:
        inliers = np.linalg.norm(apply(transform, src) - ref, axis=1) < distance
        if inliers.sum() < max(min_correspondences, 3):
            break
        transform, used = weighted_kabsch(src[inliers], ref[inliers], weights[inliers]), int(inliers.sum())
    return transform, used


def refine_with_icp(
    result: RegistrationResult,
    src_scan: np.ndarray,
    ref_scan: np.ndarray,
    voxel_size: float = 0.3,
    max_correspondence_distance: float = 0.6,
    max_iteration: int = 50,
    deterministic: bool = False,
) -> RegistrationResult:
    """Point-to-plane ICP of the scans (N, 3), (M, 3) from `result`'s pose; fitness and RMSE become
    ICP's, the match and candidate counts stay. `deterministic`: dfgat's own ICP, the same pose bit
    for bit on every run and thread count (`dfgat.geometry.registration.icp`)."""
    start = time.perf_counter()
    refined = icp(
        src_scan,
        ref_scan,
        init=result.transformation,
        max_correspondence_distance=max_correspondence_distance,
        max_iteration=max_iteration,
        voxel_size=voxel_size,
        method="point_to_plane",
        deterministic=deterministic,
    )
    timings = {**result.timings, "icp": time.perf_counter() - start}
    return RegistrationResult(
        refined.transformation,
        refined.fitness,
        refined.inlier_rmse,
        result.num_matches,
        timings,
        result.num_inliers,
        result.num_candidates,
    )
