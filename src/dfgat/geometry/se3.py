"""Rigid transforms as 4x4 NumPy matrices (their errors against a ground truth: `dfgat.metrics.registration`)."""

from __future__ import annotations

import numpy as np


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """rotation: (3, 3), translation: (3,) -> (4, 4) float64."""
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = translation
    return transform


def invert(transform: np.ndarray) -> np.ndarray:
    """(4, 4) rigid transform -> its inverse, using R^T rather than a general matrix inverse."""
    rotation = transform[:3, :3]
    inverse = np.eye(4)
    inverse[:3, :3] = rotation.T
    inverse[:3, 3] = -rotation.T @ transform[:3, 3]
    return inverse


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """transform: (4, 4), points: (N, 3) -> (N, 3), in the dtype of `points`."""
    rotation = transform[:3, :3].astype(points.dtype)
    translation = transform[:3, 3].astype(points.dtype)
    return points @ rotation.T + translation


def rotation_about_axes(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Angles in radians -> (3, 3) R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """(3, 3) -> the angle of the rotation, arccos(clip((trace R - 1) / 2, -1, 1)), in degrees: the
    one formula behind RRE (`dfgat.metrics.registration`) and ICP's pose corrections (pair lists)."""
    cos_angle = (np.trace(rotation) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos_angle, -1.0, 1.0))))


def pose_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """How far two poses are apart: (4, 4), (4, 4) -> (metres, degrees) of inv(a) b, the translation's
    length and the rotation's angle (an ICP correction, an edge against the chain, a check's step)."""
    delta = invert(a) @ b
    return float(np.linalg.norm(delta[:3, 3])), rotation_angle_deg(delta[:3, :3])


def rotation_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> unit quaternion (qx, qy, qz, qw) with qw >= 0 (Shepperd's method: the
    largest of the four squared components is taken from the trace, so no division by a small one)."""
    r = np.asarray(rotation, dtype=np.float64)
    trace = np.trace(r)
    squares = np.array([1 + 2 * r[0, 0] - trace, 1 + 2 * r[1, 1] - trace, 1 + 2 * r[2, 2] - trace, 1 + trace])
    largest = int(np.argmax(squares))
    q = np.empty(4)  # x, y, z, w
    q[largest] = 0.5 * np.sqrt(max(squares[largest], 0.0))
    scale = 0.25 / q[largest]
    if largest == 3:
        q[0], q[1], q[2] = (
            (r[2, 1] - r[1, 2]) * scale,
            (r[0, 2] - r[2, 0]) * scale,
            (r[1, 0] - r[0, 1]) * scale,
        )
    elif largest == 0:
        q[3], q[1], q[2] = (
            (r[2, 1] - r[1, 2]) * scale,
            (r[0, 1] + r[1, 0]) * scale,
            (r[0, 2] + r[2, 0]) * scale,
        )
    elif largest == 1:
        q[3], q[0], q[2] = (
            (r[0, 2] - r[2, 0]) * scale,
            (r[0, 1] + r[1, 0]) * scale,
            (r[1, 2] + r[2, 1]) * scale,
        )
    else:
        q[3], q[0], q[1] = (
            (r[1, 0] - r[0, 1]) * scale,
            (r[0, 2] + r[2, 0]) * scale,
            (r[1, 2] + r[2, 1]) * scale,
        )
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q
