"""Augmentations of a registration pair that keep its ground-truth transform consistent."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dfgat.geometry.se3 import apply, invert, make_transform, rotation_about_axes


@dataclass(frozen=True)
class PairAugmentation:
    """Rotations about each scan's own sensor origin, plus point jitter.

    The yaw covers the full circle by default because a loop closure can revisit a place from the
    opposite direction; roll and pitch stay small, as they do on a vehicle.
    """

    yaw_range_deg: float = 180.0
    roll_pitch_range_deg: float = 2.0
    jitter_std: float = 0.01
    jitter_clip: float = 0.05
    rotate_src: bool = True
    rotate_ref: bool = True

    def random_rotation(self, rng: np.random.Generator) -> np.ndarray:
        """-> (4, 4) a random rotation about the origin."""
        yaw = np.radians(rng.uniform(-self.yaw_range_deg, self.yaw_range_deg))
        roll, pitch = np.radians(rng.uniform(-self.roll_pitch_range_deg, self.roll_pitch_range_deg, size=2))
        return make_transform(rotation_about_axes(roll, pitch, yaw), np.zeros(3))

    def jitter(self, xyz: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if self.jitter_std <= 0:
            return xyz
        noise = np.clip(rng.normal(0.0, self.jitter_std, size=xyz.shape), -self.jitter_clip, self.jitter_clip)
        return (xyz + noise).astype(xyz.dtype)

    def __call__(
        self, src_xyz: np.ndarray, ref_xyz: np.ndarray, transform: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """src_xyz: (N, 3), ref_xyz: (M, 3), transform: (4, 4) src -> ref -> the same, augmented.

        With src' = A src and ref' = B ref the ground truth becomes T' = B T inv(A).
        """
        src_rotation = self.random_rotation(rng) if self.rotate_src else np.eye(4)
        ref_rotation = self.random_rotation(rng) if self.rotate_ref else np.eye(4)
        src_xyz = self.jitter(apply(src_rotation, src_xyz), rng)
        ref_xyz = self.jitter(apply(ref_rotation, ref_xyz), rng)
        return src_xyz, ref_xyz, ref_rotation @ transform @ invert(src_rotation)
