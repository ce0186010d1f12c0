"""Pictures of one scan as its sensor lays it: the sensor's-eye view (azimuth across, elevation up,
coloured by range), which shows a scan pattern (rings, a rosette's petals, a grid) at a glance, and a
top-down view coloured by height. Rasterised with NumPy; `write_png` writes them."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dfgat.viz.birdseye import height_colours

BACKGROUND = np.array([12, 12, 16], dtype=np.uint8)


def _paint(image: np.ndarray, rows: np.ndarray, columns: np.ndarray, colours: np.ndarray, dot: int) -> None:
    """Squares of `dot` x `dot` pixels at (rows, columns) (N,), clipped to the image, in array order
    (a later point covers an earlier one)."""
    height, width = image.shape[:2]
    for row_shift in range(dot):
        for column_shift in range(dot):
            image[np.clip(rows + row_shift, 0, height - 1), np.clip(columns + column_shift, 0, width - 1)] = (
                colours
            )


def sensor_eye_image(
    points: np.ndarray,
    horizontal_fov_deg: float,
    vertical_fov_deg: float,
    max_range_m: float,
    pixels_per_degree: float = 4.0,
    dot: int = 1,
) -> np.ndarray:
    """points (N, 3+) in the sensor frame (x forward, y left, z up) -> (H, W, 3) uint8: each point at its
    azimuth (left on the left) and elevation (up on top) over the forward field of view, coloured by
    range from near (dark blue) to `max_range_m` (red); the nearest point of a pixel stays on top."""
    width = int(np.ceil(horizontal_fov_deg * pixels_per_degree)) + dot
    height = int(np.ceil(vertical_fov_deg * pixels_per_degree)) + dot
    xyz = np.asarray(points, dtype=np.float64)[:, :3]
    distance = np.linalg.norm(xyz, axis=1)
    azimuth = np.degrees(np.arctan2(xyz[:, 1], xyz[:, 0]))
    elevation = np.degrees(np.arcsin(np.clip(xyz[:, 2] / np.maximum(distance, 1e-9), -1.0, 1.0)))
    inside = (np.abs(azimuth) <= 0.5 * horizontal_fov_deg) & (np.abs(elevation) <= 0.5 * vertical_fov_deg)
    order = np.argsort(-distance[inside])  # far first, so near points are painted last
    columns = ((0.5 * horizontal_fov_deg - azimuth[inside][order]) * pixels_per_degree).astype(int)
    rows = ((0.5 * vertical_fov_deg - elevation[inside][order]) * pixels_per_degree).astype(int)
    image = np.tile(BACKGROUND, (height, width, 1))
    _paint(image, rows, columns, height_colours(distance[inside][order], 0.0, max_range_m), dot)
    return image


def top_down_image(
    points: np.ndarray,
    extent_m: Sequence[float],
    low_m: float,
    high_m: float,
    metres_per_pixel: float = 0.05,
) -> np.ndarray:
    """points (N, 3+) in the sensor frame -> (H, W, 3) uint8 seen from above, forward (x) up, over
    x in [0, extent_m[0]] and y in [-extent_m[1] / 2, extent_m[1] / 2], coloured by height from `low_m`
    to `high_m`; the highest point of a pixel stays on top, points above `high_m` are left out (a ceiling
    would hide the room). The sensor is the white mark at the bottom."""
    length, breadth = (float(value) for value in extent_m)
    height = int(np.ceil(length / metres_per_pixel)) + 1
    width = int(np.ceil(breadth / metres_per_pixel)) + 1
    xyz = np.asarray(points, dtype=np.float64)[:, :3]
    inside = (xyz[:, 0] >= 0.0) & (xyz[:, 0] <= length) & (np.abs(xyz[:, 1]) <= 0.5 * breadth)
    inside &= xyz[:, 2] <= high_m
    chosen = xyz[inside][np.argsort(xyz[inside, 2])]
    rows = ((length - chosen[:, 0]) / metres_per_pixel).astype(int)
    columns = ((0.5 * breadth - chosen[:, 1]) / metres_per_pixel).astype(int)
    image = np.tile(BACKGROUND, (height, width, 1))
    _paint(image, rows, columns, height_colours(chosen[:, 2], low_m, high_m), 1)
    image[height - 4 :, width // 2 - 3 : width // 2 + 4] = 255
    return image


def side_by_side(images: Sequence[np.ndarray], gap: int = 6) -> np.ndarray:
    """(H_i, W_i, 3) uint8 images -> one (max H, sum W + gaps, 3) image, each panel at the top."""
    height = max(image.shape[0] for image in images)
    width = sum(image.shape[1] for image in images) + gap * (len(images) - 1)
    canvas = np.full((height, width, 3), 255, dtype=np.uint8)
    column = 0
    for image in images:
        canvas[: image.shape[0], column : column + image.shape[1]] = image
        canvas[image.shape[0] :, column : column + image.shape[1]] = BACKGROUND
        column += image.shape[1] + gap
    return canvas
