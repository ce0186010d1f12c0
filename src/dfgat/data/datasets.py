"""Registration pairs as a torch Dataset, and the collate that stacks clouds of different sizes."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from dfgat.data.kitti import KittiOdometry
from dfgat.data.pairs import Pair
from dfgat.data.transforms import PairAugmentation
from dfgat.geometry.registration import voxel_downsample


class KittiPairDataset(Dataset):
    """Voxel-downsampled (src, ref) scans of a pair list with the src -> ref ground truth.

    Each item: src_xyz (N, 3) float32, ref_xyz (M, 3) float32, transform (4, 4) float32 mapping src
    into ref, and the pair's ids. With `augmentation` the clouds are rotated and jittered and the
    transform updated to match. Training draws the augmentation's seed from torch's generator, which
    DataLoader seeds per worker and per epoch, so `seed_everything` makes runs repeat; evaluation
    passes `augmentation_seed` so every run sees the same rotation for each pair.
    """

    def __init__(
        self,
        root: str | Path,
        pairs: Sequence[Pair],
        voxel_size: float = 0.3,
        augmentation: PairAugmentation | None = None,
        min_points: int = 100,
        augmentation_seed: int | None = None,
    ):
        self.dataset = KittiOdometry(root)
        self.pairs = list(pairs)
        self.voxel_size = voxel_size
        self.augmentation = augmentation
        self.min_points = min_points
        self.augmentation_seed = augmentation_seed

    def __len__(self) -> int:
        return len(self.pairs)

    def _load(self, sequence: int, frame: int) -> np.ndarray:
        xyz = self.dataset[sequence].read_scan(frame, min_points=self.min_points).xyz
        return voxel_downsample(xyz, self.voxel_size)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor | int]:
        pair = self.pairs[index]
        src_xyz = self._load(pair.sequence, pair.src_frame)
        ref_xyz = self._load(pair.sequence, pair.ref_frame)
        transform = pair.transform
        if self.augmentation is not None:
            # a fixed seed makes an evaluation's rotations the same pair by pair, run after run
            seed = (
                self.augmentation_seed
                if self.augmentation_seed is not None
                else int(torch.randint(0, 2**62, (1,)))
            )
            rng = np.random.default_rng([seed, index])
            src_xyz, ref_xyz, transform = self.augmentation(src_xyz, ref_xyz, transform, rng)
        return {
            "src_xyz": torch.from_numpy(np.ascontiguousarray(src_xyz, dtype=np.float32)),
            "ref_xyz": torch.from_numpy(np.ascontiguousarray(ref_xyz, dtype=np.float32)),
            "transform": torch.from_numpy(transform.astype(np.float32)),
            "sequence": pair.sequence,
            "src_frame": pair.src_frame,
            "ref_frame": pair.ref_frame,
        }


def collate_pairs(items: list[dict]) -> dict[str, torch.Tensor]:
    """Stack variable-size clouds: src_points (sum N_b, 3) with src_lengths (B,), the same for ref,
    transform (B, 4, 4), and the ids as (B,) long tensors."""
    batch: dict[str, torch.Tensor] = {}
    for side in ("src", "ref"):
        clouds = [item[f"{side}_xyz"] for item in items]
        batch[f"{side}_points"] = torch.cat(clouds, dim=0)
        batch[f"{side}_lengths"] = torch.tensor([len(c) for c in clouds], dtype=torch.long)
    batch["transform"] = torch.stack([item["transform"] for item in items])
    for key in ("sequence", "src_frame", "ref_frame"):
        batch[key] = torch.tensor([item[key] for item in items], dtype=torch.long)
    return batch
