"""The D3Feat detection score on a hand-built example, and keypoint selection by channel-wise local maxima."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dfgat.models.backbone import detection_scores
from dfgat.models.keypoints import local_max_candidates, select_keypoints


def softplus(x: float) -> float:
    return math.log1p(math.exp(x))


# four points, two channels; the last raw value is negative and is clipped to 0
FEATURES = torch.tensor([[2.0, 1.0], [1.0, 3.0], [0.0, 4.0], [-1.0, 2.0]])
# radius neighbours including the point itself, padded with the shadow index 4
NEIGHBORS = torch.tensor([[0, 1, 4], [1, 0, 2], [2, 1, 4], [3, 4, 4]])


def test_detection_score_by_hand():
    # relu, then divide by the cloud's largest response (4): F = [[.5, .25], [.25, .75], [0, 1], [0, .5]]
    # neighbour means over real neighbours: p0 [.375, .5], p1 [.25, 2/3], p2 [.125, .875], p3 [0, .5]
    # channel-max scores F / max_t F: p0 [1, .5], p1 [1/3, 1], p2 [0, 1], p3 [0, 1]
    expected = torch.tensor(
        [
            max(softplus(0.5 - 0.375) * 1.0, softplus(0.25 - 0.5) * 0.5),
            max(softplus(0.25 - 0.25) / 3.0, softplus(0.75 - 2.0 / 3.0) * 1.0),
            max(softplus(0.0 - 0.125) * 0.0, softplus(1.0 - 0.875) * 1.0),
            max(softplus(0.0) * 0.0, softplus(0.5 - 0.5) * 1.0),
        ]
    )
    assert torch.allclose(detection_scores(FEATURES, NEIGHBORS), expected, atol=1e-5)


def test_detection_score_is_per_cloud_and_scale_free():
    # the same cloud stacked twice, the second copy's features scaled by 10: same scores for both
    features = torch.cat([FEATURES, 10.0 * FEATURES])
    shadow = 8
    neighbors = torch.cat(
        [torch.where(NEIGHBORS == 4, shadow, NEIGHBORS), torch.where(NEIGHBORS == 4, shadow, NEIGHBORS + 4)]
    )
    scores = detection_scores(features, neighbors, lengths=torch.tensor([4, 4]))
    single = detection_scores(FEATURES, NEIGHBORS)
    assert torch.allclose(scores[:4], single, atol=1e-5)
    assert torch.allclose(scores[4:], single, atol=1e-5)


def _random_cloud(seed: int, count: int = 400, channels: int = 6):
    rng = np.random.default_rng(seed)
    points = rng.random((count, 3)) * 4.0
    # few distinct values: ties on a channel are common and must be broken deterministically
    features = rng.integers(0, 5, size=(count, channels)).astype(np.float32)
    scores = rng.random(count).astype(np.float32)
    return points, features, scores


def _brute_force_candidates(points: np.ndarray, features: np.ndarray, radius: float) -> np.ndarray:
    dominant = features.argmax(1)
    close = np.linalg.norm(points[:, None] - points[None], axis=-1) <= radius
    candidate = np.ones(len(points), dtype=bool)
    for i in range(len(points)):
        k, value = dominant[i], features[i, dominant[i]]
        for j in np.flatnonzero(close[i]):
            if j != i and (features[j, k] > value or (features[j, k] == value and j < i)):
                candidate[i] = False
    return candidate


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_candidates_are_channel_wise_local_maxima(seed):
    points, features, _ = _random_cloud(seed)
    radius = 0.5
    candidate = local_max_candidates(points, features, radius)
    assert np.array_equal(candidate, _brute_force_candidates(points, features, radius))
    assert 0 < candidate.sum() < len(points)

    kept = np.flatnonzero(candidate)
    dominant = features.argmax(1)[kept]
    distance = np.linalg.norm(points[kept, None] - points[None, kept], axis=-1)
    same_channel_close = (
        (dominant[:, None] == dominant[None]) & (distance <= radius) & ~np.eye(len(kept), dtype=bool)
    )
    assert not same_channel_close.any()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_select_keypoints_takes_the_top_candidates_then_fills(seed):
    points, features, scores = _random_cloud(seed)
    radius = 0.5
    candidate = np.flatnonzero(local_max_candidates(points, features, radius))
    by_score = candidate[np.argsort(-scores[candidate], kind="stable")]

    few = len(candidate) // 2
    chosen = select_keypoints(
        torch.from_numpy(points), torch.from_numpy(features), torch.from_numpy(scores), radius, few
    )
    assert chosen.dtype == torch.long and chosen.shape == (few,)
    assert np.array_equal(chosen.numpy(), by_score[:few])

    many = len(candidate) + 20
    chosen = select_keypoints(points, features, scores, radius, many).numpy()
    assert np.array_equal(chosen[: len(candidate)], by_score)
    rest = np.setdiff1d(np.arange(len(points)), candidate)
    assert np.array_equal(chosen[len(candidate) :], rest[np.argsort(-scores[rest], kind="stable")][:20])
    assert len(np.unique(chosen)) == many

    assert len(select_keypoints(points, features, scores, radius, 10 * len(points))) == len(points)


def test_lazy_selection_over_several_batches_equals_ranking_every_candidate():
    rng = np.random.default_rng(7)
    points = (rng.random((6000, 3)) * [30.0, 30.0, 3.0]).astype(np.float32)
    features = rng.random((6000, 8)).astype(np.float32)
    scores = rng.random(6000).astype(np.float32)
    radius = 1.5  # sparse candidates: the first batch of 4 K tested points holds fewer than K
    candidate = np.flatnonzero(local_max_candidates(points, features, radius))
    by_score = candidate[np.argsort(-scores[candidate], kind="stable")]
    num_keypoints = 300
    assert np.isin(np.argsort(-scores, kind="stable")[: 4 * num_keypoints], candidate).sum() < num_keypoints
    chosen = select_keypoints(points, features, scores, radius, num_keypoints).numpy()
    assert np.array_equal(chosen, by_score[:num_keypoints])
