"""The pairs of an evaluation and how their scans are read and turned.

- `random_heading`: the robustness turn of a source scan, seeded by (seed, sequence, frame). It is an
  evaluation's test condition; the keypoint cache's extra headings (`dfgat.pipelines.training_cache.
  heading_rotation`) are training augmentation and keep their own generator.
- `BenchmarkPairs`: a dataset's pairs, read as `ScanPair`s with that turn applied when asked.
- `read_eval_pairs`: the dataset and pair list an evaluation's settings name.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dfgat.data.transforms import PairAugmentation
from dfgat.eval.settings import EvalSettings
from dfgat.geometry.se3 import apply, invert

PairId = tuple[int, int, int]  # (sequence, src_frame, ref_frame)


def random_heading(seed: int, sequence: int, frame: int, roll_pitch_deg: float = 2.0) -> np.ndarray:
    """(4, 4): a seeded turn about the sensor, yaw over the full circle, roll and pitch of up to
    `roll_pitch_deg` (the robustness setting: loop closures, not only consecutive driving)."""
    turn = PairAugmentation(yaw_range_deg=180.0, roll_pitch_range_deg=roll_pitch_deg)
    return turn.random_rotation(np.random.default_rng([seed, 7919, sequence, frame]))


def ground_truth_after_turn(transform_gt: np.ndarray, src_turn: np.ndarray) -> np.ndarray:
    """The src -> ref ground truth once the source scan is turned: src' = R src, so T' = T inv(R)."""
    return transform_gt @ invert(src_turn)


@dataclass
class ScanPair:
    """One pair as the methods get it: src (N, 3) and ref (M, 3) float32 in their sensor frames, the
    source turned by `turn` (4, 4; the identity unless robustness), and `transform` (4, 4) mapping
    the (turned) source into the reference."""

    ids: PairId
    src: np.ndarray
    ref: np.ndarray
    transform: np.ndarray
    turn: np.ndarray = field(default_factory=lambda: np.eye(4))


@dataclass
class BenchmarkPairs:
    """The pairs of an evaluation and how their scans are read. dataset: indexed by a pair's
    sequence, each item with read_scan(frame) (`KittiOdometry`, `PairFolderDataset`); pairs: items
    with sequence, src_frame, ref_frame and transform (src -> ref, 4 x 4). With `robustness` every
    source scan is turned to its `random_heading` under `seed`."""

    dataset: Any
    pairs: Sequence[Any]
    seed: int = 0
    robustness: bool = False

    def __len__(self) -> int:
        return len(self.pairs)

    def __iter__(self) -> Iterator[ScanPair]:
        return (self.read(pair) for pair in self.pairs)

    @staticmethod
    def ids(pair: Any) -> PairId:
        return (int(pair.sequence), int(pair.src_frame), int(pair.ref_frame))

    def read(self, pair: Any) -> ScanPair:
        """One pair's scans, the source turned when robustness."""
        sequence = self.dataset[pair.sequence]
        src = sequence.read_scan(pair.src_frame).xyz.astype(np.float32)
        ref = sequence.read_scan(pair.ref_frame).xyz.astype(np.float32)
        ids = self.ids(pair)
        if not self.robustness:
            return ScanPair(ids, src, ref, pair.transform)
        turn = random_heading(self.seed, *ids[:2])
        src = apply(turn, src.astype(np.float64)).astype(np.float32)
        return ScanPair(ids, src, ref, ground_truth_after_turn(pair.transform, turn), turn)


def scan_hash_cache(settings: EvalSettings, output_dir: str | Path) -> Path:
    """Where an evaluation remembers its scans' content hashes: beside the pair lists (dfgat's), or
    for scan folders (data.type=folder: the user's, never written) in the evaluation's own folder."""
    from dfgat.files.content_hash import CACHE_NAME

    folder = output_dir if settings.data.type == "folder" else settings.pairs_dir
    return Path(folder).expanduser() / CACHE_NAME


def read_eval_pairs(settings: EvalSettings, hashes: Any = None) -> tuple[Any, list[Any]]:
    """The dataset the scans come from and the full pair list to evaluate (before num_pairs):
    a KITTI-layout root with the protocol's pair lists (refused when one of their scans changed
    since they were built; hashed through `hashes`, a ContentHashes), or (data.type=folder) scan
    folders with their own pairs files (`dfgat.data.scan_folders`)."""
    from dfgat.data.kitti import KittiOdometry
    from dfgat.data.pairs import PairProtocol, pair_list_path, read_pair_list
    from dfgat.data.scan_folders import PairFolderDataset

    data, split = settings.data, settings.split
    if data.type == "folder":
        dataset = PairFolderDataset(data.root, data.min_fitness, data.max_pairs_per_set)
        pairs = dataset.pairs()
        where = f"data.root={data.root} (min_fitness {data.min_fitness})"
    else:
        protocol = PairProtocol.from_config(settings.protocol)
        dataset = KittiOdometry(data.root)
        path = pair_list_path(settings.pairs_dir, split)
        pairs = read_pair_list(path, protocol=protocol, split=split, dataset=dataset, hashes=hashes)
        where = f"the {split!r} pair list in {settings.pairs_dir}"
        if not pairs and split in protocol.time_split:
            start, end = protocol.time_split[split]
            # a short drive's share of a few scans spans too little path for a partner in the band
            where += (
                f" (its share of the drive, protocol.time_split.{split}=[{start:g}, {end:g}], may be "
                "too short for a partner: give it more of the drive, e.g. "
                f"protocol.time_split.{split}=[{max(0.0, start - 0.1):g}, {end:g}] with the split before it shortened)"
            )
    if not pairs:
        raise ValueError(f"{where}: no pairs to evaluate")
    return dataset, pairs


def pairs_fingerprint(pairs: Sequence[Any]) -> str:
    """SHA-1 of a pair list's frames and ground-truth transforms (what a resumed journal must share)."""
    digest = hashlib.sha1()
    for pair in pairs:
        digest.update(repr(pair.key).encode())
        digest.update(pair.transform.round(9).tobytes())
    return digest.hexdigest()[:16]
