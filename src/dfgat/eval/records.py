"""What the benchmark's methods hand back and the values they share: one PairRecord per (method,
pair), ThresholdRecords for the confidence-threshold table, and the matching, inlier-ratio and
repeatability values computed from a method's keypoints and matches against the ground truth."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from dfgat.metrics.keypoints import RANGE_BINS_M, keypoint_repeatability, repeatability_by_range
from dfgat.metrics.matching import f1_score, matching_scores
from dfgat.metrics.registration import matched_inlier_ratio, pose_error
from dfgat.models.assignment import extract_matches, ground_truth_assignment, matchable_share
from dfgat.pipelines.poses import RegistrationResult
from dfgat.pipelines.register import MatchSet


@dataclass
class PairRecord:
    """One method on one pair. Errors in cm and degrees; matching values are fractions (nan when the
    method has no keypoint matches); time_s sums the method's stages."""

    method: str
    sequence: int
    src_frame: int
    ref_frame: int
    rte_cm: float
    rre_deg: float
    success: bool
    num_matches: int
    inlier_ratio: float = math.nan
    precision: float = math.nan
    accuracy: float = math.nan
    recall: float = math.nan
    f1: float = math.nan
    # the share of source keypoints with a ground-truth partner under the rule (the most that can be matched correctly)
    matchable_share: float = math.nan
    # keypoint repeatability (one-way at 0.5 m, mutual, and one-way per range bin of RANGE_BINS_M)
    repeatability: float = math.nan
    repeatability_mutual: float = math.nan
    repeatability_0_10m: float = math.nan
    repeatability_10_20m: float = math.nan
    repeatability_20m: float = math.nan
    time_s: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)


@dataclass
class ThresholdRecord:
    method: str
    threshold: float
    precision: float
    recall: float


def pair_record(
    method: str,
    ids: tuple[int, int, int],
    result: RegistrationResult,
    transform_gt: np.ndarray,
    **values: Any,
) -> PairRecord:
    """One method's result on the pair `ids` (sequence, src_frame, ref_frame) against the src -> ref
    ground truth (4, 4): errors, success and unit by `dfgat.metrics.registration.pose_error`."""
    error = pose_error(result.transformation, transform_gt)
    return PairRecord(
        method,
        *ids,
        rte_cm=error.rte_cm,
        rre_deg=error.rre_deg,
        success=error.success,
        num_matches=int(result.num_matches),
        time_s=float(sum(result.timings.values())),
        timings=dict(result.timings),
        **values,
    )


def matching_values(
    src_keypoints: np.ndarray,
    ref_keypoints: np.ndarray,
    matches: np.ndarray,
    transform_gt: np.ndarray,
    match_radius: float,
    gt_rule: str = "mutual",
) -> tuple[float, float, float, float]:
    """Keypoints (M, 3), (N, 3), matches (P, 2) src -> ref indices -> (precision, accuracy, recall,
    matchable share), the ground truth labelled by `gt_rule` (`dfgat.models.assignment`)."""
    src = torch.from_numpy(np.asarray(src_keypoints, dtype=np.float32))[None]
    ref = torch.from_numpy(np.asarray(ref_keypoints, dtype=np.float32))[None]
    gt_rows, _ = ground_truth_assignment(
        src, ref, torch.from_numpy(transform_gt.astype(np.float32))[None], match_radius, rule=gt_rule
    )
    predicted = torch.full((1, len(src_keypoints)), -1, dtype=torch.long)
    if len(matches):
        predicted[0, torch.from_numpy(matches[:, 0])] = torch.from_numpy(matches[:, 1])
    precision, accuracy, recall = matching_scores(predicted, gt_rows, len(ref_keypoints))
    share = matchable_share(gt_rows, len(ref_keypoints))
    return float(precision[0]), float(accuracy[0]), float(recall[0]), float(share[0])


def match_record_values(
    src_keypoints: np.ndarray,
    ref_keypoints: np.ndarray,
    matches: np.ndarray,
    transform_gt: np.ndarray,
    match_radius: float,
    inlier_radius: float,
    gt_rule: str = "mutual",
) -> dict[str, float]:
    """The matching fields of a PairRecord (Table 1's precision, accuracy, recall, F1, the matchable
    share and Table 2's inlier ratio) for keypoints (M, 3), (N, 3) and their matches (P, 2) src -> ref
    indices."""
    precision, accuracy, recall, share = matching_values(
        src_keypoints, ref_keypoints, matches, transform_gt, match_radius, gt_rule
    )
    return {
        "precision": precision,
        "accuracy": accuracy,
        "recall": recall,
        "f1": float(f1_score(torch.tensor(precision), torch.tensor(recall))),
        "matchable_share": share,
        "inlier_ratio": matched_inlier_ratio(
            src_keypoints, ref_keypoints, matches, transform_gt, inlier_radius
        ),
    }


def threshold_records(
    method: str,
    matches: MatchSet,
    transform_gt: np.ndarray,
    thresholds: Sequence[float],
    match_radius: float,
    gt_rule: str = "mutual",
) -> list[ThresholdRecord]:
    """Precision and recall of a matcher's mutual matches at each confidence threshold (the report's
    threshold table), from its log-assignment (M+1, N+1) and keypoints against the ground truth."""
    log_assignment = torch.from_numpy(matches.log_assignment)[None]
    records = []
    for threshold in thresholds:
        matched, _ = extract_matches(log_assignment, float(threshold))
        rows = torch.nonzero(matched[0] >= 0).flatten()
        pairs = torch.stack([rows, matched[0, rows]], dim=1).numpy()
        precision, _, recall, _ = matching_values(
            matches.src_keypoints, matches.ref_keypoints, pairs, transform_gt, match_radius, gt_rule
        )
        records.append(ThresholdRecord(method, float(threshold), precision, recall))
    return records


REPEATABILITY_FIELDS = (
    "repeatability",
    "repeatability_mutual",
    "repeatability_0_10m",
    "repeatability_10_20m",
    "repeatability_20m",
)


def repeatability_values(
    src_kp: np.ndarray, ref_kp: np.ndarray, transform_gt: np.ndarray
) -> dict[str, float]:
    """The repeatability fields of a PairRecord for keypoints (M, 3), (N, 3) and the src -> ref truth."""
    values = [
        keypoint_repeatability(src_kp, ref_kp, transform_gt),
        keypoint_repeatability(src_kp, ref_kp, transform_gt, mutual=True),
        *repeatability_by_range(src_kp, ref_kp, transform_gt, bins=RANGE_BINS_M),
    ]
    return dict(zip(REPEATABILITY_FIELDS, values))
