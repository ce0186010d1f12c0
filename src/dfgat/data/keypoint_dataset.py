"""Registration pairs served from the keypoint cache, as padded batches for the matcher.

Pair naming: src is the source scan (the pair's `src_frame`), ref the reference (`ref_frame`), and
`transform` maps src's keypoints into ref's frame.

Why the headings come from the cache instead of rotating the cached xyz: the backbone is not
rotation invariant, so a scan turned to another heading gets other descriptors, scores, keypoints,
FPFH normals, patches and global feature. `dfgat-extract` ran the backbone on each frame turned to
a few headings; drawing one of those entries gives the matcher the inputs a turned scan really
produces. Rotating only the xyz of the recorded entry would pair turned coordinates with the
descriptors of the unturned scan, a combination no test scan ever shows.

With R_q, R_s the rotations of the two entries drawn (points_entry = R points_recorded) and T the
pair's transform between the recorded scans, the entries' ground truth is T' = R_ref T inv(R_src).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from dfgat.data.keypoint_cache import CacheEntry, KeypointCache
from dfgat.data.pairs import Pair
from dfgat.geometry.se3 import invert

# per-keypoint arrays of a cache entry, padded to K by the collate
KEYPOINT_ARRAYS = ("xyz", "scores", "descriptors", "fpfh", "patches")


def entry_tensors(entry: CacheEntry, num_keypoints: int) -> dict[str, Tensor]:
    """One cache entry -> float32 tensors with at most `num_keypoints` keypoints (the best scored).

    -> xyz: (K', 3), scores: (K',), descriptors: (K', D), fpfh: (K', 33), patches: (K', P, 3),
    global_feature: (G,), with K' = min(K_entry, num_keypoints); kept keypoints stay in cache order.
    """
    keep = slice(None)
    if len(entry.scores) > num_keypoints:
        keep = np.sort(np.argsort(-entry.scores, kind="stable")[:num_keypoints])
    tensors = {
        name: torch.from_numpy(np.ascontiguousarray(getattr(entry, name)[keep], dtype=np.float32))
        for name in KEYPOINT_ARRAYS
    }
    tensors["global_feature"] = torch.from_numpy(np.ascontiguousarray(entry.global_feature, dtype=np.float32))
    return tensors


class KeypointPairDataset(Dataset):
    """The pairs of one split, each item read from two cache entries.

    random_headings: draw the heading of src and of ref independently among the split's `num_headings`
    cached ones (from torch's generator, which the DataLoader seeds per worker and epoch); otherwise
    use `src_heading` and `ref_heading` (0 = as recorded). Each item:
    src, ref: dicts of entry_tensors; transform: (4, 4) float32 mapping src into ref (T' of the module
    docstring); sequence, src_frame, ref_frame, src_heading, ref_heading: ints.
    """

    def __init__(
        self,
        cache: KeypointCache,
        pairs: list[Pair],
        num_keypoints: int,
        num_headings: int = 1,
        random_headings: bool = False,
        src_heading: int = 0,
        ref_heading: int = 0,
    ):
        for name, heading in (("src_heading", src_heading), ("ref_heading", ref_heading)):
            if not 0 <= heading < num_headings:
                raise ValueError(
                    f"{name}={heading}, but the cache holds headings 0..{num_headings - 1} for these pairs"
                )
        self.cache = cache
        self.pairs = pairs
        self.num_keypoints = num_keypoints
        self.num_headings = num_headings
        self.random_headings = random_headings
        self.src_heading = src_heading
        self.ref_heading = ref_heading

    def __len__(self) -> int:
        return len(self.pairs)

    def headings(self) -> tuple[int, int]:
        if not self.random_headings:
            return self.src_heading, self.ref_heading
        drawn = torch.randint(0, self.num_headings, (2,))
        return int(drawn[0]), int(drawn[1])

    def __getitem__(self, index: int) -> dict[str, Any]:
        pair = self.pairs[index]
        src_heading, ref_heading = self.headings()
        src = self.cache.read(pair.sequence, pair.src_frame, src_heading)
        ref = self.cache.read(pair.sequence, pair.ref_frame, ref_heading)
        transform = ref.rotation.astype(np.float64) @ pair.transform @ invert(src.rotation.astype(np.float64))
        return {
            "src": entry_tensors(src, self.num_keypoints),
            "ref": entry_tensors(ref, self.num_keypoints),
            "transform": torch.from_numpy(transform.astype(np.float32)),
            "sequence": pair.sequence,
            "src_frame": pair.src_frame,
            "ref_frame": pair.ref_frame,
            "src_heading": src_heading,
            "ref_heading": ref_heading,
        }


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


class PadCollate:
    """Items of `KeypointPairDataset` -> a batch: src, ref: dicts of padded (B, K, ...) tensors with mask
    (B, K) bool; transform: (B, 4, 4); sequence, src_frame, ref_frame, src_heading, ref_heading: (B,) long.

    K is fixed (`num_keypoints`), not the batch's largest cloud, so every batch has the same shapes.
    """

    def __init__(self, num_keypoints: int):
        self.num_keypoints = num_keypoints

    def __call__(self, items: list[dict[str, Any]]) -> dict[str, Any]:
        batch: dict[str, Any] = {
            side: pad_clouds([item[side] for item in items], self.num_keypoints) for side in ("src", "ref")
        }
        batch["transform"] = torch.stack([item["transform"] for item in items])
        for key in ("sequence", "src_frame", "ref_frame", "src_heading", "ref_heading"):
            batch[key] = torch.tensor([item[key] for item in items], dtype=torch.long)
        return batch
