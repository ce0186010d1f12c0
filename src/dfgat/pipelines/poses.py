"""The pose maths of a registration, coarse to fine: a solver over the candidates and a weighted
Kabsch refit on its inliers (`solve_and_refit`), the refit on the matcher's best matches
(`refit_on_best_matches`), the dense fine stage inside matched patches (`refine_on_dense_patches`
over `dense_patch_matches` and `refine_with_dense_matches`) and an optional ICP refinement
(`refine_with_icp`), with the result object and its per-stage timings."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from dfgat.data.described_scan import DescribedScan
from dfgat.geometry.registration import icp, weighted_kabsch
from dfgat.geometry.se3 import apply
from dfgat.geometry.solvers import PoseSolver


@dataclass
class RegistrationResult:
    """transformation (4, 4) src -> ref; fitness: the share of the correspondences the pose was solved
    from that agree with it (dfgat's one meaning of fitness), inlier_rmse (metres, over those); the
    scans' overlap after an ICP refinement is icp_fitness, its RMSE icp_rmse (nan without ICP);
    num_matches, seconds per stage; num_inliers of num_candidates: the correspondences that agree
    (a pipeline's untrusted-result rule reads them)."""

    transformation: np.ndarray
    fitness: float
    inlier_rmse: float
    num_matches: int
    timings: dict[str, float] = field(default_factory=dict)
    num_inliers: int = 0
    num_candidates: int = 0
    icp_fitness: float = float("nan")
    icp_rmse: float = float("nan")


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
        solved = solver.solve(src_xyz, ref_xyz, src_cloud, ref_cloud)  # its inliers: at solver.distance
        transform, inliers = solved.transformation, solved.inliers
        fitness = float(inliers.mean())
        if inliers.sum() >= 3 and weights[inliers].sum() > 0:
            refit = weighted_kabsch(src_xyz[inliers], ref_xyz[inliers], weights[inliers])
            if _inlier_statistics(src_xyz, ref_xyz, refit, solver.distance)[1] >= fitness:
                transform = refit
    inliers, _, rmse = _inlier_statistics(src_xyz, ref_xyz, transform, solver.distance)
    return transform, inliers, rmse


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
    """Point-to-plane ICP of the scans (N, 3), (M, 3) from `result`'s pose; the ICP's fitness (the
    share of source points within reach of the reference) and RMSE are kept beside the matches'
    fitness, RMSE and counts. `deterministic`: dfgat's own ICP, the same pose bit for bit on every
    run and thread count (`dfgat.geometry.registration.icp`)."""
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
        result.fitness,
        result.inlier_rmse,
        result.num_matches,
        timings,
        result.num_inliers,
        result.num_candidates,
        icp_fitness=refined.fitness,
        icp_rmse=refined.inlier_rmse,
    )


def refit_on_best_matches(
    transformation: np.ndarray,
    src_kp: np.ndarray,
    ref_kp: np.ndarray,
    probability: np.ndarray,
    inlier_distance: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The refit: a pose (4, 4), keypoints (M, 3), (N, 3) and the assignment probabilities (M, N)
    -> (the refitted pose (4, 4), its matches (K, 2) as (src, ref) indices).

    Every row's and every column's best real match (M + N pairs, a pair may come twice) that is an
    inlier of the pose (residual under `inlier_distance`); one weighted Kabsch over those, weighted by
    their probabilities. It averages the keypoints' grid noise over up to M + N matches instead of
    RANSAC's inliers alone. Under 3 inliers, or with no weight on them, the pose is returned as it
    is (a rigid fit needs 3 points)."""
    rows, cols = np.arange(len(src_kp)), np.arange(len(ref_kp))
    both = np.concatenate(
        [np.stack([rows, probability.argmax(axis=1)], 1), np.stack([probability.argmax(axis=0), cols], 1)]
    )
    weights = probability[both[:, 0], both[:, 1]]
    residual = np.linalg.norm(apply(transformation, src_kp[both[:, 0]]) - ref_kp[both[:, 1]], axis=1)
    inliers = residual < inlier_distance
    if inliers.sum() >= 3 and weights[inliers].sum() > 0:
        transformation = weighted_kabsch(src_kp[both[inliers, 0]], ref_kp[both[inliers, 1]], weights[inliers])
    return transformation, both[inliers]


def refine_on_dense_patches(
    transformation: np.ndarray,
    src: DescribedScan,
    ref: DescribedScan,
    src_centres: np.ndarray,
    ref_centres: np.ndarray,
    fine_radius: float,
    fine_distances: tuple[float, ...],
) -> np.ndarray:
    """The fine stage (module docstring): a pose (4, 4), the two described scans with their dense
    points and descriptors, and the centres (P, 3), (P, 3) of the patch pairs (inlier correspondences
    of the pose, row by row) -> the pose (4, 4) refitted on the dense matches inside those patches,
    one round per distance."""
    centres = np.unique(np.concatenate([src_centres, ref_centres], axis=1), axis=0)
    dense_pairs, similarity = dense_patch_matches(
        src.dense_points,
        src.dense_descriptors,
        ref.dense_points,
        ref.dense_descriptors,
        centres[:, :3],
        centres[:, 3:],
        fine_radius,
    )
    refined, _ = refine_with_dense_matches(
        transformation, src.dense_points, ref.dense_points, dense_pairs, similarity, fine_distances
    )
    return refined
