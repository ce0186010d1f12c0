"""Spinning LiDAR models: the laser elevation pattern, azimuth resolution, range limits and noise.

A preset is a plain config mapping (the same mapping `conf/sensor/<name>.yaml` holds), so a user's own
sensor is one more YAML file. Elevations may be listed per laser or given as evenly spaced blocks:

    blocks: [{top: 2.0, bottom: -8.33, count: 32}, {top: -8.87, bottom: -24.9, count: 32}]
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import dfgat.conf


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


# The presets are the sensor configs shipped in conf/sensor/ (one copy: a preset is a YAML file, so a
# user's own sensor is one more file); the configs that combine presets (`choices`, `defaults`) are
# not presets themselves.
SENSOR_CONFIG_DIR = Path(dfgat.conf.__file__).resolve().parent / "sensor"


def _read_presets(folder: Path) -> dict[str, dict[str, Any]]:
    presets = {}
    for path in sorted(folder.glob("*.yaml")):
        config = yaml.safe_load(path.read_text())
        if isinstance(config, dict) and "choices" not in config and "defaults" not in config:
            presets[str(config["name"])] = config
    return presets


SENSOR_PRESETS: dict[str, dict[str, Any]] = _read_presets(SENSOR_CONFIG_DIR)
HDL64_CONFIG: dict[str, Any] = SENSOR_PRESETS["hdl64"]  # the default: KITTI's sensor


def with_presets(config: Mapping[str, Any]) -> dict[str, Any]:
    """A `choices` config with the parameters of each choice filled in under `presets` (from
    SENSOR_PRESETS unless the config carries its own), so that what a dataset records says which
    sensors it drew from; other configs unchanged."""
    config = dict(config)
    if "choices" not in config:
        return config
    presets = dict(config.get("presets") or {})
    for name in config["choices"]:
        if name not in presets:
            if name not in SENSOR_PRESETS:
                raise KeyError(
                    f"sensor choice '{name}' is neither in the config's presets nor a known preset"
                )
            presets[name] = {k: v for k, v in SENSOR_PRESETS[name].items() if k != "name"}
    config["presets"] = presets
    return config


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
