"""Figure-3-style match pictures: a bird's-eye view of a registration pair, the source cloud aligned
onto the reference cloud, and each keypoint match drawn as a line, green when correct and red when
wrong. Rasterised with NumPy (no anti-aliasing, so every pixel has one of the colours below),
written with Open3D like `dfgat.viz.birdseye`."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dfgat.files.atomic import names_file_on_error
from dfgat.geometry.se3 import apply

BACKGROUND_COLOUR = np.array([255, 255, 255], dtype=np.uint8)
REF_COLOUR = np.array([120, 170, 220], dtype=np.uint8)  # light blue
SRC_COLOUR = np.array([245, 180, 110], dtype=np.uint8)  # light orange
REF_KEYPOINT_COLOUR = np.array([30, 80, 160], dtype=np.uint8)  # dark blue
SRC_KEYPOINT_COLOUR = np.array([200, 100, 20], dtype=np.uint8)  # dark orange
CORRECT_COLOUR = np.array([30, 170, 50], dtype=np.uint8)  # green
WRONG_COLOUR = np.array([220, 30, 30], dtype=np.uint8)  # red
UNKNOWN_COLOUR = np.array([128, 128, 128], dtype=np.uint8)  # grey: correctness not given

# half-widths in pixels: clouds 1 px, keypoint markers 5 x 5, match lines 3 px wide
_CLOUD_HALF, _KEYPOINT_HALF, _LINE_HALF = 0, 2, 1
_MARGIN = 0.05  # of the fitted extent, when extent is None


def match_correctness(
    src_kp: np.ndarray,
    ref_kp: np.ndarray,
    matches: np.ndarray,
    transform_gt: np.ndarray,
    radius: float,
) -> np.ndarray:
    """Whether each match holds under the ground-truth pose.

    src_kp: (M, 3), ref_kp: (N, 3), matches: (P, 2) int (source index, reference index),
    transform_gt: (4, 4) mapping the source into the reference frame, radius: metres
    -> (P,) bool: the aligned source keypoint lies strictly within `radius` of its reference keypoint.
    """
    matches = np.asarray(matches, dtype=np.int64).reshape(-1, 2)
    aligned = apply(
        np.asarray(transform_gt, dtype=np.float64), np.asarray(src_kp, dtype=np.float64)[matches[:, 0]]
    )
    residuals = np.linalg.norm(aligned - np.asarray(ref_kp, dtype=np.float64)[matches[:, 1]], axis=1)
    return residuals < radius


def draw_matches(
    src_xyz: np.ndarray,
    ref_xyz: np.ndarray,
    transform: np.ndarray,
    src_keypoints: np.ndarray,
    ref_keypoints: np.ndarray,
    matches: np.ndarray,
    correct: np.ndarray | None = None,
    extent: float | None = None,
    path: str | Path | None = None,
    *,
    size: int = 800,
) -> np.ndarray:
    """Bird's-eye picture of a pair and its matches, in the reference frame (x to the right, y up).

    src_xyz: (S, 3) source cloud, ref_xyz: (R, 3) reference cloud, transform: (4, 4) mapping the
    source into the reference frame (the estimated or the ground-truth pose), src_keypoints: (M, 3),
    ref_keypoints: (N, 3), matches: (P, 2) int (index into src_keypoints, index into ref_keypoints),
    correct: (P,) bool or None (then every match is grey).
    extent: half-width in metres of the square shown, centred on the reference sensor (the origin);
    None fits the square to everything drawn. path: where to write the picture as PNG (optional).
    -> (size, size, 3) uint8 RGB: reference cloud light blue, aligned source cloud light orange,
    keypoints dark blue / dark orange, each match a line from the aligned source keypoint to its
    reference keypoint, with that source keypoint in the line's colour: green when correct, red when
    wrong (drawn last, so errors stay visible), grey when `correct` is None.
    """
    transform = np.asarray(transform, dtype=np.float64)
    matches = np.asarray(matches, dtype=np.int64).reshape(-1, 2)
    if correct is not None:
        correct = np.asarray(correct, dtype=bool).reshape(-1)
        if len(correct) != len(matches):
            raise ValueError(f"correct has {len(correct)} entries for {len(matches)} matches")
    src_aligned = apply(transform, np.asarray(src_xyz, dtype=np.float64).reshape(-1, 3))[:, :2]
    ref_cloud = np.asarray(ref_xyz, dtype=np.float64).reshape(-1, 3)[:, :2]
    src_kp = apply(transform, np.asarray(src_keypoints, dtype=np.float64).reshape(-1, 3))[:, :2]
    ref_kp = np.asarray(ref_keypoints, dtype=np.float64).reshape(-1, 3)[:, :2]

    everything = np.concatenate([ref_cloud, src_aligned, src_kp, ref_kp])
    if extent is not None:
        centre, half = np.zeros(2), float(extent)
    elif len(everything):
        low, high = everything.min(axis=0), everything.max(axis=0)
        centre, half = (low + high) / 2, max(float((high - low).max()) / 2, 1.0) * (1 + _MARGIN)
    else:
        centre, half = np.zeros(2), 1.0
    metres_per_pixel = 2 * half / size

    def to_pixels(xy: np.ndarray) -> np.ndarray:
        """(Q, 2) metres -> (Q, 2) float (row, column); y up, so rows grow towards -y."""
        columns = (xy[:, 0] - centre[0] + half) / metres_per_pixel
        rows = (centre[1] + half - xy[:, 1]) / metres_per_pixel
        return np.stack([rows, columns], axis=1)

    image = np.empty((size, size, 3), dtype=np.uint8)
    image[:] = BACKGROUND_COLOUR
    _paint(image, to_pixels(ref_cloud), REF_COLOUR, _CLOUD_HALF)
    _paint(image, to_pixels(src_aligned), SRC_COLOUR, _CLOUD_HALF)
    _paint(image, to_pixels(ref_kp), REF_KEYPOINT_COLOUR, _KEYPOINT_HALF)
    _paint(image, to_pixels(src_kp), SRC_KEYPOINT_COLOUR, _KEYPOINT_HALF)
    starts, ends = to_pixels(src_kp[matches[:, 0]]), to_pixels(ref_kp[matches[:, 1]])
    if correct is None:
        groups = [(np.ones(len(matches), dtype=bool), UNKNOWN_COLOUR)]
    else:
        groups = [(correct, CORRECT_COLOUR), (~correct, WRONG_COLOUR)]
    for selected, colour in groups:
        # a correct match joins two points that nearly coincide once aligned: its source keypoint
        # takes the match's colour too, so it stays visible
        _draw_segments(image, starts[selected], ends[selected], colour)
        _paint(image, starts[selected], colour, _KEYPOINT_HALF)
    if path is not None:
        write_png(path, image)
    return image


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """image: (H, W, 3) uint8 -> a PNG at `path` (parent folders created), whole or not at all: written
    to a temporary beside it, synced and renamed onto it (a full disk keeps an earlier picture).
    Returns the path."""
    import open3d as o3d

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.stem}.tmp.png")  # Open3D picks the format by the extension
    try:
        with names_file_on_error(path):
            written = o3d.io.write_image(
                filename=str(temporary), image=o3d.geometry.Image(np.ascontiguousarray(image))
            )
            if not written:
                raise OSError(f"could not write {path}")
            with open(temporary, "rb") as handle:
                os.fsync(handle.fileno())
            os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
    return path


def _paint(image: np.ndarray, pixels: np.ndarray, colour: np.ndarray, half: int) -> None:
    """pixels: (Q, 2) float (row, column) -> squares of side 2 * half + 1 painted in `colour`;
    squares off the picture are dropped, not pushed onto its border."""
    height, width = image.shape[:2]
    centres = np.round(pixels).astype(np.int64)
    for row_shift in range(-half, half + 1):
        for column_shift in range(-half, half + 1):
            rows, columns = centres[:, 0] + row_shift, centres[:, 1] + column_shift
            inside = (rows >= 0) & (rows < height) & (columns >= 0) & (columns < width)
            image[rows[inside], columns[inside]] = colour


def _draw_segments(image: np.ndarray, starts: np.ndarray, ends: np.ndarray, colour: np.ndarray) -> None:
    """starts, ends: (P, 2) float (row, column) -> P lines 2 * _LINE_HALF + 1 pixels wide, sampled
    at least twice per pixel of the longest one."""
    if len(starts) == 0:
        return
    longest = float(np.abs(ends - starts).max())
    steps = np.linspace(0.0, 1.0, int(np.ceil(2 * longest)) + 2)
    samples = starts[:, None, :] + (ends - starts)[:, None, :] * steps[None, :, None]  # (P, T, 2)
    _paint(image, samples.reshape(-1, 2), colour, _LINE_HALF)
