"""A seeded, vectorised RANSAC over given correspondences: bit-identical results on repeat and for any
thread count (Open3D's parallel RANSAC is not: its threads race for the best hypothesis).

Hypotheses are drawn in fixed-size batches from one numpy generator, so the same seed draws the same
hypotheses whatever the machine; each is checked as Open3D's checkers do (edge-length similarity 0.9,
every sampled match within `distance` after the fit) and counted by its inliers among all matches.
Like Open3D, the winner is then chosen by geometric overlap: the share of all source points with a
reference point within `distance` (a wrong pose can gather a few chance match inliers, it rarely
overlaps the clouds); only the few hypotheses of a batch with the most match inliers are scored that
way, in one KD-tree query of their moved clouds (which keeps a batch cheap). The best (largest overlap, then
lowest RMSE, then first drawn) is refitted on its match inliers when that does not lose overlap. The loop stops at
`max_iteration` hypotheses or when the best inlier share w makes more draws pointless at `confidence`
(k >= log(1 - confidence) / log(1 - w^3), Open3D's rule). Arithmetic is float64 elementwise numpy (no
BLAS reductions), which is what keeps results independent of the thread count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

SAMPLE_SIZE = 3
EDGE_SIMILARITY = 0.9  # Open3D's CorrespondenceCheckerBasedOnEdgeLength(0.9)
OVERLAP_CANDIDATES = 8  # hypotheses per batch scored by overlap, the ones with the most match inliers


@dataclass
class RansacResult:
    transformation: np.ndarray  # (4, 4) src -> ref
    fitness: float  # inlier share of the correspondences
    inlier_rmse: float
    num_correspondences: int


def batched_kabsch(src: np.ndarray, ref: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """src, ref: (B, K, 3) matched points, weights: (B, K) or None -> (B, 4, 4) least-squares rigid
    transforms src -> ref, with the reflection fix (det R = +1)."""
    if weights is None:
        weights = np.ones(src.shape[:2])
    weights = weights / np.maximum(weights.sum(axis=1, keepdims=True), 1e-12)
    src_centre = (weights[..., None] * src).sum(axis=1)
    ref_centre = (weights[..., None] * ref).sum(axis=1)
    src_c, ref_c = src - src_centre[:, None], ref - ref_centre[:, None]
    covariance = (weights[..., None, None] * src_c[..., :, None] * ref_c[..., None, :]).sum(axis=1)
    u, _, vt = np.linalg.svd(covariance)
    sign = np.sign(np.linalg.det(np.transpose(vt, (0, 2, 1)) @ np.transpose(u, (0, 2, 1))))
    sign[sign == 0] = 1.0
    fix = np.tile(np.eye(3), (len(src), 1, 1))
    fix[:, 2, 2] = sign
    rotation = np.transpose(vt, (0, 2, 1)) @ fix @ np.transpose(u, (0, 2, 1))
    transforms = np.tile(np.eye(4), (len(src), 1, 1))
    transforms[:, :3, :3] = rotation
    transforms[:, :3, 3] = ref_centre - (rotation * src_centre[:, None, :]).sum(axis=2)
    return transforms


def _residuals(transforms: np.ndarray, src: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """transforms (B, 4, 4), src/ref (K, 3) -> (B, K) distances |T src_k - ref_k| (elementwise sums)."""
    moved = (transforms[:, None, :3, :3] * src[None, :, None, :]).sum(axis=3) + transforms[:, None, :3, 3]
    return np.sqrt(((moved - ref[None]) ** 2).sum(axis=2))


def _edge_lengths(points: np.ndarray) -> np.ndarray:
    """(B, 3, 3) sampled points -> (B, 3) lengths of the edges 01, 02, 12."""
    pairs = ((0, 1), (0, 2), (1, 2))
    return np.stack([np.sqrt(((points[:, i] - points[:, j]) ** 2).sum(axis=1)) for i, j in pairs], axis=1)


def ransac_on_correspondences(
    src_xyz: np.ndarray,
    ref_xyz: np.ndarray,
    correspondences: np.ndarray,
    distance: float = 0.6,
    max_iteration: int = 50_000,
    confidence: float = 0.999,
    seed: int | None = 0,
    batch_size: int = 1024,
) -> RansacResult:
    """RANSAC over given matches (keypoints' mutual nearest neighbours, or a matcher's output).

    src_xyz: (N, 3), ref_xyz: (M, 3), correspondences: (K, 2) int (src index, ref index)
    -> RansacResult; fewer than 3 matches, or no hypothesis that passes the checks, give the identity
    with fitness 0."""
    correspondences = np.asarray(correspondences, dtype=np.int64).reshape(-1, 2)
    count = len(correspondences)
    identity = RansacResult(np.eye(4), 0.0, 0.0, count)
    if count < SAMPLE_SIZE:
        return identity
    src_points = np.asarray(src_xyz, dtype=np.float64).reshape(-1, 3)
    ref_points = np.asarray(ref_xyz, dtype=np.float64).reshape(-1, 3)
    src, ref = src_points[correspondences[:, 0]], ref_points[correspondences[:, 1]]
    ref_tree = cKDTree(ref_points)

    def overlaps(transforms: np.ndarray) -> list[tuple[int, float]]:
        """(H, 4, 4) -> per transform (source points within `distance` of a reference point, their
        RMSE). One tree query for all H (split over the cores: each point's answer is the same on any
        thread count), the sums row by row as for one transform."""
        moved = (transforms[:, None, :3, :3] * src_points[None, :, None, :]).sum(axis=3)
        moved += transforms[:, None, :3, 3]
        gaps, _ = ref_tree.query(moved.reshape(-1, 3), distance_upper_bound=distance, workers=-1)
        found = []
        for row in gaps.reshape(len(transforms), len(src_points)):
            close = row[np.isfinite(row)]
            found.append((len(close), float(np.sqrt((close**2).mean())) if len(close) else 0.0))
        return found

    rng = np.random.default_rng(0 if seed is None else seed)
    best: tuple[int, float, float, np.ndarray] | None = None  # (overlap, -rmse, inlier share, transform)
    drawn, needed = 0, max_iteration
    while drawn < min(max_iteration, needed):
        size = min(batch_size, max_iteration - drawn)
        samples = rng.integers(0, count, size=(size, SAMPLE_SIZE))
        drawn += size
        distinct = (
            (samples[:, 0] != samples[:, 1])
            & (samples[:, 0] != samples[:, 2])
            & (samples[:, 1] != samples[:, 2])
        )
        src_edges, ref_edges = _edge_lengths(src[samples]), _edge_lengths(ref[samples])
        similar = ((src_edges > EDGE_SIMILARITY * ref_edges) & (ref_edges > EDGE_SIMILARITY * src_edges)).all(
            axis=1
        )
        keep = np.flatnonzero(distinct & similar)
        if not len(keep):
            continue
        transforms = batched_kabsch(src[samples[keep]], ref[samples[keep]])
        residuals = _residuals(transforms, src, ref)
        sampled_ok = (np.take_along_axis(residuals, samples[keep], axis=1) < distance).all(axis=1)
        inliers = np.where(sampled_ok, (residuals < distance).sum(axis=1), 0)
        # the batch's hypotheses with the most match inliers (ties: first drawn), scored by overlap
        order = np.lexsort((np.arange(len(keep)), -inliers))[:OVERLAP_CANDIDATES]
        scored = order[inliers[order] > 0]
        for index, (covered, rmse) in zip(scored, overlaps(transforms[scored])):
            candidate = (covered, -rmse, inliers[index] / count, transforms[index])
            if best is None or candidate[:2] > best[:2]:
                best = candidate
                share = best[2]
                needed = (
                    0
                    if share >= 1.0
                    else math.ceil(math.log(1.0 - confidence) / math.log(1.0 - share**SAMPLE_SIZE))
                )
    if best is None:
        return identity
    transform = best[3]
    # refit on the best hypothesis' match inliers, kept only when it does not lose overlap
    inlier = _residuals(transform[None], src, ref)[0] < distance
    refit = batched_kabsch(src[inlier][None], ref[inlier][None])[0]
    if overlaps(refit[None])[0][0] >= best[0]:
        transform = refit
    residuals = _residuals(transform[None], src, ref)[0]
    inlier = residuals < distance
    rmse = float(np.sqrt((residuals[inlier] ** 2).mean())) if inlier.any() else 0.0
    return RansacResult(transform, float(inlier.mean()), rmse, count)
