"""Scan folders with their own ground-truth pairs: a user's drives, or the shared real dev drives.

A *set* is a folder of scans (`velodyne/` inside it, or the folder itself) in any format `read_points`
reads, plus a pairs file beside the scans:

    DRIVE/velodyne/000000.bin ...          scans; scan i is the i-th file in name order
    DRIVE/pairs.jsonl                      one JSON object per line: {"i": 0, "j": 5, "T_i_j": [12 floats]}
                                           (optional: "dist", "fitness" or "fit03")
    DRIVE/pairs.csv | pairs.tsv | pairs.txt  rows `i j` then 12 (3x4) or 16 (4x4) row-major values;
                                           an optional header line, blank lines and '#' comments

`T_i_j` maps points of scan j into scan i's frame: scan j is the source, scan i the reference, the
same convention as `dfgat.data.pairs.Pair.transform` (src -> ref). The dataset root is one set or a
folder of sets (its sub-folders that hold a pairs file, in name order); set k is `Pair.sequence` k.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dfgat.data.ground_truth_pairs import PAIR_FILE_NAMES, PairFileError, find_pairs_file, read_pairs_file
from dfgat.data.io import SUPPORTED_EXTENSIONS, PointCloud, read_points
from dfgat.data.pairs import Pair

__all__ = ["PAIR_FILE_NAMES", "PairFileError", "PairFolderDataset", "ScanFolder", "find_pairs_file"]


class ScanFolder:
    """One set: its scans in name order (scan_paths, as KittiSequence's) and its ground-truth pairs (`Pair`, sequence = `index`)."""

    def __init__(self, folder: str | Path, index: int = 0, pairs_file: str | Path | None = None):
        self.folder = Path(folder).expanduser()
        self.index = index
        scan_dir = self.folder / "velodyne" if (self.folder / "velodyne").is_dir() else self.folder
        self.scan_paths = sorted(p for p in scan_dir.iterdir() if p.suffix.lower() in SUPPORTED_EXTENSIONS)
        if not self.scan_paths:
            raise PairFileError(
                f"{scan_dir}: no point cloud files ({', '.join(SUPPORTED_EXTENSIONS)}); expected the set's scans"
            )
        path = Path(pairs_file) if pairs_file is not None else find_pairs_file(self.folder)
        if path is None or not path.is_file():
            raise PairFileError(f"{self.folder}: no pairs file; expected one of {', '.join(PAIR_FILE_NAMES)}")
        self.pairs_path = path
        self.pairs: list[Pair] = [
            Pair(
                index,
                ref_frame=row.i,
                src_frame=row.j,
                distance=row.distance,
                transform=row.transform,
                icp_fitness=row.fitness,
            )
            for row in read_pairs_file(path, num_scans=len(self.scan_paths))
        ]

    @property
    def name(self) -> str:
        return self.folder.name

    def __len__(self) -> int:
        return len(self.scan_paths)

    def read_scan(self, frame: int, min_points: int = 1) -> PointCloud:
        return read_points(self.scan_paths[frame], min_points=min_points)


class PairFolderDataset:
    """A root that is one set or a folder of sets -> its sets (indexable like KittiOdometry) and their
    pairs, filtered by ICP fitness and thinned to at most `max_pairs_per_set` evenly spaced pairs."""

    def __init__(self, root: str | Path, min_fitness: float = 0.0, max_pairs_per_set: int | None = None):
        self.root = Path(root).expanduser()
        if not self.root.is_dir():
            raise PairFileError(f"data.root={self.root}: no such folder")
        if find_pairs_file(self.root) is not None:
            folders = [self.root]
        else:
            folders = sorted(p for p in self.root.iterdir() if p.is_dir() and find_pairs_file(p) is not None)
        if not folders:
            raise PairFileError(
                f"data.root={self.root}: neither it nor a sub-folder holds a pairs file "
                f"({', '.join(PAIR_FILE_NAMES)})"
            )
        self.sets = [ScanFolder(folder, index) for index, folder in enumerate(folders)]
        self.min_fitness = min_fitness
        self.max_pairs_per_set = max_pairs_per_set

    def __getitem__(self, index: int) -> ScanFolder:
        return self.sets[index]

    def set_pairs(self, index: int) -> list[Pair]:
        """The set's pairs whose fitness is at least min_fitness (a pair without one is kept)."""
        pairs = [p for p in self.sets[index].pairs if not p.icp_fitness < self.min_fitness]
        limit = self.max_pairs_per_set
        if limit is not None and len(pairs) > limit:
            pairs = [pairs[k] for k in np.linspace(0, len(pairs) - 1, limit).round().astype(int)]
        return pairs

    def pairs(self) -> list[Pair]:
        return [pair for index in range(len(self.sets)) for pair in self.set_pairs(index)]

    @property
    def set_names(self) -> dict[int, str]:
        return {s.index: s.name for s in self.sets}
