"""A scan as the matcher reads it: the backbone's keypoints with what every encoder needs, and the
padded batch of such scans the matcher takes.

Inference (`dfgat.pipelines.register`) describes scans and batches them here; the training cache
(`dfgat.data.keypoint_cache`) stores the same record with the frame and heading it came from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

# the per-keypoint arrays of a described scan, padded to K in a batch
KEYPOINT_ARRAYS = ("xyz", "scores", "descriptors", "fpfh", "patches")


@dataclass
class DescribedScan:
    """One scan described by the backbone. K keypoints, D descriptor channels, P patch points, G global
    channels.

    xyz: (K, 3) in the scan's frame; scores: (K,); descriptors: (K, D) L2-normalised; fpfh: (K, 33);
    patches: (K, P, 3) neighbours minus their keypoint; global_feature: (G,).
    dense_points: (V, 3), dense_descriptors: (V, D), dense_scores: (V,): every voxelised point with
    its descriptor and detection score, kept only for registration's dense stages (None otherwise;
    never written to the training cache).
    """

    xyz: np.ndarray
    scores: np.ndarray
    descriptors: np.ndarray
    fpfh: np.ndarray
    patches: np.ndarray
    global_feature: np.ndarray
    dense_points: np.ndarray | None = None
    dense_descriptors: np.ndarray | None = None
    dense_scores: np.ndarray | None = None


def keypoint_tensors(scan: DescribedScan, num_keypoints: int) -> dict[str, Tensor]:
    """One described scan -> float32 tensors with at most `num_keypoints` keypoints (the best scored).

    -> xyz: (K', 3), scores: (K',), descriptors: (K', D), fpfh: (K', 33), patches: (K', P, 3),
    global_feature: (G,), with K' = min(K_scan, num_keypoints); kept keypoints stay in their order.
    """
    keep = slice(None)
    if len(scan.scores) > num_keypoints:
        keep = np.sort(np.argsort(-scan.scores, kind="stable")[:num_keypoints])
    tensors = {
        name: torch.from_numpy(np.ascontiguousarray(getattr(scan, name)[keep], dtype=np.float32))
        for name in KEYPOINT_ARRAYS
    }
    tensors["global_feature"] = torch.from_numpy(np.ascontiguousarray(scan.global_feature, dtype=np.float32))
    return tensors


def pad_clouds(clouds: list[dict[str, Tensor]], num_keypoints: int) -> dict[str, Tensor]:
    """B clouds of K_b <= num_keypoints keypoints -> zero-padded (B, K, ...) tensors and mask (B, K)."""
    batch = len(clouds)
    padded: dict[str, Tensor] = {}
    for name in KEYPOINT_ARRAYS:
        first = clouds[0][name]
        out = first.new_zeros((batch, num_keypoints, *first.shape[1:]))
        for b, cloud in enumerate(clouds):
            out[b, : len(cloud[name])] = cloud[name]
        padded[name] = out
    padded["global_feature"] = torch.stack([cloud["global_feature"] for cloud in clouds])
    lengths = torch.tensor([len(cloud["xyz"]) for cloud in clouds])
    padded["mask"] = torch.arange(num_keypoints)[None, :] < lengths[:, None]
    return padded
