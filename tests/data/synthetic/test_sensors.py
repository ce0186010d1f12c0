"""Domain randomisation of the synthetic sensor: each knob changes the scans the way it should, and the
written poses stay exact (ICP from the ground truth barely moves), the tilted head included."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from omegaconf import OmegaConf

from dfgat.data.kitti import KittiOdometry
from dfgat.data.synthetic.generate import generate_dataset
from dfgat.data.synthetic.lidar import build_raycasting_scene, simulate_scan
from dfgat.data.synthetic.scene import build_scene
from dfgat.data.synthetic.sensors import (
    HDL64_CONFIG,
    RANDOMIZE_KNOBS,
    mount_rotation,
    randomize_sensor,
    sensor_from_config,
)
from dfgat.data.synthetic.trajectory import frame_timestamps, plan_trajectory
from helpers.configs import compose_config
from helpers.synthetic import median_icp_movement

RANDOMIZED = OmegaConf.to_container(compose_config("synth", ["sensor=randomized"]).sensor, resolve=True)


@pytest.fixture(scope="module")
def flat_drive():
    """A small scene and one untilted pose on its road, for scans of several sensors."""
    scene = build_scene(seed=5, extent_m=150.0)
    rng = np.random.default_rng(1)
    timestamps = frame_timestamps(3, rng)
    trajectory = plan_trajectory(scene, float(timestamps[-1]) + 0.1, 1.73, rng)
    raycasting_scene, albedo = build_raycasting_scene(scene.meshes)
    return trajectory.poses_at(timestamps[:1])[0], raycasting_scene, albedo


def _scan(flat_drive, sensor, height_offset: float = 0.0):
    pose, raycasting_scene, albedo = flat_drive
    pose = pose.copy()
    pose[2, 3] += height_offset
    return simulate_scan(
        raycasting_scene, albedo, sensor, pose @ mount_rotation(sensor), np.random.default_rng(0)
    )


def _ground(points: np.ndarray) -> np.ndarray:
    """The road returns near the sensor: low, within 15 m."""
    ranges = np.linalg.norm(points[:, :2], axis=1)
    return points[(points[:, 2] < -0.8) & (ranges > 3) & (ranges < 15), :3]


def test_every_knob_is_known_and_an_unknown_one_is_refused():
    assert set(RANDOMIZED["randomize"]) == set(RANDOMIZE_KNOBS)
    sensor = sensor_from_config(HDL64_CONFIG)
    assert randomize_sensor(sensor, None, np.random.default_rng(0)) is sensor
    with pytest.raises(ValueError, match=r"unknown knobs \['beams'\]"):
        randomize_sensor(sensor, {"beams": [1, 2]}, np.random.default_rng(0))
    with pytest.raises(ValueError, match="needs low <= high"):
        randomize_sensor(sensor, {"dropout": [0.2, 0.1]}, np.random.default_rng(0))


def test_draws_are_reproducible_per_stream_and_vary_across_streams():
    sensor = sensor_from_config(HDL64_CONFIG)
    spec = RANDOMIZED["randomize"]
    first = randomize_sensor(sensor, spec, np.random.default_rng([0, 3, 0, 1]))
    assert first == randomize_sensor(sensor, spec, np.random.default_rng([0, 3, 0, 1]))
    others = [randomize_sensor(sensor, spec, np.random.default_rng([0, s, 0, 1])) for s in range(6)]
    assert len({s.mount_height for s in others}) == 6 and len({s.num_lasers for s in others}) == 2
    for drawn in others:
        assert 1.2 <= drawn.mount_height <= 2.4 and abs(drawn.mount_roll_deg) <= 4.0
        assert 0.0 <= drawn.dropout <= 0.15 and 60.0 <= drawn.max_range <= 150.0


def test_each_knob_changes_the_scan_as_it_should(flat_drive):
    base = sensor_from_config(HDL64_CONFIG)
    reference = _scan(flat_drive, base)

    # beams: every 2nd laser -> half the rings and about half the points
    halved = replace(base, elevations_deg=base.elevations_deg[::2])
    assert len(_scan(flat_drive, halved)) == pytest.approx(len(reference) / 2, rel=0.1)
    # azimuth resolution: twice the step -> about half the points
    coarse = replace(base, azimuth_step_deg=2 * base.azimuth_step_deg)
    assert len(_scan(flat_drive, coarse)) == pytest.approx(len(reference) / 2, rel=0.1)
    # ray drop: 30 % of the returns lost
    dropped = replace(base, dropout=0.3)
    assert len(_scan(flat_drive, dropped)) == pytest.approx(0.7 / 0.98 * len(reference), rel=0.05)
    # range: nothing beyond max_range
    short = replace(base, max_range=40.0)
    assert np.linalg.norm(_scan(flat_drive, short)[:, :3], axis=1).max() <= 40.0 + 0.1
    # field of view: elevations scaled about their middle -> the lowest ring looks further down
    wide = randomize_sensor(base, {"fov_scale": [1.2, 1.2]}, np.random.default_rng(0))
    assert wide.elevations_deg[-1] == pytest.approx(-24.9 - 0.2 * (2.0 + 24.9) / 2, abs=1e-5)
    assert (
        np.linalg.norm(_ground(_scan(flat_drive, wide))[:, :2], axis=1).min()
        < np.linalg.norm(_ground(reference)[:, :2], axis=1).min()
    )
    # range noise: the same rays with the same draws (one rng seed), so the ranges differ by the
    # extra noise alone: (0.08 - 0.02) m times a standard normal
    noisy = _scan(flat_drive, replace(base, range_noise_std=0.08))
    assert len(noisy) == len(reference)
    extra = np.linalg.norm(noisy[:, :3], axis=1) - np.linalg.norm(reference[:, :3], axis=1)
    assert np.std(extra) == pytest.approx(0.06, rel=0.05)
    # mounting height: the road sits that far below the sensor (the pose raised by the same amount)
    high = replace(base, mount_height=2.3)
    road = _ground(_scan(flat_drive, high, height_offset=2.3 - 1.73))
    assert np.median(road[:, 2]) == pytest.approx(-2.3, abs=0.15)
    # tilt: the road's normal, seen from the sensor, leans by the mount's pitch
    tilted = replace(base, mount_pitch_deg=4.0)
    ground = _ground(_scan(flat_drive, tilted))
    normal = np.linalg.svd(ground - ground.mean(0), full_matrices=False)[2][-1]
    normal *= np.sign(normal[2])
    flat = np.linalg.svd(_ground(reference) - _ground(reference).mean(0), full_matrices=False)[2][-1]
    flat *= np.sign(flat[2])
    lean = np.degrees(np.arccos(np.clip(normal @ flat, -1, 1)))
    assert lean == pytest.approx(4.0, abs=1.0)


def test_randomized_drives_keep_exact_poses(tmp_path):
    """All knobs at once (heads tilted by up to 6 degrees), read back through the KITTI reader:
    point-to-plane ICP from the written ground truth barely moves on consecutive scans. (A tilt left
    out of the written poses shows as degrees; the bound is above the 0.08 deg that ICP itself moves
    on untouched Pandar128-class drives of this small scene.)"""
    sensor_cfg = {**RANDOMIZED, "randomize": {**RANDOMIZED["randomize"], "tilt_deg": 6.0}}
    generate_dataset(
        tmp_path, [0, 1], 6, seed=4, sensor_cfg=sensor_cfg, scene_cfg={"extent_m": 150.0}, progress=False
    )
    manifest = json.loads((tmp_path / "dataset.json").read_text())
    tilts = [abs(entry["sensor"]["mount_pitch_deg"]) for entry in manifest["sequences"].values()]
    assert max(tilts) > 0.5  # the heads are really tilted
    kitti = KittiOdometry(tmp_path)
    movements = np.array([median_icp_movement(kitti[sequence], 5, 0.4) for sequence in (0, 1)])
    translation, rotation = movements.max(axis=0)
    assert translation < 0.01 and rotation < 0.15, (translation, rotation)
