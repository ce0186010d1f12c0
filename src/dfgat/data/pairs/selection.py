"""Choosing partners: by a distance rule along the drive, or by the overlap the poses predict."""

from __future__ import annotations

import logging
from collections.abc import Mapping

import numpy as np

from dfgat.data.kitti import KittiSequence
from dfgat.data.pairs.protocol import PairProtocol
from dfgat.geometry.se3 import apply

log = logging.getLogger(__name__)


def select_frame_pairs(
    positions: np.ndarray, protocol: PairProtocol, sequence: int, frames: tuple[int, int] | None = None
) -> list[tuple[int, int, float]]:
    """positions: (F, 3) LiDAR centres -> [(ref_frame, src_frame, distance)] under the protocol's rule,
    both frames within `frames` = [first, stop) (default: all).

    last_within: the last frame before the first one more than min_distance away within the next
    `lookahead` frames ("about 10 m", FCGF / D3Feat). first_beyond: the first frame at least
    min_distance (and at most max_distance) away. random_within: one random frame whose distance lies
    in [min_distance, max_distance], and one more per `extra_bands` entry (a frame drawn twice counts once).
    The `overlap` rule needs the scans too: `select_overlap_pairs`.
    """
    if protocol.partner == "overlap":
        raise ValueError(
            f"protocol {protocol.name!r}: partner 'overlap' chooses from the scans as well as the poses "
            "(select_overlap_pairs)"
        )
    rng = np.random.default_rng([protocol.seed, sequence])
    excluded = {(s, i, j) for s, i, j in protocol.exclude}
    upper = np.inf if protocol.max_distance is None else protocol.max_distance
    bands = [(protocol.min_distance, upper), *protocol.extra_bands]
    frame, stop = frames if frames is not None else (0, len(positions))
    pairs: list[tuple[int, int, float]] = []
    while frame < stop:
        window = np.arange(frame + 1, min(frame + 1 + protocol.lookahead, stop))
        distances = np.linalg.norm(positions[window] - positions[frame], axis=1)
        partners: list[int] = []
        if protocol.partner == "last_within":
            beyond = np.flatnonzero(distances > protocol.min_distance)
            if len(beyond) and beyond[0] > 0:
                partners.append(int(window[beyond[0] - 1]))
        else:
            for low, high in bands:
                candidates = np.flatnonzero((distances >= low) & (distances <= high))
                if len(candidates):
                    pick = candidates[0] if protocol.partner == "first_beyond" else rng.choice(candidates)
                    if int(window[pick]) not in partners:  # two bands may draw the same frame
                        partners.append(int(window[pick]))
        partners = [p for p in partners if (sequence, frame, p) not in excluded]
        for partner in partners:
            distance = float(np.linalg.norm(positions[partner] - positions[frame]))
            pairs.append((frame, partner, distance))
        if partners and protocol.hop:
            frame = partners[0] + 1
        else:
            frame += protocol.frame_stride
    return pairs


def world_voxel_keys(xyz: np.ndarray, lidar_pose: np.ndarray, voxel_size: float) -> np.ndarray:
    """xyz: (N, 3) in the LiDAR frame, lidar_pose: (4, 4) LiDAR -> world -> the sorted unique keys
    (V,) int64 of the world-frame voxels of `voxel_size` m the scan's points fall in."""
    cells = np.floor(apply(lidar_pose, xyz) / voxel_size).astype(np.int64)
    # 21 bits a coordinate: +-1e6 voxels, far more than a drive spans
    cells = (cells + (1 << 20)) & ((1 << 21) - 1)
    return np.unique((cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2])


def shared_voxel_share(keys_a: np.ndarray, keys_b: np.ndarray) -> float:
    """The share of voxels two scans have in common, of the larger one's: (A,), (B,) sorted unique
    keys -> |A and B| / max(|A|, |B|) in [0, 1]; both scans see at least that share of each other."""
    if len(keys_a) == 0 or len(keys_b) == 0:
        return 0.0
    common = len(np.intersect1d(keys_a, keys_b, assume_unique=True))
    return common / max(len(keys_a), len(keys_b))


def overlap_distance_band(
    protocol: PairProtocol, scans: Mapping[int, np.ndarray], frames: tuple[int, int]
) -> tuple[float, float]:
    """[low, high] metres between partners: the protocol's min/max distance, or with
    distance_band_of_median_range that many times the drive's median point range (the median of
    each scan's median range, over at most 50 scans of `frames` evenly spaced; `scans`: frame ->
    (N, 3) in the LiDAR frame), so an indoor drive (ranges of 2-5 m) and a street drive (10-30 m)
    each get a band of their own scale."""
    if protocol.distance_band_of_median_range is None:
        upper = np.inf if protocol.max_distance is None else protocol.max_distance
        return protocol.min_distance, upper
    first, stop = frames
    sample = np.unique(np.linspace(first, stop - 1, num=min(50, stop - first)).round().astype(int))
    scale = float(np.median([np.median(np.linalg.norm(scans[int(f)], axis=1)) for f in sample]))
    low, high = protocol.distance_band_of_median_range
    return low * scale, high * scale


def select_overlap_pairs(
    sequence: KittiSequence, protocol: PairProtocol, sequence_id: int, frames: tuple[int, int]
) -> list[tuple[int, int, float]]:
    """Partners by predicted overlap -> [(ref_frame, src_frame, distance)], both frames in `frames`.

    Every `frame_stride`-th frame i is paired with up to `partners_per_frame` later frames j (within
    `lookahead`) whose scans, placed in the world by the poses, share a voxel share in
    [min_predicted_overlap, max_predicted_overlap] (`shared_voxel_share`) and whose distance lies in
    the band (`overlap_distance_band`). The candidates are sorted by distance and cut into
    `partners_per_frame` equal runs, one seeded random partner from each: near and far partners both,
    where a distance rule would have missed every partner of an indoor drive or turned a narrow-field
    sensor's partners out of its view.
    """
    first, stop = frames
    if stop - first < 2:
        return []
    rng = np.random.default_rng([protocol.seed, sequence_id])
    excluded = {(s, i, j) for s, i, j in protocol.exclude}
    # every scan read once: for the drive's scale and for its voxels
    scans = {frame: sequence.read_scan(frame).xyz for frame in range(first, stop)}
    low, high = overlap_distance_band(protocol, scans, frames)
    poses = sequence.lidar_poses
    positions = poses[:, :3, 3]
    keys = {
        frame: world_voxel_keys(xyz, poses[frame], protocol.predicted_overlap_voxel_size)
        for frame, xyz in scans.items()
    }
    pairs: list[tuple[int, int, float]] = []
    for frame in range(first, stop, protocol.frame_stride):
        window = np.arange(frame + 1, min(frame + 1 + protocol.lookahead, stop))
        distances = np.linalg.norm(positions[window] - positions[frame], axis=1)
        distance_to = {int(j): float(d) for j, d in zip(window, distances)}
        candidates = [
            j
            for j, d in distance_to.items()
            if low <= d <= high
            if protocol.min_predicted_overlap
            <= shared_voxel_share(keys[frame], keys[j])
            <= protocol.max_predicted_overlap
            and (sequence_id, frame, j) not in excluded
        ]
        if not candidates:
            continue
        candidates.sort(key=lambda j: (distance_to[j], j))
        runs = np.array_split(np.asarray(candidates), min(protocol.partners_per_frame, len(candidates)))
        for run in runs:
            partner = int(rng.choice(run))
            pairs.append((frame, partner, distance_to[partner]))
    return pairs
