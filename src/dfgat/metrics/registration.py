"""Registration metrics: RTE in cm, RRE in degrees, success, inlier ratio and feature-match recall.

Success (registration recall) = RTE < 2 m and RRE < 5 degrees. Errors are
reported both over the successful pairs (as the papers do) and over all pairs. Units are part of the
contract: RRE is never in radians, RTE is stored in metres and reported in centimetres.

Each rule is written once and has two faces where both are needed: NumPy for one pose at a time
(the benchmark, dfgat-register, keypoint registration) and torch for batches (the torchmetrics classes
of `dfgat.metrics.torch_metrics`); tests check that the faces agree. This module does not import
torchmetrics, so inference never loads it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import torch
from torch import Tensor

from dfgat.geometry.se3 import rotation_angle_deg

SUCCESS_RTE_M = 2.0
SUCCESS_RRE_DEG = 5.0
CM_PER_M = 100.0
# feature-match recall: the fraction of pairs whose matches hold at least 5 % inliers
MIN_INLIER_RATIO = 0.05

Values = TypeVar("Values", float, np.ndarray, Tensor)


def rotation_error_deg(rotation: np.ndarray, rotation_gt: np.ndarray) -> float:
    """(3, 3), (3, 3) -> RRE = arccos(clip((trace(R^T R*) - 1) / 2, -1, 1)), in degrees."""
    return rotation_angle_deg(rotation.T @ rotation_gt)


def translation_error(translation: np.ndarray, translation_gt: np.ndarray) -> float:
    """(3,), (3,) -> RTE = ||t - t*||, in the units of the inputs (metres here)."""
    return float(np.linalg.norm(np.asarray(translation) - np.asarray(translation_gt)))


def transform_errors(transform: np.ndarray, transform_gt: np.ndarray) -> tuple[float, float]:
    """(4, 4), (4, 4) -> (RTE in metres, RRE in degrees); the NumPy face of `registration_errors`."""
    return (
        translation_error(transform[:3, 3], transform_gt[:3, 3]),
        rotation_error_deg(transform[:3, :3], transform_gt[:3, :3]),
    )


def registration_errors(transform: Tensor, transform_gt: Tensor) -> tuple[Tensor, Tensor]:
    """transform, transform_gt: (B, 4, 4) -> (rte_m: (B,), rre_deg: (B,)) in float64; the batched
    torch face of `transform_errors` (the same formulas)."""
    transform, transform_gt = transform.double(), transform_gt.double()
    rte = torch.linalg.norm(transform[:, :3, 3] - transform_gt[:, :3, 3], dim=1)
    trace = torch.einsum("bij,bij->b", transform[:, :3, :3], transform_gt[:, :3, :3])  # trace(R^T R*)
    rre = torch.rad2deg(torch.arccos(torch.clamp((trace - 1.0) / 2.0, -1.0, 1.0)))
    return rte, rre


def is_success(
    rte_m: Values, rre_deg: Values, max_rte_m: float = SUCCESS_RTE_M, max_rre_deg: float = SUCCESS_RRE_DEG
) -> Values:
    """RTE < 2 m and RRE < 5 degrees by default, elementwise: floats -> bool, (B,) arrays or tensors
    -> (B,) bool."""
    return (rte_m < max_rte_m) & (rre_deg < max_rre_deg)


@dataclass(frozen=True)
class PoseError:
    """One estimated pose against its ground truth, in the tables' units."""

    rte_m: float
    rre_deg: float

    @property
    def rte_cm(self) -> float:
        return CM_PER_M * self.rte_m

    @property
    def success(self) -> bool:
        return bool(is_success(self.rte_m, self.rre_deg))


def pose_error(transform: np.ndarray, transform_gt: np.ndarray) -> PoseError:
    """(4, 4) estimate, (4, 4) ground truth -> its RTE, RRE and success."""
    return PoseError(*transform_errors(transform, transform_gt))


def inlier_ratio(
    src_matched: Tensor, ref_matched: Tensor, transform_gt: Tensor, inlier_radius: float = 1.0
) -> Tensor:
    """src_matched, ref_matched: (K, 3) matched points, transform_gt: (4, 4) src -> ref -> () the
    fraction of matches whose residual under the ground truth is below `inlier_radius` (0 when K = 0)."""
    if len(src_matched) == 0:
        return torch.zeros((), dtype=torch.float64)
    mapped = src_matched.double() @ transform_gt[:3, :3].double().T + transform_gt[:3, 3].double()
    return (torch.linalg.norm(mapped - ref_matched.double(), dim=1) < inlier_radius).double().mean()


def matched_inlier_ratio(
    src: np.ndarray, ref: np.ndarray, matches: np.ndarray, transform_gt: np.ndarray, radius: float
) -> float:
    """Points (N, 3), (M, 3), index pairs (P, 2) -> `inlier_ratio` of the matched points under the
    ground truth (4, 4)."""
    return float(
        inlier_ratio(
            torch.from_numpy(np.asarray(src[matches[:, 0]])),
            torch.from_numpy(np.asarray(ref[matches[:, 1]])),
            torch.from_numpy(np.asarray(transform_gt)),
            radius,
        )
    )


def is_feature_match(inlier_ratio: float, min_ratio: float = MIN_INLIER_RATIO) -> bool:
    """Does a pair's inlier ratio count towards feature-match recall (>= 5 % by default)?"""
    return inlier_ratio >= min_ratio


def feature_match_recall(inlier_ratios: Iterable[float], min_ratio: float = MIN_INLIER_RATIO) -> float:
    """Per-pair inlier ratios -> the fraction of pairs that reach `min_ratio` (nan without pairs)."""
    ratios = list(inlier_ratios)
    return float(np.mean([is_feature_match(x, min_ratio) for x in ratios])) if ratios else math.nan


def mean_std(values: Iterable[float]) -> tuple[float, float]:
    """Values (NaN ones skipped) -> (mean, population standard deviation), (nan, nan) when none is left;
    `mean_std_from_sums` is the same rule on accumulated sums."""
    array = np.asarray([v for v in values if not math.isnan(v)], dtype=np.float64)
    if len(array) == 0:
        return math.nan, math.nan
    return float(array.mean()), float(array.std())


def mean_std_from_sums(total: Tensor, total_sq: Tensor, count: Tensor) -> tuple[Tensor, Tensor]:
    """() sum, () sum of squares, () count -> (mean, population standard deviation), nan when count = 0."""
    if count == 0:
        nan = torch.tensor(float("nan"), dtype=torch.float64)
        return nan, nan
    mean = total / count
    return mean, (total_sq / count - mean**2).clamp(min=0).sqrt()


def selection_score(success: Tensor, tie_break: Tensor) -> Tensor:
    """Registration success (a fraction of the val pairs) with ties broken by a figure in [0, 1]
    (inlier ratio, matching F1): success + 1e-4 x tie_break, so the tie-break never outweighs one
    pair more registered among fewer than 10,000."""
    return success.float() + 1e-4 * torch.nan_to_num(tie_break.float(), nan=0.0).clamp(0.0, 1.0)
