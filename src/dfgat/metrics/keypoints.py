"""Keypoint repeatability: how often a detector fires on the same place in two scans.

D3Feat's definition: the N best keypoints of each scan; a source keypoint is
repeated when the nearest reference keypoint, after the ground-truth transform, lies within `radius`
(0.5 m on KITTI); divided by N. One-way, no mutual check. The mutual figure is stricter: the two must
also be each other's nearest neighbour (a one-to-one pairing), the share of keypoints a matcher can
match at all. Both are reported here, averaged over the two directions of the pair, and broken down by
the keypoint's range from its own sensor, since far keypoints lie on sparse rings.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from dfgat.geometry.se3 import apply

REPEATABILITY_RADIUS_M = 0.5
RANGE_BINS_M = (0.0, 10.0, 20.0, math.inf)  # 0-10, 10-20, 20+ m


def repeated_keypoints(
    src_keypoints: np.ndarray,
    ref_keypoints: np.ndarray,
    transform: np.ndarray,
    radius: float = REPEATABILITY_RADIUS_M,
    mutual: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """src (M, 3), ref (N, 3) keypoints in their own frames, transform (4, 4) src -> ref
    -> (src_repeated: (M,) bool, ref_repeated: (N,) bool).

    One-way (mutual=False): a keypoint's nearest keypoint of the other scan is within `radius`, each
    side on its own. Mutual: also the two are each other's nearest neighbour."""
    src = np.asarray(src_keypoints, dtype=np.float64).reshape(-1, 3)
    ref = np.asarray(ref_keypoints, dtype=np.float64).reshape(-1, 3)
    if len(src) == 0 or len(ref) == 0:
        return np.zeros(len(src), bool), np.zeros(len(ref), bool)
    src_in_ref = apply(np.asarray(transform, dtype=np.float64), src)
    src_distance, src_nearest = cKDTree(ref).query(src_in_ref)
    ref_distance, ref_nearest = cKDTree(src_in_ref).query(ref)
    src_repeated, ref_repeated = src_distance <= radius, ref_distance <= radius
    if mutual:
        src_repeated &= ref_nearest[src_nearest] == np.arange(len(src))
        ref_repeated &= src_nearest[ref_nearest] == np.arange(len(ref))
    return src_repeated, ref_repeated


def keypoint_repeatability(
    src_keypoints: np.ndarray,
    ref_keypoints: np.ndarray,
    transform: np.ndarray,
    radius: float = REPEATABILITY_RADIUS_M,
    mutual: bool = False,
) -> float:
    """The share of repeated keypoints, averaged over both directions (0..1; nan without keypoints)."""
    src_repeated, ref_repeated = repeated_keypoints(src_keypoints, ref_keypoints, transform, radius, mutual)
    shares = [flags.mean() for flags in (src_repeated, ref_repeated) if len(flags)]
    return float(np.mean(shares)) if len(shares) == 2 else math.nan


def repeatability_by_range(
    src_keypoints: np.ndarray,
    ref_keypoints: np.ndarray,
    transform: np.ndarray,
    radius: float = REPEATABILITY_RADIUS_M,
    bins: Sequence[float] = RANGE_BINS_M,
) -> list[float]:
    """One-way repeatability of the keypoints (both scans together) whose range from their own sensor
    falls in each [bins[k], bins[k+1]) -> one share per bin (nan for an empty bin)."""
    src = np.asarray(src_keypoints, dtype=np.float64).reshape(-1, 3)
    ref = np.asarray(ref_keypoints, dtype=np.float64).reshape(-1, 3)
    src_repeated, ref_repeated = repeated_keypoints(src, ref, transform, radius)
    ranges = np.concatenate([np.linalg.norm(src, axis=1), np.linalg.norm(ref, axis=1)])
    repeated = np.concatenate([src_repeated, ref_repeated])
    shares = []
    for low, high in zip(bins[:-1], bins[1:]):
        inside = (ranges >= low) & (ranges < high)
        shares.append(float(repeated[inside].mean()) if inside.any() else math.nan)
    return shares


def range_bin_names(bins: Sequence[float] = RANGE_BINS_M) -> list[str]:
    """(0, 10, 20, inf) -> ['0-10m', '10-20m', '20+m']."""
    return [
        f"{low:g}-{high:g}m" if math.isfinite(high) else f"{low:g}+m"
        for low, high in zip(bins[:-1], bins[1:])
    ]
