"""Pairs files: ground-truth pairs of one drive's scans, written by a user or shipped with a drive.

    pairs.jsonl                            one JSON object per line: {"i": 0, "j": 5, "T_i_j": [12 floats]}
                                           (optional: "dist", "fitness" or "fit03")
    pairs.csv | pairs.tsv | pairs.txt      rows `i j` then 12 (3x4) or 16 (4x4) row-major values;
                                           an optional header line, blank lines and '#' comments

`T_i_j` maps points of scan j into scan i's frame (scan j the source, scan i the reference). Every
bad row (a non-rigid or non-finite transform, a frame that is not an index) is refused by line.
Read by the pair folders of `dfgat-eval data=folder` and by `dfgat-pairs` for an imported drive
whose pairs the user gives (data=own data.pairs=FILE).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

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


@dataclass(frozen=True)
class PairRow:
    """One row of a pairs file: frames i (reference) and j (source), T_i_j (4, 4), the recorded
    distance and ICP fitness (NaN when absent) and the file line it came from."""

    i: int
    j: int
    transform: np.ndarray
    distance: float
    fitness: float
    line: int


def read_pairs_file(path: str | Path, num_scans: int | None = None) -> list[PairRow]:
    """A pairs file (.jsonl, else a table) -> its rows; with `num_scans`, a frame beyond the scans is
    refused by line. The distance defaults to the length of T_i_j's translation."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise PairFileError(f"{path}: no such pairs file")
    reader = _jsonl_rows if path.suffix == ".jsonl" else _table_rows
    rows = []
    for i, j, transform, distance, fitness, line in reader(path):
        if num_scans is not None:
            for name, frame in (("i", i), ("j", j)):
                if frame >= num_scans:
                    raise PairFileError(
                        f"{path}:{line}: {name} = {frame} but the drive holds {num_scans} scans "
                        f"(0..{num_scans - 1})"
                    )
        if math.isnan(distance):
            distance = float(np.linalg.norm(transform[:3, 3]))
        rows.append(PairRow(i, j, transform, distance, fitness, line))
    return rows


def find_pairs_file(folder: Path) -> Path | None:
    """The pairs file of a folder (first of PAIR_FILE_NAMES present), or None."""
    for name in PAIR_FILE_NAMES:
        if (folder / name).is_file():
            return folder / name
    return None
