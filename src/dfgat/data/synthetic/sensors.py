"""LiDAR models: how a sensor lays its rays (spinning rings, a rosette, a solid-state grid), its range
limits and noise.

A preset is a plain config mapping (the same mapping `conf/sensor/<name>.yaml` holds), so a user's own
sensor is one more YAML file. Its `pattern` (SCAN_PATTERNS) says which kind of sensor it is, `spinning`
when absent. A spinning sensor's elevations may be listed per laser or given as evenly spaced blocks:

    blocks: [{top: 2.0, bottom: -8.33, count: 32}, {top: -8.87, bottom: -24.9, count: 32}]

The other kinds look forward (along the sensor's x axis) through a field of view of
`horizontal_fov_deg` x `vertical_fov_deg`:

    pattern: rosette   one beam steered by two counter-rotating prisms (Livox class): `points_per_second`,
                       `integration_s` (one frame's time), `prism_rates_hz` [first, second]
    pattern: grid      a solid-state array of `grid_columns` x `grid_rows` rays (flash class)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import dfgat.conf

# A spinning head turns once per frame, a grid reads out once per frame: 10 Hz, as KITTI records.
FRAME_PERIOD_S = 0.1

# pattern -> the config keys (and SensorModel fields) of that pattern alone; `name`, the range, noise
# and mount keys are common to all
SCAN_PATTERNS: dict[str, tuple[str, ...]] = {
    "spinning": ("elevations_deg", "azimuth_step_deg"),
    "rosette": (
        "horizontal_fov_deg",
        "vertical_fov_deg",
        "points_per_second",
        "integration_s",
        "prism_rates_hz",
    ),
    "grid": ("horizontal_fov_deg", "vertical_fov_deg", "grid_columns", "grid_rows"),
}


@dataclass(frozen=True)
class SensorModel:
    """One LiDAR. Angles in degrees, distances in metres, probabilities in [0, 1]. The fields of a pattern
    other than the sensor's own (SCAN_PATTERNS) keep their defaults."""

    name: str
    max_range: float
    min_range: float
    range_noise_std: float
    dropout: float  # probability that a return is lost
    mount_height: float = 1.73
    mount_roll_deg: float = 0.0  # the head tilted on its mount (about the vehicle's x, then y axis)
    mount_pitch_deg: float = 0.0
    pattern: str = "spinning"
    # spinning
    elevations_deg: tuple[float, ...] = ()  # one per laser, top to bottom
    azimuth_step_deg: float = 0.0
    # rosette and grid: the full widths of the forward field of view
    horizontal_fov_deg: float = 0.0
    vertical_fov_deg: float = 0.0
    # rosette
    points_per_second: float = 0.0
    integration_s: float = FRAME_PERIOD_S
    prism_rates_hz: tuple[float, float] = (0.0, 0.0)  # the two prisms' turns per second, opposite senses
    # grid
    grid_columns: int = 0
    grid_rows: int = 0

    @property
    def num_lasers(self) -> int:
        """Rays fired at once: a spinning head's lasers, a grid's rows, a rosette's one beam."""
        if self.pattern == "grid":
            return self.grid_rows
        if self.pattern == "rosette":
            return 1
        return len(self.elevations_deg)

    @property
    def num_columns(self) -> int:
        """Firings per frame, in firing order: a spinning head's azimuth columns per turn (the step is
        rounded so that a whole number fits in 360 degrees), a grid's columns, a rosette's points."""
        if self.pattern == "grid":
            return self.grid_columns
        if self.pattern == "rosette":
            return int(round(self.points_per_second * self.integration_s))
        return int(round(360.0 / self.azimuth_step_deg))

    @property
    def frame_period_s(self) -> float:
        """One frame's time: a rosette integrates for `integration_s`, the others take FRAME_PERIOD_S."""
        return self.integration_s if self.pattern == "rosette" else FRAME_PERIOD_S


def sensor_record(sensor: SensorModel) -> dict[str, Any]:
    """What a dataset records of a sensor: the common fields and its own pattern's (a spinning sensor's
    record has no `pattern` key, as before other kinds existed, so existing manifests stay the same)."""
    others = {key for pattern, keys in SCAN_PATTERNS.items() if pattern != sensor.pattern for key in keys}
    record = {
        key: value
        for key, value in asdict(sensor).items()
        if key not in others or key in SCAN_PATTERNS[sensor.pattern]
    }
    if sensor.pattern == "spinning":
        del record["pattern"]
    return record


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
    # the sensors named per sequence too (not indoor_choices: a dataset's manifest records those by
    # name only, and a changed record would refuse the reuse of every dataset written so far)
    named = [str(v) for v in (config.get("by_sequence") or {}).values()]
    for name in [*config["choices"], *named]:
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


def _required(config: Mapping[str, Any], key: str, pattern: str) -> Any:
    if key not in config:
        raise ValueError(f"sensor config '{config.get('name')}' (pattern {pattern}) needs `{key}`")
    return config[key]


def _field_of_view(config: Mapping[str, Any], pattern: str) -> dict[str, float]:
    """The forward field of view of a rosette or grid config, each width in (0, 180] degrees."""
    widths = {}
    for key in ("horizontal_fov_deg", "vertical_fov_deg"):
        widths[key] = float(_required(config, key, pattern))
        if not 0.0 < widths[key] <= 180.0:
            raise ValueError(
                f"sensor config '{config.get('name')}': {key}={widths[key]} must be in (0, 180] degrees "
                "(a forward-looking sensor)"
            )
    return widths


def _pattern_fields(config: Mapping[str, Any], pattern: str) -> dict[str, Any]:
    """The SensorModel fields of the config's own pattern, checked."""
    name = config.get("name")
    if pattern == "spinning":
        if ("elevations_deg" in config) == ("blocks" in config):
            raise ValueError("a sensor config needs exactly one of `elevations_deg` or `blocks`")
        if "blocks" in config:
            elevations = expand_elevation_blocks(list(config["blocks"]))
        else:
            elevations = tuple(float(value) for value in config["elevations_deg"])
        if list(elevations) != sorted(elevations, reverse=True):
            raise ValueError("sensor elevations must run from the top laser to the bottom one")
        step = float(_required(config, "azimuth_step_deg", pattern))
        return {"elevations_deg": elevations, "azimuth_step_deg": step}
    if pattern == "rosette":
        rates = tuple(float(rate) for rate in _required(config, "prism_rates_hz", pattern))
        if len(rates) != 2 or min(rates) <= 0.0 or rates[0] == rates[1]:
            raise ValueError(
                f"sensor config '{name}': prism_rates_hz={list(rates)} must be two different positive "
                "rates (turns per second of the two prisms, which turn in opposite senses)"
            )
        chosen = {
            **_field_of_view(config, pattern),
            "points_per_second": float(_required(config, "points_per_second", pattern)),
            "integration_s": float(config.get("integration_s", FRAME_PERIOD_S)),
            "prism_rates_hz": rates,
        }
        if chosen["points_per_second"] * chosen["integration_s"] < 1.0:
            raise ValueError(
                f"sensor config '{name}': points_per_second x integration_s must make at least one point a frame"
            )
        return chosen
    chosen = {**_field_of_view(config, pattern)}
    for key in ("grid_columns", "grid_rows"):
        value = _required(config, key, pattern)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"sensor config '{name}': {key}={value!r} must be a whole number >= 1")
        chosen[key] = value
    return chosen


def sensor_from_config(config: Mapping[str, Any]) -> SensorModel:
    """A config mapping -> SensorModel: its `pattern` (SCAN_PATTERNS, default `spinning`) with that
    pattern's keys (a spinning one: explicit `elevations_deg` or `blocks`, and `azimuth_step_deg`).

    A mapping that names `choices` (the `mixed` preset) describes several sensors: use
    `sensor_for_sequence` for those.
    """
    if "choices" in config:
        raise ValueError(
            f"sensor config '{config.get('name')}' lists several sensors (choices); "
            "pick one per sequence with sensor_for_sequence"
        )
    pattern = str(config.get("pattern", "spinning"))
    if pattern not in SCAN_PATTERNS:
        raise ValueError(
            f"sensor config '{config.get('name')}': pattern '{pattern}' is unknown; "
            f"expected one of {sorted(SCAN_PATTERNS)}"
        )
    own = set(SCAN_PATTERNS[pattern]) | ({"blocks"} if pattern == "spinning" else set())
    foreign = sorted(
        key
        for other, keys in SCAN_PATTERNS.items()
        for key in (*keys, "blocks")
        if other != pattern
        if key in config and key not in own
    )
    if foreign:
        raise ValueError(
            f"sensor config '{config.get('name')}' (pattern {pattern}): keys {sorted(set(foreign))} belong to "
            "another pattern; set `pattern` to the sensor's kind"
        )
    sensor = SensorModel(
        name=str(_required(config, "name", pattern)),
        max_range=float(_required(config, "max_range", pattern)),
        min_range=float(_required(config, "min_range", pattern)),
        range_noise_std=float(_required(config, "range_noise_std", pattern)),
        dropout=float(_required(config, "dropout", pattern)),
        mount_height=float(config.get("mount_height", 1.73)),
        mount_roll_deg=float(config.get("mount_roll_deg", 0.0)),
        mount_pitch_deg=float(config.get("mount_pitch_deg", 0.0)),
        pattern=pattern,
        **_pattern_fields(config, pattern),
    )
    if not 0.0 <= sensor.dropout < 1.0:
        raise ValueError(f"dropout must be in [0, 1), got {sensor.dropout}")
    if not 0.0 <= sensor.min_range < sensor.max_range:
        raise ValueError("need 0 <= min_range < max_range")
    return sensor


def sensor_for_sequence(
    config: Mapping[str, Any], rng: np.random.Generator, layout: str = "street", sequence: int | None = None
) -> SensorModel:
    """One sensor for a sequence: the config itself, or for a `choices` config one drawn with `rng`.

    A `choices` config may carry the parameters of each choice under `presets`; names it does not
    carry come from SENSOR_PRESETS. An indoor sequence (`layout="indoor"`) draws from the config's
    `indoor_choices` when it has them (wide-field sensors carried through buildings). A config's
    `by_sequence` mapping ({sequence: preset name}) names the sensor of those sequences instead of the
    draw, so a training mix can hold each sensor as often as it should. The draw happens for every
    config, so a sequence's later random streams do not depend on whether the sensor was mixed or named.
    """
    draw = rng.random()
    key = "indoor_choices" if layout == "indoor" and config.get("indoor_choices") else "choices"
    named = {int(k): str(v) for k, v in (config.get("by_sequence") or {}).items()}
    if sequence is not None and int(sequence) in named:
        chosen = named[int(sequence)]
    elif key not in config:
        return sensor_from_config(config)
    else:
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
    "beam_stride": "[choices]: keep every k-th laser (64 -> 32 with 2), a grid's every k-th row",
    "fov_scale": "[low, high]: the elevations scaled about their middle, a forward field of view's widths",
    "azimuth_step_scale": "[low, high]: the azimuth step (columns per turn) scaled, a grid's column "
    "spacing, a rosette's spacing along its track (points per second divided)",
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
    stride = 1
    if "beam_stride" in spec:
        choices = [int(v) for v in spec["beam_stride"]]
        stride = choices[min(int(draws[2] * len(choices)), len(choices) - 1)]
    scale = uniform("fov_scale", 3, 1.0)
    step_scale = uniform("azimuth_step_scale", 4, 1.0)
    if sensor.pattern == "spinning":
        elevations = np.asarray(sensor.elevations_deg)[::stride]
        middle = 0.5 * (elevations.max() + elevations.min())
        changes["elevations_deg"] = tuple(round(float(v), 6) for v in middle + scale * (elevations - middle))
        changes["azimuth_step_deg"] = sensor.azimuth_step_deg * step_scale
    else:
        changes.update(_randomized_forward_pattern(sensor, spec, stride, scale, step_scale))
    changes["range_noise_std"] = uniform("range_noise_std", 5, sensor.range_noise_std)
    changes["dropout"] = uniform("dropout", 6, sensor.dropout)
    changes["max_range"] = max(uniform("max_range", 7, sensor.max_range), sensor.min_range + 1.0)
    return replace(sensor, **changes)


def _randomized_forward_pattern(
    sensor: SensorModel, spec: Mapping[str, Any], stride: int, fov_scale: float, step_scale: float
) -> dict[str, Any]:
    """The drawn beam stride, field-of-view and step scales applied to a rosette or grid sensor."""
    if sensor.pattern == "rosette" and "beam_stride" in spec:
        raise ValueError(
            f"sensor randomize.beam_stride: the rosette sensor '{sensor.name}' steers one beam, there are no "
            "lasers to thin; leave the knob out for it (or thin its points with azimuth_step_scale)"
        )
    changes: dict[str, Any] = {
        "horizontal_fov_deg": sensor.horizontal_fov_deg * fov_scale,
        "vertical_fov_deg": sensor.vertical_fov_deg * fov_scale,
    }
    if max(changes["horizontal_fov_deg"], changes["vertical_fov_deg"]) > 180.0:
        raise ValueError(
            f"sensor randomize.fov_scale: {fov_scale:.3f} widens the {sensor.horizontal_fov_deg} x "
            f"{sensor.vertical_fov_deg} degree field of view of '{sensor.name}' past 180 degrees"
        )
    if sensor.pattern == "grid":
        changes["grid_rows"] = len(range(0, sensor.grid_rows, stride))
        changes["grid_columns"] = max(int(round(sensor.grid_columns / step_scale)), 1)
    else:
        changes["points_per_second"] = sensor.points_per_second / step_scale
    return changes
