"""The scan pictures of dfgat.viz.sensor_view: points land where their angles and positions say."""

from __future__ import annotations

import numpy as np

from dfgat.viz.sensor_view import BACKGROUND, sensor_eye_image, side_by_side, top_down_image


def _painted(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) -> (K, 2) rows and columns that are not background."""
    return np.argwhere(np.any(image != BACKGROUND, axis=2))


def test_sensor_eye_view_places_points_by_azimuth_and_elevation():
    # straight ahead, 20.2 degrees to the left, 10.2 degrees up; one behind the sensor is left out
    left, up = np.radians(20.2), np.radians(10.2)
    points = np.array(
        [
            [5.0, 0.0, 0.0],
            [5 * np.cos(left), 5 * np.sin(left), 0.0],
            [5 * np.cos(up), 0.0, 5 * np.sin(up)],
            [-5.0, 0, 0],
        ]
    )
    image = sensor_eye_image(points, 60.0, 40.0, max_range_m=10.0, pixels_per_degree=2.0)
    assert image.shape == (81, 121, 3)
    painted = {tuple(pixel) for pixel in _painted(image)}
    assert painted == {(40, 60), (40, 19), (19, 60)}  # centre, left of it (19.6), above it


def test_nearest_point_of_a_pixel_stays_on_top():
    near, far = np.array([[1.0, 0.0, 0.0]]), np.array([[9.0, 0.0, 0.0]])
    both = sensor_eye_image(np.concatenate([near, far]), 10.0, 10.0, max_range_m=10.0)
    assert np.array_equal(both, sensor_eye_image(near, 10.0, 10.0, max_range_m=10.0))


def test_top_down_view_leaves_out_what_is_above_and_behind():
    points = np.array([[2.0, 1.0, 0.0], [2.0, -1.0, 5.0], [-1.0, 0.0, 0.0]])
    image = top_down_image(points, (4.0, 4.0), low_m=0.0, high_m=2.0, metres_per_pixel=0.5)
    marks = _painted(image)
    # the point 2 m ahead and 1 m to the left, then the sensor's mark at the bottom middle
    assert [4, 2] in marks.tolist() and not any(row == 4 and column == 6 for row, column in marks)
    assert side_by_side([image, image[:3]], gap=2).shape == (image.shape[0], 2 * image.shape[1] + 2, 3)
