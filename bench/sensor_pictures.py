"""A picture per synthetic sensor preset of another kind than spinning, for docs/own_sensor.md: one scan
in an indoor storey with stairs, from 3 m before a flight, looking up the hall.
    python bench/sensor_pictures.py            # docs/sensor_livox_avia.png, docs/sensor_solid_state_wide.png
Panels, left to right: the sensor's-eye view (azimuth across, elevation up) coloured by range, for the
rosette also the same view integrated for 1 s, then the scan from above coloured by height.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from dfgat.data.synthetic.indoor import (
    STAIRS_STREAM,
    build_indoor_scene,
    plan_stair_flights,
    pose_facing_flight,
)
from dfgat.data.synthetic.lidar import build_raycasting_scene, simulate_scan
from dfgat.data.synthetic.sensors import SENSOR_PRESETS, sensor_from_config
from dfgat.viz.matches import write_png
from dfgat.viz.sensor_view import sensor_eye_image, side_by_side, top_down_image

# the storey of the pictures: its seed and a ceiling drawn by it (the first draw of the storey's stream)
STOREY_SEED = 3
SHOWN_RANGE_M = 12.0  # colours of the sensor's-eye views, near to far
LONG_INTEGRATION_S = 1.0


def scan_pictures(preset: str, out: Path) -> tuple[Path, list[int]]:
    """Write out/sensor_<preset>.png; return it and the points of each scan shown."""
    sensor = sensor_from_config(SENSOR_PRESETS[preset])
    scene = build_indoor_scene(STOREY_SEED, stairs_probability=1.0)
    ceiling = float(np.random.default_rng(STOREY_SEED).uniform(2.8, 7.0))
    flight = plan_stair_flights(
        scene.roads, ceiling, np.random.default_rng([STOREY_SEED, *STAIRS_STREAM]), 1.0
    )[0]
    pose = pose_facing_flight(scene.roads, flight, 3.0, sensor.mount_height)
    raycasting_scene, albedo = build_raycasting_scene(scene.meshes)
    sensors = [sensor]
    if sensor.pattern == "rosette":
        sensors.append(replace(sensor, integration_s=LONG_INTEGRATION_S))
    scans = [
        simulate_scan(raycasting_scene, albedo, shown, pose, np.random.default_rng(0)) for shown in sensors
    ]
    dot = 2 if sensor.pattern == "grid" else 1
    panels = [
        sensor_eye_image(scan, sensor.horizontal_fov_deg, sensor.vertical_fov_deg, SHOWN_RANGE_M, dot=dot)
        for scan in scans
    ]
    floor = -sensor.mount_height
    panels.append(top_down_image(scans[0], (12.0, 9.0), floor, floor + 2.5, metres_per_pixel=0.04))
    return write_png(out / f"sensor_{preset}.png", side_by_side(panels)), [len(scan) for scan in scans]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--presets", nargs="+", default=["livox_avia", "solid_state_wide"])
    args = parser.parse_args()
    for preset in args.presets:
        path, counts = scan_pictures(preset, args.out)
        print(f"{path}: {path.stat().st_size / 1024:.0f} KB, points per scan shown {counts}")


if __name__ == "__main__":
    main()
