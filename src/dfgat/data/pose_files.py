"""Poses files of the user's own drives, the format told by the number of values per line unless given:

    kitti   12 values: a 3x4 row-major matrix per scan
    tum     8 values: timestamp tx ty tz qx qy qz qw (one per scan, in scan order)
    matrix  16 values: a 4x4 row-major matrix per scan (comma- or space-separated; a header is allowed)

Every row is checked (numeric, finite, a rotation) and refused by file and line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dfgat.data.io import ScanImportError

POSE_FORMATS = {12: "kitti", 8: "tum", 16: "matrix"}


def _quaternion_matrix(qx: float, qy: float, qz: float, qw: float, where: str) -> np.ndarray:
    q = np.array([qw, qx, qy, qz])
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-6:
        raise ScanImportError(f"{where}: the quaternion ({qx}, {qy}, {qz}, {qw}) has no length")
    w, x, y, z = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def read_pose_file(path: str | Path, pose_format: str = "auto") -> np.ndarray:
    """A poses file (module docstring) -> (F, 4, 4) poses, refused by line when a row is malformed,
    not numeric or not rigid."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise ScanImportError(f"{path}: no such poses file")
    if pose_format not in ("auto", *POSE_FORMATS.values()):
        raise ScanImportError(
            f"pose_format={pose_format!r}: expected auto, {', '.join(POSE_FORMATS.values())}"
        )
    poses, chosen = [], None
    for line_number, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        fields = text.replace(",", " ").split()
        try:
            values = np.array(fields, dtype=np.float64)
        except ValueError:
            if not poses:  # a header line such as "r00 r01 ..."
                continue
            raise ScanImportError(f"{path}:{line_number}: non-numeric pose value in {text[:60]!r}") from None
        where = f"{path}:{line_number}"
        kind = POSE_FORMATS.get(values.size)
        if pose_format != "auto" and kind != pose_format:
            raise ScanImportError(
                f"{where}: {values.size} values, a {pose_format} row has {_size(pose_format)}"
            )
        if kind is None:
            raise ScanImportError(f"{where}: {values.size} values; expected 12 (KITTI), 8 (TUM) or 16 (4x4)")
        if chosen is not None and kind != chosen:
            raise ScanImportError(f"{where}: a {kind} row in a file of {chosen} rows")
        chosen = kind
        if not np.all(np.isfinite(values)):
            raise ScanImportError(f"{where}: a value is not finite")
        pose = np.eye(4)
        if kind == "kitti":
            pose[:3, :4] = values.reshape(3, 4)
        elif kind == "matrix":
            pose = values.reshape(4, 4)
            if not np.allclose(pose[3], [0, 0, 0, 1], atol=1e-6):
                raise ScanImportError(f"{where}: the last row of a 4x4 pose must be 0 0 0 1")
        else:
            pose[:3, :3] = _quaternion_matrix(*values[4:8], where=where)
            pose[:3, 3] = values[1:4]
        rotation = pose[:3, :3]
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-4) or np.linalg.det(rotation) < 0:
            raise ScanImportError(f"{where}: the rotation is not a rotation (R R^T != I or det < 0)")
        poses.append(pose)
    if not poses:
        raise ScanImportError(f"{path}: no poses in the file")
    return np.stack(poses)


def _size(pose_format: str) -> int:
    return {name: size for size, name in POSE_FORMATS.items()}[pose_format]
