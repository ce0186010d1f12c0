"""Augmentations of a registration pair that keep its ground-truth transform consistent."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dfgat.geometry.se3 import apply, invert, make_transform, rotation_about_axes


@dataclass(frozen=True)
class PairAugmentation:
    """Rotations about each scan's own sensor origin, point jitter, and for learning from a short
    drive, point dropout and range cuts.

    The yaw covers the full circle by default because a loop closure can revisit a place from the
    opposite direction; roll and pitch stay small, as they do on a vehicle. `dropout` [low, high]
    removes a share drawn in that range of each scan's points (sparser or partly blocked scans);
    `range_cut_quantile` [low, high] keeps each scan's points up to the range quantile drawn in that
    range (a shorter-ranged sensor, a scan cut by a wall), scale-free so one setting serves a hall and
    a street. Both are off by default and draw nothing then, so the random streams of runs made
    without them repeat exactly.
    """

    yaw_range_deg: float = 180.0
    roll_pitch_range_deg: float = 2.0
    jitter_std: float = 0.01
    jitter_clip: float = 0.05
    rotate_src: bool = True
    rotate_ref: bool = True
    dropout: tuple[float, float] = (0.0, 0.0)
    range_cut_quantile: tuple[float, float] = (1.0, 1.0)
    min_points: int = 64  # neither thins a scan below this many points

    def __post_init__(self) -> None:
        # configs hand over lists: tuples keep the frozen settings hashable
        object.__setattr__(self, "dropout", tuple(float(v) for v in self.dropout))
        object.__setattr__(self, "range_cut_quantile", tuple(float(v) for v in self.range_cut_quantile))
        low, high = self.dropout
        if not 0.0 <= low <= high < 1.0:
            raise ValueError(
                f"augmentation dropout {list(self.dropout)}: expected [low, high] with 0 <= low <= high < 1"
            )
        low, high = self.range_cut_quantile
        if not 0.0 < low <= high <= 1.0:
            raise ValueError(
                f"augmentation range_cut_quantile {list(self.range_cut_quantile)}: expected [low, high] "
                "with 0 < low <= high <= 1"
            )

    def thin(self, xyz: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(N, 3) -> (N', 3): the scan after its range cut and its dropout (each drawn from `rng`)."""
        if self.range_cut_quantile != (1.0, 1.0):
            ranges = np.linalg.norm(xyz, axis=1)
            limit = np.quantile(ranges, rng.uniform(*self.range_cut_quantile))
            kept = ranges <= limit
            if kept.sum() >= self.min_points:
                xyz = xyz[kept]
        if self.dropout != (0.0, 0.0):
            kept = rng.random(len(xyz)) >= rng.uniform(*self.dropout)
            if kept.sum() >= self.min_points:
                xyz = xyz[kept]
        return xyz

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
        # after the rotations, which are about the sensor: ranges are unchanged by them
        src_xyz, ref_xyz = self.thin(src_xyz, rng), self.thin(ref_xyz, rng)
        return src_xyz, ref_xyz, ref_rotation @ transform @ invert(src_rotation)
