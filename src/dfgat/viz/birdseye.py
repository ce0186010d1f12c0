"""Bird's-eye PNG of a sequence in the KITTI layout: a few scans placed with the poses, coloured by
height, and the trajectory drawn on top. Rasterised with NumPy, written with Open3D."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from dfgat.data.kitti import KittiOdometry
from dfgat.geometry.se3 import apply, invert
from dfgat.viz.matches import write_png

# Colour stops from low to high (dark blue, cyan, green, yellow, red), a turbo-like ramp.
_RAMP = np.array(
    [[0.19, 0.07, 0.23], [0.12, 0.62, 0.93], [0.36, 0.94, 0.40], [0.96, 0.80, 0.19], [0.76, 0.10, 0.01]]
)
TRAJECTORY_COLOUR = np.array([255, 255, 255], dtype=np.uint8)
START_COLOUR = np.array([255, 0, 255], dtype=np.uint8)
LINK_COLOUR = np.array([255, 200, 0], dtype=np.uint8)  # a loop closure: the two scans it joins


def height_colours(heights: np.ndarray, low: float, high: float) -> np.ndarray:
    """heights: (N,) -> uint8 RGB (N, 3) along the ramp, clipped to [low, high]."""
    position = np.clip((heights - low) / max(high - low, 1e-6), 0.0, 1.0) * (len(_RAMP) - 1)
    stops = np.arange(len(_RAMP))
    channels = [np.interp(position, stops, _RAMP[:, channel]) for channel in range(3)]
    return (255.0 * np.stack(channels, axis=1)).astype(np.uint8)


def render_birds_eye(
    root: Path,
    sequence: int,
    png_path: Path,
    scans: int = 6,
    metres_per_pixel: float = 0.2,
    max_range_m: float = 60.0,
    links: list[tuple[int, int]] | None = None,
) -> Path:
    """Accumulate `scans` evenly spaced scans of `sequence` in the frame of its first LiDAR pose
    (inv(W_0) W_i), colour by height above the road, draw the trajectory and, for each (i, j) of
    `links` (a drive's loop closures), a line from scan i's position to scan j's; write `png_path`.
    Returns the path."""
    png_path = Path(png_path)
    drive = KittiOdometry(root)[sequence]
    lidar_poses = invert(drive.lidar_poses[0]) @ drive.lidar_poses
    frames = np.unique(np.linspace(0, len(lidar_poses) - 1, min(scans, len(lidar_poses))).astype(int))
    clouds = []
    for frame in frames:
        points = drive.read_scan(int(frame)).xyz
        near = np.linalg.norm(points[:, :2], axis=1) < max_range_m
        clouds.append(apply(lidar_poses[frame], points[near].astype(np.float64)))
    cloud = np.concatenate(clouds)
    track = lidar_poses[:, :2, 3]

    low_corner = np.minimum(cloud[:, :2].min(axis=0), track.min(axis=0)) - 2.0
    high_corner = np.maximum(cloud[:, :2].max(axis=0), track.max(axis=0)) + 2.0
    width, height = np.ceil((high_corner - low_corner) / metres_per_pixel).astype(int) + 1

    def to_pixels(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """North up: image rows grow southward."""
        columns = ((xy[:, 0] - low_corner[0]) / metres_per_pixel).astype(int)
        rows = ((high_corner[1] - xy[:, 1]) / metres_per_pixel).astype(int)
        return np.clip(rows, 0, height - 1), np.clip(columns, 0, width - 1)

    # Height above the road near each point (the terrain rolls): relative to the closest sensor position.
    _, closest = cKDTree(track).query(cloud[:, :2])
    relative_height = cloud[:, 2] - lidar_poses[closest, 2, 3]
    image = np.zeros((height, width, 3), dtype=np.uint8)
    order = np.argsort(relative_height)  # the highest point of each pixel is painted last and stays
    rows, columns = to_pixels(cloud[order, :2])
    ground = np.percentile(relative_height, 5.0)
    image[rows, columns] = height_colours(relative_height[order], ground - 0.2, ground + 4.5)

    # The trajectory as a 3-pixel-wide line through densely sampled positions.
    steps = np.linspace(0.0, 1.0, 20)[:, None, None]
    samples = (
        (track[:-1][None] * (1.0 - steps) + track[1:][None] * steps).reshape(-1, 2)
        if len(track) > 1
        else track
    )
    rows, columns = to_pixels(samples)
    for row_shift in (-1, 0, 1):
        for column_shift in (-1, 0, 1):
            image[np.clip(rows + row_shift, 0, height - 1), np.clip(columns + column_shift, 0, width - 1)] = (
                TRAJECTORY_COLOUR
            )
    for i, j in links or []:
        along = np.linspace(0.0, 1.0, 200)[:, None]
        rows, columns = to_pixels(track[i] * (1.0 - along) + track[j] * along)
        image[rows, columns] = LINK_COLOUR
    start_rows, start_columns = to_pixels(track[:1])
    image[
        max(start_rows[0] - 4, 0) : start_rows[0] + 5, max(start_columns[0] - 4, 0) : start_columns[0] + 5
    ] = START_COLOUR

    return write_png(png_path, image)
