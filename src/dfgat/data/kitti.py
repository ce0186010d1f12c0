"""The KITTI odometry layout: scans, calibration, timestamps and poses, for real and synthetic data alike.

    root/sequences/XX/velodyne/NNNNNN.bin   float32 rows (x, y, z, reflectance), LiDAR frame
    root/sequences/XX/calib.txt             line `Tr:` = 3x4 velodyne -> cam0
    root/sequences/XX/times.txt             one timestamp (s) per scan
    root/poses/XX.txt                       3x4 row-major per scan: cam0 of frame i -> cam0 of frame 0

LiDAR pose of frame i in the world: W_i = P_i Tr. The transform mapping LiDAR points of frame j
into the LiDAR frame of frame i: T_ij = inv(W_i) W_j.
"""

from __future__ import annotations

from collections.abc import Iterable
from functools import cached_property
from pathlib import Path

import numpy as np

from dfgat.data.io import PointCloud, PointCloudError, read_points
from dfgat.files.atomic import atomic_write_text
from dfgat.geometry.se3 import invert, rotation_to_quaternion


class KittiFormatError(ValueError):
    """A KITTI file that is missing or malformed, with the path (and line) at fault."""


def _to_homogeneous(values: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :4] = values.reshape(3, 4)
    return transform


def read_calibration(path: Path) -> dict[str, np.ndarray]:
    """calib.txt -> {'Tr': (4, 4), 'P0': (3, 4), ...}; raises when `Tr` is absent or malformed."""
    if not path.is_file():
        raise KittiFormatError(f"{path}: calibration file not found (expected a `Tr:` line)")
    entries: dict[str, np.ndarray] = {}
    for line_number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        key, _, rest = line.partition(":")
        try:
            values = np.array(rest.split(), dtype=np.float64)
        except ValueError as error:
            raise KittiFormatError(f"{path}:{line_number}: non-numeric value in `{key}` ({error})") from error
        if values.size != 12:
            raise KittiFormatError(f"{path}:{line_number}: `{key}` has {values.size} values, 12 expected")
        entries[key.strip()] = values.reshape(3, 4)
    if "Tr" not in entries:
        raise KittiFormatError(f"{path}: no `Tr:` line (velodyne -> cam0 calibration)")
    entries["Tr"] = _to_homogeneous(entries["Tr"])
    return entries


def read_poses(path: Path) -> np.ndarray:
    """poses/XX.txt -> (F, 4, 4) cam0 poses; names the line of any row without 12 numbers."""
    poses = []
    for line_number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            values = np.array(line.split(), dtype=np.float64)
        except ValueError as error:
            raise KittiFormatError(f"{path}:{line_number}: non-numeric pose value ({error})") from error
        if values.size != 12:
            raise KittiFormatError(
                f"{path}:{line_number}: pose row has {values.size} values, 12 expected (a 3x4 row-major matrix)"
            )
        poses.append(_to_homogeneous(values))
    return np.stack(poses) if poses else np.zeros((0, 4, 4))


def _rows(matrices: Iterable[np.ndarray], fmt: str) -> str:
    return "".join(" ".join(fmt % value for value in matrix[:3, :4].ravel()) + "\n" for matrix in matrices)


def write_calibration(path: Path, cameras: list[np.ndarray], tr: np.ndarray) -> None:
    """calib.txt: P0.. (3, 4) camera matrices and Tr (4, 4) velodyne -> cam0, written atomically."""
    lines = [f"P{index}: " + _rows([matrix], "%.12e") for index, matrix in enumerate(cameras)]
    atomic_write_text(path, "".join(lines) + "Tr: " + _rows([tr], "%.12e"))


def write_poses(path: Path, poses: np.ndarray) -> None:
    """poses/XX.txt from (F, 4, 4) cam0 poses, written atomically."""
    atomic_write_text(path, _rows(poses, "%.12e"))


def write_tum_poses(path: Path, timestamps: np.ndarray, poses: np.ndarray) -> None:
    """A TUM trajectory from (F,) seconds and (F, 4, 4) poses: `timestamp tx ty tz qx qy qz qw` per
    line, written atomically."""
    lines = []
    for stamp, pose in zip(np.asarray(timestamps, dtype=np.float64), poses):
        values = [*pose[:3, 3], *rotation_to_quaternion(pose[:3, :3])]
        lines.append(f"{stamp:.9f} " + " ".join(f"{v:.12e}" for v in values) + "\n")
    atomic_write_text(path, "".join(lines))


def write_times(path: Path, timestamps: np.ndarray) -> None:
    """times.txt from (F,) seconds, written atomically."""
    atomic_write_text(path, "".join(f"{value:e}\n" for value in timestamps))


def read_times(path: Path) -> np.ndarray:
    """times.txt -> (F,) seconds."""
    try:
        return np.loadtxt(path, dtype=np.float64, ndmin=1)
    except ValueError as error:
        raise KittiFormatError(f"{path}: expected one timestamp per line ({error})") from error


class KittiSequence:
    """One odometry sequence. Poses are optional: sequences 11-21 ship none."""

    def __init__(
        self, directory: str | Path, poses_path: str | Path | None = None, sequence: int | None = None
    ):
        """directory: a folder holding velodyne/*.bin (calib.txt and times.txt beside it when known);
        poses_path: its poses file, if any; sequence: its id (from the folder name when omitted)."""
        self.directory = Path(directory)
        name = self.directory.name
        self.sequence = int(sequence) if sequence is not None else (int(name) if name.isdigit() else -1)
        self.poses_path = Path(poses_path) if poses_path is not None else None
        self.velodyne_dir = self.directory / "velodyne"
        if not self.velodyne_dir.is_dir():
            raise KittiFormatError(
                f"{self.velodyne_dir}: sequence {self.sequence:02d} has no velodyne folder "
                "(expected the KITTI layout root/sequences/XX/velodyne/NNNNNN.bin)"
            )
        self.scan_paths = sorted(self.velodyne_dir.glob("*.bin"))
        if not self.scan_paths:
            raise KittiFormatError(f"{self.velodyne_dir}: no .bin scans")
        frame_ids = [int(path.stem) for path in self.scan_paths]
        if frame_ids != list(range(len(frame_ids))):
            raise KittiFormatError(
                f"{self.velodyne_dir}: scan files are not numbered 000000..{len(frame_ids) - 1:06d}"
            )

    def __len__(self) -> int:
        return len(self.scan_paths)

    def __repr__(self) -> str:
        return f"KittiSequence({self.directory}, {len(self)} scans, poses={self.has_poses})"

    @cached_property
    def calibration(self) -> dict[str, np.ndarray]:
        return read_calibration(self.directory / "calib.txt")

    @property
    def velodyne_to_cam0(self) -> np.ndarray:
        """Tr: (4, 4)."""
        return self.calibration["Tr"]

    @cached_property
    def times(self) -> np.ndarray:
        """(F,) seconds, or an empty array when times.txt is absent."""
        path = self.directory / "times.txt"
        if not path.is_file():
            return np.zeros(0)
        times = read_times(path)
        if len(times) != len(self):
            raise KittiFormatError(f"{path}: {len(times)} timestamps for {len(self)} scans")
        return times

    @property
    def has_poses(self) -> bool:
        return self.poses_path is not None and self.poses_path.is_file()

    @cached_property
    def cam0_poses(self) -> np.ndarray:
        """P_i: (F, 4, 4), cam0 of frame i -> cam0 of frame 0."""
        if not self.has_poses:
            raise KittiFormatError(
                f"{self.poses_path or self.directory}: no poses for sequence {self.sequence:02d} "
                "(KITTI ships poses for 00-10 only)"
            )
        poses = read_poses(self.poses_path)
        if len(poses) != len(self):
            raise KittiFormatError(
                f"{self.poses_path}: {len(poses)} poses for {len(self)} scans in {self.velodyne_dir}"
            )
        return poses

    @cached_property
    def lidar_poses(self) -> np.ndarray:
        """W_i = P_i Tr: (F, 4, 4), LiDAR frame i -> world."""
        return self.cam0_poses @ self.velodyne_to_cam0

    def relative_transform(self, i: int, j: int) -> np.ndarray:
        """T_ij = inv(W_i) W_j: (4, 4), maps LiDAR points of frame j into the LiDAR frame of frame i."""
        return invert(self.lidar_poses[i]) @ self.lidar_poses[j]

    def positions(self) -> np.ndarray:
        """(F, 3) LiDAR centres in the world frame."""
        return self.lidar_poses[:, :3, 3]

    def read_scan(self, frame: int, min_points: int = 1) -> PointCloud:
        if not 0 <= frame < len(self):
            raise IndexError(f"sequence {self.sequence:02d} has frames 0..{len(self) - 1}, asked for {frame}")
        return read_points(self.scan_paths[frame], min_points=min_points)


class KittiOdometry:
    """The dataset root: `KittiOdometry(root)[8]` is sequence 08."""

    def __init__(self, root: str | Path):
        self.root = Path(root).expanduser()
        if not (self.root / "sequences").is_dir():
            raise KittiFormatError(
                f"{self.root}: not a KITTI odometry root (expected {self.root / 'sequences'}/XX/velodyne/*.bin"
                " and poses/XX.txt; generate the synthetic one with `dfgat-synth` or set data.root)"
            )
        self._sequences: dict[int, KittiSequence] = {}

    def available_sequences(self) -> list[int]:
        return sorted(int(p.name) for p in (self.root / "sequences").iterdir() if p.name.isdigit())

    def __getitem__(self, sequence: int) -> KittiSequence:
        if sequence not in self._sequences:
            if not (self.root / "sequences" / f"{int(sequence):02d}").is_dir():
                raise KittiFormatError(
                    f"{self.root}: sequence {int(sequence):02d} is missing (found {self.available_sequences()})"
                )
            self._sequences[sequence] = KittiSequence(
                self.root / "sequences" / f"{int(sequence):02d}",
                poses_path=self.root / "poses" / f"{int(sequence):02d}.txt",
                sequence=sequence,
            )
        return self._sequences[sequence]


__all__ = [
    "KittiFormatError",
    "KittiOdometry",
    "KittiSequence",
    "PointCloudError",
    "read_calibration",
    "read_poses",
    "read_times",
]
