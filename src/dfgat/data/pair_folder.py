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

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dfgat.data.io import SUPPORTED_EXTENSIONS, PointCloud, read_points
from dfgat.data.pairs import Pair

PAIR_FILE_NAMES = ("pairs.jsonl", "pairs.csv", "pairs.tsv", "pairs.txt")
# rotations are stored with 6 decimals in the shared files; a real non-rigid matrix is off by far more
RIGID_TOLERANCE = 1e-3


class PairFileError(ValueError):
    """A pairs file or scan folder that cannot be used: names the file, the line and what was expected."""


def _transform(values: Sequence[float], where: str) -> np.ndarray:
    """12 (3x4) or 16 (4x4) row-major values -> (4, 4) rigid transform, or PairFileError."""
    array = np.asarray(values, dtype=np.float64)
    if array.size not in (12, 16):
        raise PairFileError(f"{where}: {array.size} transform values, expected 12 (3x4) or 16 (4x4)")
    if not np.isfinite(array).all():
        raise PairFileError(f"{where}: the transform holds NaN or infinite values")
    transform = np.eye(4)
    transform[: array.size // 4] = array.reshape(-1, 4)
    if array.size == 16 and not np.allclose(transform[3], [0, 0, 0, 1], atol=RIGID_TOLERANCE):
        raise PairFileError(
            f"{where}: the 4x4 transform's last row is {transform[3].tolist()}, expected 0 0 0 1"
        )
    rotation = transform[:3, :3]
    orthogonality = float(np.abs(rotation.T @ rotation - np.eye(3)).max())
    determinant = float(np.linalg.det(rotation))
    if orthogonality > RIGID_TOLERANCE or abs(determinant - 1.0) > RIGID_TOLERANCE:
        raise PairFileError(
            f"{where}: not a rigid transform (|R^T R - I| = {orthogonality:.2g}, det R = {determinant:.4f}); "
            "expected a rotation and a translation"
        )
    return transform


def _frame(value: object, where: str, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise PairFileError(f"{where}: {name} = {value!r} is not a scan index")
    try:
        number = float(value)
    except ValueError:
        raise PairFileError(f"{where}: {name} = {value!r} is not a scan index") from None
    if not number.is_integer() or number < 0:
        raise PairFileError(f"{where}: {name} = {value!r} is not a scan index (a whole number >= 0)")
    return int(number)


def _jsonl_rows(path: Path) -> list[tuple[int, int, np.ndarray, float, float, int]]:
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{path}:{number}"
        try:
            entry = json.loads(line)
        except json.JSONDecodeError as error:
            raise PairFileError(f"{where}: not a JSON object ({error.msg})") from None
        if not isinstance(entry, dict) or not {"i", "j", "T_i_j"} <= set(entry):
            raise PairFileError(f"{where}: expected an object with keys i, j and T_i_j")
        values = entry["T_i_j"]
        if not isinstance(values, list) or not all(isinstance(v, (int, float)) for v in values):
            raise PairFileError(f"{where}: T_i_j must be a list of 12 or 16 numbers")
        fitness = entry.get("fitness", entry.get("fit03", math.nan))
        fitness = math.nan if fitness is None else float(fitness)
        distance = float(entry["dist"]) if isinstance(entry.get("dist"), (int, float)) else math.nan
        i, j = _frame(entry["i"], where, "i"), _frame(entry["j"], where, "j")
        rows.append((i, j, _transform(values, where), distance, fitness, number))
    return rows


def _table_rows(path: Path) -> list[tuple[int, int, np.ndarray, float, float, int]]:
    rows = []
    first = True  # the first non-blank line may be a header of names
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.split("#", 1)[0].replace(",", " ").split()
        if not text:
            continue
        where = f"{path}:{number}"
        try:
            values = [float(v) for v in text]
        except ValueError:
            if first:
                first = False
                continue
            raise PairFileError(f"{where}: expected numbers `i j` and 12 or 16 transform values") from None
        first = False
        if len(values) not in (14, 18):
            raise PairFileError(
                f"{where}: {len(values)} values, expected `i j` and 12 or 16 transform values"
            )
        i, j = _frame(values[0], where, "i"), _frame(values[1], where, "j")
        rows.append((i, j, _transform(values[2:], where), math.nan, math.nan, number))
    return rows


def find_pairs_file(folder: Path) -> Path | None:
    """The pairs file of a set folder (first of PAIR_FILE_NAMES present), or None."""
    for name in PAIR_FILE_NAMES:
        if (folder / name).is_file():
            return folder / name
    return None


class ScanFolder:
    """One set: its scans in name order and its ground-truth pairs (`Pair`, sequence = `index`)."""

    def __init__(self, folder: str | Path, index: int = 0, pairs_file: str | Path | None = None):
        self.folder = Path(folder).expanduser()
        self.index = index
        scan_dir = self.folder / "velodyne" if (self.folder / "velodyne").is_dir() else self.folder
        self.scans = sorted(p for p in scan_dir.iterdir() if p.suffix.lower() in SUPPORTED_EXTENSIONS)
        if not self.scans:
            raise PairFileError(
                f"{scan_dir}: no point cloud files ({', '.join(SUPPORTED_EXTENSIONS)}); expected the set's scans"
            )
        path = Path(pairs_file) if pairs_file is not None else find_pairs_file(self.folder)
        if path is None or not path.is_file():
            raise PairFileError(f"{self.folder}: no pairs file; expected one of {', '.join(PAIR_FILE_NAMES)}")
        self.pairs_path = path
        reader = _jsonl_rows if path.suffix == ".jsonl" else _table_rows
        self.pairs: list[Pair] = []
        for i, j, transform, distance, fitness, line in reader(path):
            for name, frame in (("i", i), ("j", j)):
                if frame >= len(self.scans):
                    raise PairFileError(
                        f"{path}:{line}: {name} = {frame} but {scan_dir} holds {len(self.scans)} scans "
                        f"(0..{len(self.scans) - 1})"
                    )
            if math.isnan(distance):
                distance = float(np.linalg.norm(transform[:3, 3]))
            self.pairs.append(
                Pair(
                    index,
                    ref_frame=i,
                    src_frame=j,
                    distance=distance,
                    transform=transform,
                    icp_fitness=fitness,
                )
            )

    @property
    def name(self) -> str:
        return self.folder.name

    def __len__(self) -> int:
        return len(self.scans)

    def read_scan(self, frame: int, min_points: int = 1) -> PointCloud:
        return read_points(self.scans[frame], min_points=min_points)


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
