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
from torch.utils.data import Dataset

from dfgat.data.described_scan import keypoint_tensors, pad_clouds
from dfgat.data.keypoint_cache import KeypointCache
from dfgat.data.pairs import Pair
from dfgat.geometry.se3 import invert


class KeypointPairDataset(Dataset):
    """The pairs of one split, each item read from two cache entries.

    random_headings: draw the heading of src and of ref independently among the split's `num_headings`
    cached ones (from torch's generator, which the DataLoader seeds per worker and epoch); otherwise
    use `src_heading` and `ref_heading` (0 = as recorded). Each item:
    src, ref: dicts of keypoint_tensors; transform: (4, 4) float32 mapping src into ref (T' of the module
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
            "src": keypoint_tensors(src, self.num_keypoints),
            "ref": keypoint_tensors(ref, self.num_keypoints),
            "transform": torch.from_numpy(transform.astype(np.float32)),
            "sequence": pair.sequence,
            "src_frame": pair.src_frame,
            "ref_frame": pair.ref_frame,
            "src_heading": src_heading,
            "ref_heading": ref_heading,
        }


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
