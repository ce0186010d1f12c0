"""The LightningDataModule that serves the keypoint cache's pairs to the matcher (the dataset and its
collate: `dfgat.data.keypoint_dataset`)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dfgat.data.keypoint_cache import KeypointCache, KeypointCacheError
from dfgat.data.keypoint_dataset import KeypointPairDataset, PadCollate
from dfgat.data.pairs import PairProtocol, pair_list_path, read_pair_list
from dfgat.lit.datamodules import SplitDataModule

DEFAULT_SPLITS = {"train": "train", "val": "val", "test": "test"}


class KeypointPairDataModule(SplitDataModule):
    """Train / val / test pairs of one protocol, read from the keypoint cache `dfgat-extract` wrote.

    splits: role (train, val, test) -> pair-list split name (default: the same names).
    Training: `train_random_headings` draws the heading of each side at random among the cached
    headings of the train split (true by default; the backbone really ran on those turned scans).
    Validation and test: heading 0 for both sides, or `eval_src_heading` for every source (e.g. 1:
    each source turned to its cached random heading, the robustness setting).
    """

    def __init__(
        self,
        cache_dir: str | Path,
        pairs_dir: str | Path,
        protocol: Mapping[str, Any],
        splits: Mapping[str, str] | None = None,
        batch_size: int = 8,
        num_workers: int = 0,
        num_keypoints: int = 256,
        train_random_headings: bool = True,
        eval_src_heading: int = 0,
    ):
        super().__init__()
        self.cache_dir = Path(cache_dir)
        self.pairs_dir = Path(pairs_dir)
        self.protocol = PairProtocol.from_config(protocol)
        self.splits = {**DEFAULT_SPLITS, **dict(splits or {})}
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.num_keypoints = num_keypoints
        self.train_random_headings = train_random_headings
        self.eval_src_heading = eval_src_heading
        self.collate = PadCollate(num_keypoints)
        self.datasets: dict[str, KeypointPairDataset] = {}
        self.cache: KeypointCache | None = None

    def _open_cache(self) -> KeypointCache:
        if self.cache is None:
            cache = KeypointCache.open(self.cache_dir)
            cached = cache.manifest.get("protocol_fingerprint")
            if cached is not None and cached != self.protocol.fingerprint:
                raise KeypointCacheError(
                    f"{self.cache_dir}: extracted for the pairs of protocol fingerprint {cached}, not for protocol "
                    f"{self.protocol.name!r} ({self.protocol.fingerprint}); point cache_dir at this protocol's cache "
                    "or run `dfgat-extract` for it"
                )
            self.cache = cache
        return self.cache

    def num_headings(self, split: str) -> int:
        """How many headings the cache holds for a pair-list split (1 when the manifest does not say)."""
        return int(self._open_cache().manifest.get("headings", {}).get(split, 1))

    def _dataset(self, role: str) -> KeypointPairDataset:
        if role not in self.datasets:
            split = self.splits[role]
            pairs = read_pair_list(pair_list_path(self.pairs_dir, split), protocol=self.protocol, split=split)
            if not pairs:
                raise ValueError(f"the {split!r} pair list in {self.pairs_dir} is empty")
            headings = self.num_headings(split)
            if role == "train":
                if self.train_random_headings and headings < 2:
                    raise ValueError(
                        f"train_random_headings=true, but {self.cache_dir} holds one heading for split {split!r}: "
                        "extract with headings.train >= 2, or set datamodule.train_random_headings=false"
                    )
                dataset = KeypointPairDataset(
                    self._open_cache(), pairs, self.num_keypoints, headings, self.train_random_headings
                )
            else:
                if not 0 <= self.eval_src_heading < headings:
                    raise ValueError(
                        f"eval_src_heading={self.eval_src_heading}, but {self.cache_dir} holds headings "
                        f"0..{headings - 1} for split {split!r}"
                    )
                dataset = KeypointPairDataset(
                    self._open_cache(), pairs, self.num_keypoints, headings, src_heading=self.eval_src_heading
                )
            self.datasets[role] = dataset
        return self.datasets[role]

    def setup(self, stage: str | None = None) -> None:
        roles = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("test",)}
        for role in roles.get(stage or "", ("train", "val", "test")):
            self._dataset(role)

    @property
    def feature_dims(self) -> dict[str, int]:
        """Widths of what the cache holds, read from one entry: descriptors (D), global_feature (G),
        fpfh (33) and patches (P points)."""
        dataset = next(iter(self.datasets.values()), None) or self._dataset("test")
        pair = dataset.pairs[0]
        entry = self._open_cache().read(pair.sequence, pair.ref_frame, 0)
        return {
            "descriptors": int(entry.descriptors.shape[1]),
            "global_feature": int(entry.global_feature.shape[0]),
            "fpfh": int(entry.fpfh.shape[1]),
            "patches": int(entry.patches.shape[1]),
        }
