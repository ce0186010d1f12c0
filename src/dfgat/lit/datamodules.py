"""LightningDataModules: the pair lists of a protocol served as stacked batches."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
from torch.utils.data import DataLoader

from dfgat.data.datasets import KittiPairDataset, collate_pairs
from dfgat.data.pairs import PairProtocol, pair_list_path, read_pair_list
from dfgat.data.transforms import PairAugmentation


class KittiPairDataModule(L.LightningDataModule):
    """Train / val / test pairs of one protocol, read from the lists `dfgat-pairs` wrote.

    Training pairs are augmented (random yaw over the full circle, small roll and pitch, jitter);
    validation and test pairs are served as recorded.
    """

    def __init__(
        self,
        root: str | Path,
        pairs_dir: str | Path,
        protocol: Mapping[str, Any],
        voxel_size: float = 0.3,
        batch_size: int = 1,
        num_workers: int = 0,
        augmentation: Mapping[str, Any] | None = None,
    ):
        super().__init__()
        self.root = Path(root)
        self.pairs_dir = Path(pairs_dir)
        self.protocol = PairProtocol.from_config(protocol)
        self.voxel_size = voxel_size
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.augmentation = PairAugmentation(**augmentation) if augmentation else None
        self.datasets: dict[str, KittiPairDataset] = {}

    def _dataset(self, split: str, augment: bool) -> KittiPairDataset:
        if split not in self.datasets:
            pairs = read_pair_list(pair_list_path(self.pairs_dir, split), protocol=self.protocol, split=split)
            self.datasets[split] = KittiPairDataset(
                self.root,
                pairs,
                voxel_size=self.voxel_size,
                augmentation=self.augmentation if augment else None,
            )
        return self.datasets[split]

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit"):
            self._dataset("train", augment=True)
            self._dataset("val", augment=False)
        if stage in (None, "validate"):
            self._dataset("val", augment=False)
        if stage in (None, "test", "predict"):
            self._dataset("test", augment=False)

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        return DataLoader(
            self.datasets[split],
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            collate_fn=collate_pairs,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)
