"""Registration pairs as a torch Dataset, and the collate that stacks clouds of different sizes."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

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

    def __getitem__(self, index: int | tuple[int, int]) -> dict[str, torch.Tensor | int]:
        # (index, seed) from SeededEpochSampler: the augmentation's seed comes with the index
        index, given_seed = index if isinstance(index, tuple) else (index, None)
        pair = self.pairs[index]
        src_xyz = self._load(pair.sequence, pair.src_frame)
        ref_xyz = self._load(pair.sequence, pair.ref_frame)
        transform = pair.transform
        if self.augmentation is not None:
            # a fixed seed makes an evaluation's rotations the same pair by pair, run after run
            if self.augmentation_seed is not None:
                seed = self.augmentation_seed
            elif given_seed is not None:
                seed = given_seed
            else:
                seed = int(torch.randint(0, 2**62, (1,)))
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


class SeededEpochSampler(Sampler):
    """The training order and augmentation of epoch e drawn from [seed, e] alone: yields (index, seed)
    for each of the `length` items in a seeded permutation, the dataset's augmentation taking that seed.

    Why: a DataLoader's shuffle and its workers' seeds come from torch's global generator, which a
    checkpoint does not hold, so a run resumed from an epoch's end draws other pairs and rotations
    than the run that was not interrupted. With this sampler (Lightning calls `set_epoch` before each
    epoch) a run resumed at an epoch boundary repeats the uninterrupted one batch for batch.
    """

    def __init__(self, length: int, seed: int):
        self.length = int(length)
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.length

    def __iter__(self) -> Iterator[tuple[int, int]]:
        rng = np.random.default_rng([self.seed, self.epoch])
        order = rng.permutation(self.length)
        seeds = rng.integers(0, 2**62, size=self.length)
        return iter([(int(i), int(s)) for i, s in zip(order, seeds)])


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
