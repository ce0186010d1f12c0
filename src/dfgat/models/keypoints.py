"""Keypoint selection by the paper's equation 1 (channel-wise local maxima), ranked by detection score."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor


def _numpy(values: np.ndarray | Tensor) -> np.ndarray:
    return values.detach().cpu().numpy() if isinstance(values, Tensor) else np.asarray(values)


def local_max_candidates(points: np.ndarray, features: np.ndarray, radius: float) -> np.ndarray:
    """points: (N, 3), features: (N, D) -> (N,) bool: i is a candidate when, on its dominant channel
    k = argmax_t F_i^t, it beats every other point within `radius` (distance <= radius), whatever that
    point's own dominant channel. Ties on F^k go to the lower index, so two candidates with the same
    dominant channel are never within `radius` of each other."""
    dominant = features.argmax(axis=1)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")  # (P, 2), first < second
    first, second = pairs[:, 0], pairs[:, 1]
    first_value = features[first, dominant[first]]
    second_on_first = features[second, dominant[first]]
    second_value = features[second, dominant[second]]
    first_on_second = features[first, dominant[second]]
    beaten = np.zeros(len(points), dtype=bool)
    # `second` has the larger index, so it loses ties and `first` wins them
    beaten[first[second_on_first > first_value]] = True
    beaten[second[first_on_second >= second_value]] = True
    return ~beaten


def select_keypoints(
    points: np.ndarray | Tensor,
    features: np.ndarray | Tensor,
    scores: np.ndarray | Tensor,
    radius: float,
    num_keypoints: int = 256,
) -> Tensor:
    """One cloud: points (N, 3), features (N, D), scores (N,) -> indices (min(num_keypoints, N),) long.

    `features` are the raw (pre-normalisation) backbone features, as in D3Feat; L2-normalised
    descriptors also work (same dominant channel) but compare values rescaled per point.

    Candidates (`local_max_candidates`) are ranked by score, highest first. When there are fewer than
    `num_keypoints` candidates, the rest are filled with the best-scoring non-candidates, so callers
    always get a fixed count when the cloud is big enough. Equal scores keep index order. The indices
    live on the device of `scores` when it is a tensor.
    """
    points_np, features_np, scores_np = _numpy(points), _numpy(features), _numpy(scores).reshape(-1)
    candidate = local_max_candidates(points_np, features_np, radius)
    by_score = np.argsort(-scores_np, kind="stable")
    order = np.concatenate([by_score[candidate[by_score]], by_score[~candidate[by_score]]])
    indices = torch.from_numpy(order[:num_keypoints].astype(np.int64))
    return indices.to(scores.device) if isinstance(scores, Tensor) else indices
