"""Registration from backbone keypoints alone (D3Feat's protocol): top keypoints, descriptor
matches, RANSAC. Used to validate a backbone and as a baseline row of the evaluation tables."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from dfgat.geometry.ransac import ransac_on_correspondences
from dfgat.metrics.registration import matched_inlier_ratio, transform_errors
from dfgat.models.keypoints import select_keypoints


def descriptor_matches(
    src_descriptors: np.ndarray, ref_descriptors: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """src_descriptors: (K, D), ref_descriptors: (L, D) -> (mutual (P, 2), both_ways (Q, 2)) index pairs
    (src index, ref index): the pairs that are each other's nearest neighbour in descriptor space, and
    every nearest-neighbour pair of either direction, de-duplicated (one KD-tree query each way)."""
    if len(src_descriptors) == 0 or len(ref_descriptors) == 0:
        empty = np.zeros((0, 2), dtype=np.int64)
        return empty, empty
    _, src_to_ref = cKDTree(ref_descriptors).query(src_descriptors, k=1)
    _, ref_to_src = cKDTree(src_descriptors).query(ref_descriptors, k=1)
    src_index = np.flatnonzero(ref_to_src[src_to_ref] == np.arange(len(src_descriptors)))
    mutual = np.stack([src_index, src_to_ref[src_index]], axis=1)
    forward = np.stack([np.arange(len(src_descriptors)), src_to_ref], axis=1)
    backward = np.stack([ref_to_src, np.arange(len(ref_descriptors))], axis=1)
    both_ways = np.unique(np.concatenate([forward, backward]), axis=0)
    return mutual.astype(np.int64), both_ways.astype(np.int64)


@dataclass
class KeypointRegistration:
    transform: np.ndarray  # (4, 4) src -> ref
    num_matches: int  # mutual matches among the keypoints
    inlier_ratio: float  # of the mutual matches, under the ground truth (nan without one)
    rte_m: float = float("nan")
    rre_deg: float = float("nan")
    fitness: float = 0.0  # RANSAC's
    inlier_rmse: float = 0.0  # RANSAC's, metres
    mutual: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))  # (P, 2)


def match_and_register(
    src_kp: np.ndarray,
    src_desc: np.ndarray,
    ref_kp: np.ndarray,
    ref_desc: np.ndarray,
    transform_gt: np.ndarray | None = None,
    inlier_radius: float = 1.0,
    ransac_distance: float = 0.6,
    ransac_iterations: int = 50_000,
    seed: int | None = 0,
) -> KeypointRegistration:
    """Selected keypoints (K, 3), (L, 3) with descriptors (K, D), (L, D) -> RANSAC over the nearest
    descriptor matches of both directions; the inlier ratio is that of the mutual ones."""
    mutual, both_ways = descriptor_matches(src_desc, ref_desc)
    ratio = float("nan")
    if transform_gt is not None:
        ratio = matched_inlier_ratio(src_kp, ref_kp, mutual, transform_gt, inlier_radius)
    ransac = ransac_on_correspondences(
        src_kp, ref_kp, both_ways, distance=ransac_distance, max_iteration=ransac_iterations, seed=seed
    )
    result = KeypointRegistration(
        ransac.transformation,
        len(mutual),
        ratio,
        fitness=ransac.fitness,
        inlier_rmse=ransac.inlier_rmse,
        mutual=mutual,
    )
    if transform_gt is not None:
        result.rte_m, result.rre_deg = transform_errors(ransac.transformation, transform_gt)
    return result


def register_with_keypoints(
    src_xyz: np.ndarray,
    src_descriptors: np.ndarray,
    src_scores: np.ndarray,
    ref_xyz: np.ndarray,
    ref_descriptors: np.ndarray,
    ref_scores: np.ndarray,
    transform_gt: np.ndarray | None = None,
    num_keypoints: int = 250,
    keypoint_radius: float = 0.9,
    inlier_radius: float = 1.0,
    ransac_distance: float = 0.6,
    ransac_iterations: int = 50_000,
    src_raw_features: np.ndarray | None = None,
    ref_raw_features: np.ndarray | None = None,
) -> KeypointRegistration:
    """Per-point outputs of one pair -> the pose from RANSAC over its keypoints' descriptor matches.

    xyz: (N, 3), descriptors: (N, D) L2-normalised, scores: (N,); raw features (N, D) choose the
    dominant channels of keypoint selection (the descriptors are used when absent).
    """

    def keep(
        xyz: np.ndarray, descriptors: np.ndarray, scores: np.ndarray, raw: np.ndarray | None
    ) -> np.ndarray:
        chosen = select_keypoints(
            xyz,
            descriptors if raw is None else raw,
            scores,
            radius=keypoint_radius,
            num_keypoints=num_keypoints,
        )
        return chosen.cpu().numpy()

    src_keep = keep(src_xyz, src_descriptors, src_scores, src_raw_features)
    ref_keep = keep(ref_xyz, ref_descriptors, ref_scores, ref_raw_features)
    return match_and_register(
        src_xyz[src_keep],
        src_descriptors[src_keep],
        ref_xyz[ref_keep],
        ref_descriptors[ref_keep],
        transform_gt,
        inlier_radius,
        ransac_distance,
        ransac_iterations,
    )
