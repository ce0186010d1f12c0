"""Keypoint selection by the paper's equation 1 (channel-wise local maxima), ranked by detection score,
and the padded keypoint batch gathered from a backbone's dense outputs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from scipy.spatial import cKDTree
from torch import Tensor


def _numpy(values: np.ndarray | Tensor) -> np.ndarray:
    """A tensor (of any float width: bfloat16 under autocast has no numpy type) or array -> array."""
    if not isinstance(values, Tensor):
        return np.asarray(values)
    values = values.detach()
    if values.dtype in (torch.bfloat16, torch.float16):
        values = values.float()  # exact: every bfloat16 / float16 value is a float32 value
    return values.cpu().numpy()


def local_max_candidates(points: np.ndarray, features: np.ndarray, radius: float) -> np.ndarray:
    """points: (N, 3), features: (N, D) -> (N,) bool: i is a candidate when, on its dominant channel
    k = argmax_t F_i^t, it beats every other point within `radius` (distance <= radius), whatever that
    point's own dominant channel. Ties on F^k go to the lower index, so two candidates with the same
    dominant channel are never within `radius` of each other."""
    return _is_local_max(
        cKDTree(points), points, features, features.argmax(axis=1), np.arange(len(points)), radius
    )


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
    by_score = np.argsort(-scores_np, kind="stable")
    # candidates are tested lazily, best scores first: the top K are usually found among the first few
    # thousand points, so most of the cloud's neighbourhoods are never searched (same result)
    tree, dominant = cKDTree(points_np), features_np.argmax(axis=1)
    chosen: list[np.ndarray] = []
    found = tested = 0
    batch = max(4 * num_keypoints, 1024)
    while found < num_keypoints and tested < len(by_score):
        queries = by_score[tested : tested + batch]
        keep = queries[_is_local_max(tree, points_np, features_np, dominant, queries, radius)]
        chosen.append(keep)
        found, tested = found + len(keep), tested + len(queries)
    candidates = np.concatenate(chosen) if chosen else np.zeros(0, dtype=np.int64)
    if found < num_keypoints:  # every point was tested: fill with the best-scoring non-candidates
        candidates = np.concatenate([candidates, by_score[~np.isin(by_score, candidates)]])
    indices = torch.from_numpy(candidates[:num_keypoints].astype(np.int64))
    return indices.to(scores.device) if isinstance(scores, Tensor) else indices


def _is_local_max(
    tree: cKDTree,
    points: np.ndarray,
    features: np.ndarray,
    dominant: np.ndarray,
    queries: np.ndarray,
    radius: float,
) -> np.ndarray:
    """The candidate rule of `local_max_candidates` for the points `queries` (Q,) only -> (Q,) bool:
    a query is beaten by a neighbour within `radius` with a larger value on the query's dominant
    channel, or an equal value at a lower index."""
    neighbours = tree.query_ball_point(points[queries], radius, workers=-1)
    lengths = np.fromiter((len(n) for n in neighbours), dtype=np.int64, count=len(queries))
    owner = np.repeat(queries, lengths)
    other = np.concatenate([np.asarray(n, dtype=np.int64) for n in neighbours]) if lengths.sum() else owner
    channel = dominant[owner]
    own_value, other_value = features[owner, channel], features[other, channel]
    # beaten by a larger value on the own dominant channel, or by an equal one at a lower index
    beats = (other_value > own_value) | ((other_value == own_value) & (other < owner))
    beaten = np.zeros(len(queries), dtype=bool)
    np.logical_or.at(beaten, np.repeat(np.arange(len(queries)), lengths)[beats], True)
    return ~beaten


def gather_keypoints(
    clouds: Sequence[Mapping[str, Tensor]], indices: Sequence[Tensor], num_keypoints: int
) -> dict[str, Tensor]:
    """Dense backbone outputs of B clouds and each cloud's chosen keypoint indices -> the padded
    keypoint batch the matcher reads, built inside the autograd graph (joint training: the matching
    loss reaches the descriptors and the detection scores through it).

    clouds[b]: points (N_b, 3), descriptors (N_b, D), scores (N_b,), optionally global_feature (G,);
    indices[b]: (K_b,) long with K_b <= num_keypoints
    -> xyz: (B, K, 3), descriptors: (B, K, D), scores: (B, K), mask: (B, K) bool (True = a keypoint),
    global_feature: (B, G) when every cloud has one; K = num_keypoints, padding rows are zeros."""
    rows = []
    for b, (cloud, keep) in enumerate(zip(clouds, indices)):
        if len(keep) > num_keypoints:
            raise ValueError(f"cloud {b}: {len(keep)} keypoint indices for {num_keypoints} slots")
        rows.append(
            {
                "xyz": cloud["points"][keep].to(cloud["descriptors"].dtype),
                "descriptors": cloud["descriptors"][keep],
                "scores": cloud["scores"].reshape(-1)[keep],
            }
        )

    def padded(values: Tensor) -> Tensor:
        # zero rows after the keypoints (F.pad keeps the gathered rows' gradients)
        return F.pad(values, (0, 0) * (values.dim() - 1) + (0, num_keypoints - len(values)))

    out = {key: torch.stack([padded(row[key]) for row in rows]) for key in ("xyz", "descriptors", "scores")}
    out["mask"] = torch.stack(
        [torch.arange(num_keypoints, device=out["xyz"].device) < len(row["xyz"]) for row in rows]
    )
    if all("global_feature" in cloud for cloud in clouds):
        out["global_feature"] = torch.stack([cloud["global_feature"].reshape(-1) for cloud in clouds])
    return out
