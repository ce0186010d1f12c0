"""LightningDataModules: the pair lists of a protocol served as stacked batches."""

from __future__ import annotations

import multiprocessing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader

from dfgat.data.datasets import KittiPairDataset, SeededEpochSampler, collate_pairs
from dfgat.data.pairs import PairProtocol, pair_list_path, read_pair_list
from dfgat.data.transforms import PairAugmentation
from dfgat.models.backbone import prepare_batch


class PyramidCollate:
    """collate_pairs, then the KPConv pyramid over the 2B clouds (sources first, then references),
    built in the loader's workers so the training process only runs the network.

    Adds features: (sum N, 1) ones and pyramid: list of PyramidLevel to the batch.
    """

    def __init__(
        self,
        first_voxel_size: float,
        num_levels: int,
        radius_factor: float = 2.5,
        max_neighbors: int | list[int] = 32,
    ):
        self.first_voxel_size = first_voxel_size
        self.num_levels = num_levels
        self.radius_factor = radius_factor
        self.max_neighbors = list(max_neighbors) if not isinstance(max_neighbors, int) else max_neighbors

    def __call__(self, items: list[dict]) -> dict[str, Any]:
        batch: dict[str, Any] = collate_pairs(items)
        points = torch.cat([batch["src_points"], batch["ref_points"]]).numpy()
        lengths = torch.cat([batch["src_lengths"], batch["ref_lengths"]]).numpy()
        # in a loader worker the workers already share the cores: one search thread each saves
        # starting two threads per search (faster a batch, the same neighbours; docs/benchmarks.md)
        workers = 1 if torch.utils.data.get_worker_info() is not None else -1
        batch["features"], batch["pyramid"] = prepare_batch(
            points,
            lengths,
            self.first_voxel_size,
            self.num_levels,
            self.radius_factor,
            self.max_neighbors,
            workers,
        )
        return batch


def worker_context(num_workers: int) -> multiprocessing.context.BaseContext | None:
    """The start method for a loader's worker processes: None (torch's default) except inside a
    joblib (loky) worker, e.g. a `hydra/launcher=joblib` sweep job, where the default start method is
    loky's own and would have to pickle the dataset; there the workers are forked where the platform
    can fork."""
    if num_workers > 0 and multiprocessing.get_start_method(allow_none=True) == "loky":
        if "fork" in multiprocessing.get_all_start_methods():
            return multiprocessing.get_context("fork")
    return None


class SplitDataModule(L.LightningDataModule):
    """The loaders both pair DataModules share: subclasses build `_dataset(split)` and set `collate`,
    `batch_size` and `num_workers`; training shuffles, validation and test keep their order."""

    collate: Any
    batch_size: int
    num_workers: int

    def _dataset(self, split: str) -> Any:
        raise NotImplementedError

    def _loader(self, split: str, shuffle: bool, sampler: Any = None) -> DataLoader:
        return DataLoader(
            self._dataset(split),
            batch_size=self.batch_size,
            shuffle=shuffle,
            sampler=sampler,
            num_workers=self.num_workers,
            collate_fn=self.collate,
            persistent_workers=self.num_workers > 0,
            multiprocessing_context=worker_context(self.num_workers),
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)


class KittiPairDataModule(SplitDataModule):
    """Train / val / test pairs of one protocol, read from the lists `dfgat-pairs` wrote.

    Training pairs are augmented (random yaw over the full circle, small roll and pitch, jitter);
    validation and test pairs are served as recorded (`max_eval_pairs` of them, evenly spaced, where set).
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
        pyramid: Mapping[str, Any] | None = None,
        eval_augmentation: Mapping[str, Any] | None = None,
        eval_seed: int = 0,
        max_eval_pairs: int | None = None,
        epoch_seed: int | None = None,
    ):
        super().__init__()
        if max_eval_pairs is not None and int(max_eval_pairs) < 1:
            raise ValueError(
                f"datamodule.max_eval_pairs={max_eval_pairs}: expected a count >= 1, or null for all"
            )
        self.root = Path(root)
        self.pairs_dir = Path(pairs_dir)
        self.protocol = PairProtocol.from_config(protocol)
        self.voxel_size = voxel_size
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.augmentation = PairAugmentation(**augmentation) if augmentation else None
        # e.g. every source turned to a random heading: evaluates loop closures, not only driving
        self.eval_augmentation = PairAugmentation(**eval_augmentation) if eval_augmentation else None
        self.eval_seed = eval_seed
        # a long val list (hundreds of pairs over several drives) thinned to this many, evenly spaced,
        # so that every val drive is in it (the first N pairs would all be the first drive's)
        self.max_eval_pairs = None if max_eval_pairs is None else int(max_eval_pairs)
        # training order and augmentation per epoch from [epoch_seed, epoch] (SeededEpochSampler): a run
        # resumed at an epoch's end repeats the uninterrupted one; null: torch's generator, as before
        self.epoch_seed = None if epoch_seed is None else int(epoch_seed)
        # with `pyramid` settings, batches carry the KPConv pyramid for the backbone
        self.collate = PyramidCollate(**pyramid) if pyramid else collate_pairs
        self.datasets: dict[str, KittiPairDataset] = {}

    def _dataset(self, split: str) -> KittiPairDataset:
        if split not in self.datasets:
            augment = split == "train"
            pairs = read_pair_list(pair_list_path(self.pairs_dir, split), protocol=self.protocol, split=split)
            if not augment and self.max_eval_pairs is not None and len(pairs) > self.max_eval_pairs:
                keep = np.unique(np.linspace(0, len(pairs) - 1, num=self.max_eval_pairs).round().astype(int))
                pairs = [pairs[int(i)] for i in keep]
            self.datasets[split] = KittiPairDataset(
                self.root,
                pairs,
                voxel_size=self.voxel_size,
                augmentation=self.augmentation if augment else self.eval_augmentation,
                augmentation_seed=None if augment else self.eval_seed,
            )
        return self.datasets[split]

    def train_dataloader(self) -> DataLoader:
        if self.epoch_seed is None:
            return super().train_dataloader()
        sampler = SeededEpochSampler(len(self._dataset("train")), self.epoch_seed)
        return self._loader("train", shuffle=False, sampler=sampler)

    def setup(self, stage: str | None = None) -> None:
        splits = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("test",)}
        for split in splits.get(stage or "", ("train", "val", "test")):
            self._dataset(split)
