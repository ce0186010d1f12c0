"""A folder of the user's scans: which files are scans, in which order, and their times.

folder/ (or folder/velodyne/)   point clouds in any format `read_points` reads, in natural name order
folder/times.txt                 one timestamp (s) per scan; without it, scans 0.1 s apart
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from dfgat.data.io import SUPPORTED_EXTENSIONS, ScanImportError

SCAN_PERIOD_S = 0.1  # when the folder has no times.txt: a 10 Hz spinning LiDAR


def _natural_key(path: Path) -> list[Any]:
    """scan_2 before scan_10: digits compare as numbers."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


# files beside the scans that are not scans (.txt is also a point cloud format)
SIDE_FILE_NAMES = ("times.txt", "calib.txt")
SIDE_FILE_PREFIXES = ("poses", "pairs", "timestamps")


def _is_side_file(path: Path) -> bool:
    return path.name.lower() in SIDE_FILE_NAMES or path.name.lower().startswith(SIDE_FILE_PREFIXES)


def list_scans(folder: str | Path) -> list[Path]:
    """The point cloud files of a folder (or of its velodyne/ subfolder), in natural name order; files
    named times.txt, calib.txt or poses* / pairs* / timestamps* are not scans."""
    folder = Path(folder).expanduser()
    if not folder.is_dir():
        raise ScanImportError(f"{folder}: no such folder of scans")
    scan_dir = folder / "velodyne" if (folder / "velodyne").is_dir() else folder
    scans = sorted(
        (
            p
            for p in scan_dir.iterdir()
            if p.is_file() and p.suffix.lower() in SUPPORTED_EXTENSIONS and not _is_side_file(p)
        ),
        key=_natural_key,
    )
    if len(scans) < 2:
        raise ScanImportError(
            f"{scan_dir}: {len(scans)} point cloud file(s) ({', '.join(SUPPORTED_EXTENSIONS)}); a drive needs at least 2"
        )
    return scans


def read_timestamps(folder: str | Path, count: int) -> np.ndarray:
    """The folder's times.txt (one timestamp in seconds per scan), else `count` scans 0.1 s apart."""
    path = Path(folder).expanduser() / "times.txt"
    if not path.is_file():
        return np.arange(count) * SCAN_PERIOD_S
    try:
        times = np.loadtxt(path, dtype=np.float64, ndmin=1)
    except ValueError as error:
        raise ScanImportError(f"{path}: expected one timestamp (s) per line ({error})") from error
    if len(times) != count:
        raise ScanImportError(f"{path}: {len(times)} timestamps for {count} scans")
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise ScanImportError(f"{path}: timestamps must be finite and increase from scan to scan")
    return times
