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
