"""Spinning LiDAR models: the laser elevation pattern, azimuth resolution, range limits and noise.

A preset is a plain config mapping (the same mapping `conf/sensor/<name>.yaml` holds), so a user's own
sensor is one more YAML file. Elevations may be listed per laser or given as evenly spaced blocks:

    blocks: [{top: 2.0, bottom: -8.33, count: 32}, {top: -8.87, bottom: -24.9, count: 32}]
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np


@dataclass(frozen=True)
class SensorModel:
    """One spinning LiDAR. Angles in degrees, distances in metres, probabilities in [0, 1]."""

    name: str
    elevations_deg: tuple[float, ...]  # one per laser, top to bottom
    azimuth_step_deg: float
    max_range: float
    min_range: float
    range_noise_std: float
    dropout: float  # probability that a return is lost
    mount_height: float = 1.73
    mount_roll_deg: float = 0.0  # the head tilted on its mount (about the vehicle's x, then y axis)
    mount_pitch_deg: float = 0.0

    @property
    def num_lasers(self) -> int:
        return len(self.elevations_deg)

    @property
    def num_columns(self) -> int:
        """Azimuth columns per turn; the step is rounded so that a whole number fits in 360 degrees."""
        return int(round(360.0 / self.azimuth_step_deg))


# Velodyne HDL-64E as KITTI mounts it. REFERENCE quotes both "0.08-0.09 degree azimuth step" and
# "1,800-2,000 returns per laser per turn at 10 Hz"; a real KITTI scan shows the latter (consecutive
# returns of a ring are about 0.18 degrees apart, about 124k points), so the step here is 0.176 degrees.
HDL64_CONFIG: dict[str, Any] = {
    "name": "hdl64",
    "blocks": [
        {"top": 2.0, "bottom": -8.33, "count": 32},  # upper block, about 1/3 degree apart
        {"top": -8.87, "bottom": -24.9, "count": 32},  # lower block, about 1/2 degree apart
    ],
    "azimuth_step_deg": 0.176,
    "max_range": 120.0,
    "min_range": 2.0,
    "range_noise_std": 0.02,
    "dropout": 0.02,
    "mount_height": 1.73,
}

HDL32_CONFIG: dict[str, Any] = {
    "name": "hdl32",
    "blocks": [{"top": 10.67, "bottom": -30.67, "count": 32}],  # 1.33 degrees apart
    "azimuth_step_deg": 0.16,
    "max_range": 100.0,
    "min_range": 1.0,
    "range_noise_std": 0.02,
    "dropout": 0.02,
    "mount_height": 1.73,
}

VLP16_CONFIG: dict[str, Any] = {
    "name": "vlp16",
    "blocks": [{"top": 15.0, "bottom": -15.0, "count": 16}],  # 2 degrees apart
    "azimuth_step_deg": 0.2,
    "max_range": 100.0,
    "min_range": 0.9,
    "range_noise_std": 0.03,
    "dropout": 0.02,
    "mount_height": 1.73,
}

OS1_64_CONFIG: dict[str, Any] = {
    "name": "os1_64",
    "blocks": [{"top": 22.5, "bottom": -22.5, "count": 64}],  # uniform, about 0.71 degrees apart
    "azimuth_step_deg": 0.3515625,  # the 1024 x 10 Hz mode
    "max_range": 120.0,
    "min_range": 0.8,
    "range_noise_std": 0.03,
    "dropout": 0.02,
    "mount_height": 1.73,
}

# Hesai Pandar128-class: 128 beams, finest spacing (about 0.125 degrees) between -6 and +2 degrees
# where distant cars and pedestrians are, sparser above and below.
PANDAR128_CONFIG: dict[str, Any] = {
    "name": "pandar128",
    "blocks": [
        {"top": 15.0, "bottom": 3.0, "count": 13},  # 1 degree apart
        {"top": 2.0, "bottom": -6.0, "count": 64},  # 0.127 degrees apart
        {"top": -6.37, "bottom": -25.0, "count": 51},  # 0.37 degrees apart
    ],
    "azimuth_step_deg": 0.2,
    "max_range": 200.0,
    "min_range": 0.5,
    "range_noise_std": 0.02,
    "dropout": 0.02,
    "mount_height": 1.73,
}

# Ouster OS0-64: the ultra-wide 90-degree field of view of indoor and handheld mapping (the shared
# balm_os0_indoor drive's class of sensor); short range.
OS0_64_CONFIG: dict[str, Any] = {
    "name": "os0_64",
    "blocks": [{"top": 45.0, "bottom": -45.0, "count": 64}],  # about 1.43 degrees apart
    "azimuth_step_deg": 0.3515625,
    "max_range": 50.0,
    "min_range": 0.3,
    "range_noise_std": 0.03,
    "dropout": 0.02,
    "mount_height": 1.73,
}

SENSOR_PRESETS: dict[str, dict[str, Any]] = {
    config["name"]: config
    for config in (HDL64_CONFIG, HDL32_CONFIG, VLP16_CONFIG, OS1_64_CONFIG, PANDAR128_CONFIG, OS0_64_CONFIG)
}


def expand_elevation_blocks(blocks: list[Mapping[str, Any]]) -> tuple[float, ...]:
    """Blocks of evenly spaced lasers {top, bottom, count} -> elevations in degrees, top to bottom."""
    elevations: list[float] = []
    for block in blocks:
        count = int(block["count"])
        if count == 1:
            elevations.append(float(block["top"]))
        else:
            elevations.extend(np.linspace(float(block["top"]), float(block["bottom"]), count).tolist())
    return tuple(round(value, 6) for value in elevations)


def sensor_from_config(config: Mapping[str, Any]) -> SensorModel:
    """A config mapping (explicit `elevations_deg` or `blocks`) -> SensorModel.

    A mapping that names `choices` (the `mixed` preset) describes several sensors: use
    `sensor_for_sequence` for those.
    """
    if "choices" in config:
        raise ValueError(
            f"sensor config '{config.get('name')}' lists several sensors (choices); "
            "pick one per sequence with sensor_for_sequence"
        )
    if ("elevations_deg" in config) == ("blocks" in config):
        raise ValueError("a sensor config needs exactly one of `elevations_deg` or `blocks`")
    if "blocks" in config:
        elevations = expand_elevation_blocks(list(config["blocks"]))
    else:
        elevations = tuple(float(value) for value in config["elevations_deg"])
    if list(elevations) != sorted(elevations, reverse=True):
        raise ValueError("sensor elevations must run from the top laser to the bottom one")
    sensor = SensorModel(
        name=str(config["name"]),
        elevations_deg=elevations,
        azimuth_step_deg=float(config["azimuth_step_deg"]),
        max_range=float(config["max_range"]),
        min_range=float(config["min_range"]),
        range_noise_std=float(config["range_noise_std"]),
        dropout=float(config["dropout"]),
        mount_height=float(config.get("mount_height", 1.73)),
        mount_roll_deg=float(config.get("mount_roll_deg", 0.0)),
        mount_pitch_deg=float(config.get("mount_pitch_deg", 0.0)),
    )
    if not 0.0 <= sensor.dropout < 1.0:
        raise ValueError(f"dropout must be in [0, 1), got {sensor.dropout}")
    if not 0.0 <= sensor.min_range < sensor.max_range:
        raise ValueError("need 0 <= min_range < max_range")
    return sensor


def sensor_for_sequence(
    config: Mapping[str, Any], rng: np.random.Generator, layout: str = "street"
) -> SensorModel:
    """One sensor for a sequence: the config itself, or for a `choices` config one drawn with `rng`.

    A `choices` config may carry the parameters of each choice under `presets`; names it does not
    carry come from SENSOR_PRESETS. An indoor sequence (`layout="indoor"`) draws from the config's
    `indoor_choices` when it has them (wide-field sensors carried through buildings). The draw happens
    for every config, so a sequence's later random streams do not depend on whether the sensor was mixed.
    """
    draw = rng.random()
    key = "indoor_choices" if layout == "indoor" and config.get("indoor_choices") else "choices"
    if key not in config:
        return sensor_from_config(config)
    choices = list(config[key])
    chosen = choices[min(int(draw * len(choices)), len(choices) - 1)]
    presets = config.get("presets") or {}
    if chosen in presets:
        return sensor_from_config({"name": chosen, **presets[chosen]})
    if chosen in SENSOR_PRESETS:
        return sensor_from_config(SENSOR_PRESETS[chosen])
    raise KeyError(f"sensor choice '{chosen}' is neither in the config's presets nor a known preset")


# Domain randomisation: each knob of a sensor config's `randomize` mapping and what a sequence draws.
RANDOMIZE_KNOBS = {
    "mount_height": "[low, high] m, uniform",
    "tilt_deg": "t: mount roll and pitch uniform in [-t, t] degrees",
    "beam_stride": "[choices]: keep every k-th laser (64 -> 32 with 2)",
    "fov_scale": "[low, high]: the elevations scaled about their middle",
    "azimuth_step_scale": "[low, high]: the azimuth step (columns per turn) scaled",
    "range_noise_std": "[low, high] m, uniform",
    "dropout": "[low, high]: share of returns lost (ray drop), uniform",
    "max_range": "[low, high] m, uniform",
}


def randomize_sensor(
    sensor: SensorModel, spec: Mapping[str, Any] | None, rng: np.random.Generator
) -> SensorModel:
    """A sensor with the knobs of `spec` (see RANDOMIZE_KNOBS) drawn from `rng`; `spec` None or empty
    returns `sensor` unchanged. Every knob draws in a fixed order whether set or not, so one knob's
    presence does not change another's draw."""
    if not spec:
        return sensor
    unknown = sorted(set(spec) - set(RANDOMIZE_KNOBS))
    if unknown:
        raise ValueError(
            f"sensor randomize: unknown knobs {unknown}; expected some of {sorted(RANDOMIZE_KNOBS)}"
        )
    draws = rng.random(len(RANDOMIZE_KNOBS) + 1)

    def uniform(knob: str, index: int, default: float) -> float:
        if knob not in spec:
            return default
        low, high = (float(v) for v in spec[knob])
        if high < low:
            raise ValueError(f"sensor randomize.{knob}: [{low}, {high}] needs low <= high")
        return low + (high - low) * float(draws[index])

    changes: dict[str, Any] = {"name": f"{sensor.name}~"}
    changes["mount_height"] = uniform("mount_height", 0, sensor.mount_height)
    if "tilt_deg" in spec:
        tilt = float(spec["tilt_deg"])
        changes["mount_roll_deg"] = tilt * (2.0 * float(draws[1]) - 1.0)
        changes["mount_pitch_deg"] = tilt * (2.0 * float(draws[8]) - 1.0)
    elevations = np.asarray(sensor.elevations_deg)
    if "beam_stride" in spec:
        choices = [int(v) for v in spec["beam_stride"]]
        stride = choices[min(int(draws[2] * len(choices)), len(choices) - 1)]
        elevations = elevations[::stride]
    scale = uniform("fov_scale", 3, 1.0)
    middle = 0.5 * (elevations.max() + elevations.min())
    changes["elevations_deg"] = tuple(round(float(v), 6) for v in middle + scale * (elevations - middle))
    changes["azimuth_step_deg"] = sensor.azimuth_step_deg * uniform("azimuth_step_scale", 4, 1.0)
    changes["range_noise_std"] = uniform("range_noise_std", 5, sensor.range_noise_std)
    changes["dropout"] = uniform("dropout", 6, sensor.dropout)
    changes["max_range"] = max(uniform("max_range", 7, sensor.max_range), sensor.min_range + 1.0)
    return replace(sensor, **changes)


def mount_rotation(sensor: SensorModel) -> np.ndarray:
    """(4, 4): the head's tilt on its mount, right-multiplied onto an untilted sensor pose."""
    roll, pitch = np.radians(sensor.mount_roll_deg), np.radians(sensor.mount_pitch_deg)
    rx = np.array([[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll), np.cos(roll)]])
    ry = np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
    rotation = np.eye(4)
    rotation[:3, :3] = ry @ rx
    return rotation


@lru_cache(maxsize=16)
def ray_directions(sensor: SensorModel) -> np.ndarray:
    """Unit ray directions in the sensor frame (x forward, y left, z up) -> (C, L, 3) float64.

    Columns are in firing order: the head spins clockwise seen from above (as Velodynes do), starting
    at the rear, so column c is fired at fraction c / C of the sweep.
    """
    columns = np.arange(sensor.num_columns)
    azimuth = np.pi - 2.0 * np.pi * columns / sensor.num_columns
    elevation = np.radians(np.asarray(sensor.elevations_deg))
    cos_elevation = np.cos(elevation)
    directions = np.empty((sensor.num_columns, sensor.num_lasers, 3))
    directions[..., 0] = np.cos(azimuth)[:, None] * cos_elevation[None, :]
    directions[..., 1] = np.sin(azimuth)[:, None] * cos_elevation[None, :]
    directions[..., 2] = np.broadcast_to(np.sin(elevation)[None, :], directions.shape[:2])
    directions.setflags(write=False)
    return directions
