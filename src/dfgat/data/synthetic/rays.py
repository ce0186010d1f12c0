"""Where a sensor's rays point in one frame: a spinning head's rings, a rosette's petals (which go
on from the frame's start time), a solid-state grid's cells, and the tilt of its mount. The sensor
models are dfgat.data.synthetic.sensors'."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from dfgat.data.synthetic.sensors import SensorModel


def mount_rotation(sensor: SensorModel) -> np.ndarray:
    """(4, 4): the head's tilt on its mount, right-multiplied onto an untilted sensor pose."""
    roll, pitch = np.radians(sensor.mount_roll_deg), np.radians(sensor.mount_pitch_deg)
    rx = np.array([[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll), np.cos(roll)]])
    ry = np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
    rotation = np.eye(4)
    rotation[:3, :3] = ry @ rx
    return rotation


def _unit_vectors(azimuth: np.ndarray, elevation: np.ndarray) -> np.ndarray:
    """Angles in radians, any equal shapes (...) -> unit vectors (..., 3), x forward, y left, z up."""
    cos_elevation = np.cos(elevation)
    return np.stack(
        [np.cos(azimuth) * cos_elevation, np.sin(azimuth) * cos_elevation, np.sin(elevation)], axis=-1
    )


def rosette_offsets(sensor: SensorModel, start_s: float) -> np.ndarray:
    """Where a rosette's beam points, in firing order from time `start_s`: -> (C, 2) offsets in the unit
    disk, [horizontal (left), vertical (up)], C = sensor.num_columns.

    Two prisms turning in opposite senses deflect the beam by a e^{i w1 t} + a e^{-i w2 t}: the sum is a
    line through the centre that swings at (w1 + w2) / 2 while it turns at (w1 - w2) / 2, so the beam
    draws petals through the middle (denser there, as Livox scans are), and with rates of no simple
    ratio a petal never falls on an earlier one: the coverage keeps growing with integration time.
    """
    times = start_s + np.arange(sensor.num_columns) / sensor.points_per_second
    first, second = 2.0 * np.pi * np.asarray(sensor.prism_rates_hz)
    horizontal = 0.5 * (np.cos(first * times) + np.cos(second * times))
    vertical = 0.5 * (np.sin(first * times) - np.sin(second * times))
    return np.stack([horizontal, vertical], axis=1)


def ray_directions(sensor: SensorModel, start_s: float = 0.0) -> np.ndarray:
    """Unit ray directions in the sensor frame (x forward, y left, z up) -> (C, L, 3) float64, read-only,
    the C columns in firing order (column c fires at fraction c / C of the frame), L rays each.

    spinning: the head spins clockwise seen from above (as Velodynes do), starting at the rear; a column
    is an azimuth, L its lasers top to bottom.
    grid: the columns of the array from the left edge to the right (the same sense), L rows top to
    bottom, each ray in the middle of its cell of the field of view.
    rosette: each point is a column of one ray, traced from time `start_s` (where the prisms stand when
    the frame begins); the other patterns repeat every frame and ignore it.
    """
    return _ray_directions(sensor, start_s if sensor.pattern == "rosette" else 0.0)


@lru_cache(maxsize=16)
def _ray_directions(sensor: SensorModel, start_s: float) -> np.ndarray:
    if sensor.pattern == "rosette":
        offsets = rosette_offsets(sensor, start_s)
        azimuth = np.radians(0.5 * sensor.horizontal_fov_deg) * offsets[:, 0]
        elevation = np.radians(0.5 * sensor.vertical_fov_deg) * offsets[:, 1]
        directions = _unit_vectors(azimuth, elevation)[:, None, :]
    else:
        if sensor.pattern == "grid":
            azimuth = np.radians(sensor.horizontal_fov_deg * (0.5 - _cell_middles(sensor.grid_columns)))
            elevation = np.radians(sensor.vertical_fov_deg * (0.5 - _cell_middles(sensor.grid_rows)))
        else:
            azimuth = np.pi - 2.0 * np.pi * np.arange(sensor.num_columns) / sensor.num_columns
            elevation = np.radians(np.asarray(sensor.elevations_deg))
        directions = _unit_vectors(*np.meshgrid(azimuth, elevation, indexing="ij"))
    directions.setflags(write=False)
    return directions


def _cell_middles(count: int) -> np.ndarray:
    """The middles of `count` equal cells of [0, 1] -> (count,)."""
    return (np.arange(count) + 0.5) / count
