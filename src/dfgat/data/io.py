"""Reading point clouds from the formats LiDAR users have on disk, picked by file extension."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# The largest coordinate a scan may hold, in metres (100,000 km: UTM, ECEF and map frames far from
# their origin fit; no LiDAR measures further). A finite 3e38 passes the NaN check, then overflows the
# voxel grids (Open3D's "voxel_size is too small"): such points are damaged data, refused by scan.
MAX_COORDINATE_M = 1.0e8


class PointCloudError(ValueError):
    """A point cloud file that cannot be used, with the path and what was expected."""


class ScanImportError(ValueError):
    """A scan folder, a recording or a poses file that cannot be imported, with the path (and line)
    at fault (here, below both dfgat.data.scan_import and dfgat.data.recordings, which raise it)."""


@dataclass
class PointCloud:
    """xyz: (N, 3) float32 in metres; intensity: (N,) float32 or None when the format has none."""

    xyz: np.ndarray
    intensity: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.xyz)


def _read_kitti_bin(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    size = path.stat().st_size
    if size % 16 != 0:
        raise PointCloudError(
            f"{path}: {size} bytes is not a multiple of 16; a KITTI .bin holds float32 rows of "
            "(x, y, z, reflectance)"
        )
    rows = np.fromfile(path, dtype=np.float32).reshape(-1, 4)
    return rows[:, :3], rows[:, 3]


def _read_open3d(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    import open3d as o3d

    try:
        cloud = o3d.t.io.read_point_cloud(filename=str(path))
    except RuntimeError as error:
        raise PointCloudError(f"{path}: Open3D could not read it ({error})") from error
    if "positions" not in cloud.point:
        raise PointCloudError(f"{path}: no points could be read (is it a valid {path.suffix} file?)")
    xyz = cloud.point.positions.numpy()
    intensity = None
    for key in ("intensity", "intensities", "reflectance", "remission"):
        if key in cloud.point:
            intensity = cloud.point[key].numpy().reshape(-1)
            break
    return xyz, intensity


def _split_columns(array: np.ndarray, path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    if array.ndim != 2 or array.shape[1] < 3:
        raise PointCloudError(
            f"{path}: expected an (N, 3) or (N, 4) array of points, got shape {array.shape}"
        )
    return array[:, :3], (array[:, 3] if array.shape[1] >= 4 else None)


def _read_npy(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    return _split_columns(np.load(path, allow_pickle=False), path)


def _read_npz(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    with np.load(path, allow_pickle=False) as archive:
        for key in ("points", "xyz", "pcd", "arr_0"):
            if key in archive:
                xyz, intensity = _split_columns(archive[key], path)
                for intensity_key in ("intensity", "reflectance"):
                    if intensity_key in archive:
                        intensity = archive[intensity_key].reshape(-1)
                return xyz, intensity
        raise PointCloudError(
            f"{path}: no array named 'points', 'xyz', 'pcd' or 'arr_0' (found {sorted(archive.files)})"
        )


def _read_text(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        array = np.loadtxt(path, dtype=np.float64, ndmin=2, delimiter=None, comments="#")
    except ValueError as error:
        # a comma-separated file is common too
        try:
            array = np.loadtxt(path, dtype=np.float64, ndmin=2, delimiter=",", comments="#")
        except ValueError:
            raise PointCloudError(
                f"{path}: not a whitespace- or comma-separated table of numbers ({error})"
            ) from error
    return _split_columns(array, path)


_READERS: dict[str, Callable[[Path], tuple[np.ndarray, np.ndarray | None]]] = {
    ".bin": _read_kitti_bin,
    ".pcd": _read_open3d,
    ".ply": _read_open3d,
    ".npy": _read_npy,
    ".npz": _read_npz,
    ".xyz": _read_text,
    ".txt": _read_text,
}

SUPPORTED_EXTENSIONS = tuple(_READERS)


def drop_non_finite(
    xyz: np.ndarray, intensity: np.ndarray | None, source: str
) -> tuple[np.ndarray, np.ndarray | None]:
    """Remove points with a NaN or infinite coordinate, warning with their count."""
    finite = np.isfinite(xyz).all(axis=1)
    dropped = int((~finite).sum())
    if dropped:
        warnings.warn(
            f"{source}: dropped {dropped} of {len(xyz)} points with NaN or infinite coordinates", stacklevel=3
        )
        xyz = xyz[finite]
        intensity = intensity[finite] if intensity is not None else None
    return xyz, intensity


def check_coordinate_range(xyz: np.ndarray, source: str) -> None:
    """Refuse a cloud (N, 3) with a coordinate beyond MAX_COORDINATE_M, naming `source`, the point
    and its value."""
    if len(xyz) == 0:
        return
    largest = np.abs(xyz).max(axis=1)
    index = int(np.argmax(largest))
    if largest[index] > MAX_COORDINATE_M:
        far = int((largest > MAX_COORDINATE_M).sum())
        raise PointCloudError(
            f"{source}: point {index} has a coordinate of {float(largest[index]):.3g} m ({far} point(s) beyond "
            f"{MAX_COORDINATE_M:.0e} m, the largest a scan may hold); the file holds damaged values"
        )


def read_points(path: str | Path, min_points: int = 1, dtype: type = np.float32) -> PointCloud:
    """Read a point cloud by extension: .bin (KITTI float32 x, y, z, reflectance), .pcd, .ply,
    .npy / .npz ((N, 3) or (N, 4) arrays), .xyz / .txt (N rows of 3 or 4 numbers).

    Returns xyz as `dtype` (float32 by default; float64 keeps map coordinates far from the origin
    exact) and float32 intensity when the file has it. Points with NaN or infinite
    coordinates are dropped with a warning; a cloud with a coordinate beyond MAX_COORDINATE_M or
    with fewer than `min_points` points raises.
    """
    path = Path(path)
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        raise PointCloudError(
            f"{path}: unknown point cloud extension {path.suffix!r}; expected one of {', '.join(SUPPORTED_EXTENSIONS)}"
        )
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such point cloud file")
    try:
        xyz, intensity = reader(path)
    except PointCloudError:
        raise
    except (ValueError, EOFError, OSError) as error:  # a truncated or foreign file of that extension
        raise PointCloudError(f"{path}: not a readable {path.suffix} point cloud ({error})") from error
    xyz, intensity = drop_non_finite(np.asarray(xyz), intensity, str(path))
    check_coordinate_range(xyz, str(path))
    if len(xyz) < min_points:
        raise PointCloudError(
            f"{path}: the cloud holds {len(xyz)} valid points, at least {min_points} expected"
            + (" (the file is empty)" if len(xyz) == 0 else "")
        )
    return PointCloud(
        xyz=np.ascontiguousarray(xyz, dtype=dtype),
        intensity=None if intensity is None else np.ascontiguousarray(intensity, dtype=np.float32),
    )
