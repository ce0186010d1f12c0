"""The synthetic sensors: domain randomisation (each knob changes the scans the way it should, and the
written poses stay exact, the tilted head included), and the sensors of other kinds than spinning ones
(a rosette, a solid-state grid): their rays, point counts, motion skew, records and refusals."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf
from scipy.spatial import cKDTree

from dfgat.data.kitti import KittiOdometry
from dfgat.data.synthetic.generate import generate_dataset
from dfgat.data.synthetic.lidar import build_raycasting_scene, simulate_scan
from dfgat.data.synthetic.meshes import MeshBuilder
from dfgat.data.synthetic.rays import mount_rotation, ray_directions, rosette_offsets
from dfgat.data.synthetic.scene import build_scene
from dfgat.data.synthetic.sensors import (
    HDL64_CONFIG,
    RANDOMIZE_KNOBS,
    SENSOR_PRESETS,
    randomize_sensor,
    sensor_from_config,
    sensor_record,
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


# ------------------------------------------------------------------------------- sensors of other kinds

AVIA = sensor_from_config(SENSOR_PRESETS["livox_avia"])
WIDE = sensor_from_config(SENSOR_PRESETS["solid_state_wide"])
# the azimuth and elevation half-widths in degrees of each forward-looking preset (REFERENCE section 12)
FORWARD_PRESETS = {"livox_avia": (35.2, 38.6), "solid_state_wide": (60.0, 45.0)}
# hdl64's rays rounded to 1e-9, from the code before other kinds existed
HDL64_RAYS_DIGEST = "d3050e9106c5ba97"


def _angles(directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 3) unit rays -> azimuth, elevation (...) in degrees."""
    return (
        np.degrees(np.arctan2(directions[..., 1], directions[..., 0])),
        np.degrees(np.arcsin(np.clip(directions[..., 2], -1.0, 1.0))),
    )


@pytest.fixture(scope="module")
def closed_room():
    """A 10 x 8 x 4 m room, closed on every side, and a pose in it 1.2 m above the floor: every ray hits."""
    builder = MeshBuilder()
    builder.add_boxes("concrete", np.array([0.0, 0.0, 2.0]), np.array([10.0, 8.0, 4.0]), 0.0)
    raycasting_scene, albedo = build_raycasting_scene(builder.meshes())
    pose = make_pose(np.array([-2.0, 0.5, 1.2]))
    return raycasting_scene, albedo, pose


def make_pose(position: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = position
    return pose


@pytest.mark.parametrize("name", sorted(FORWARD_PRESETS))
def test_every_ray_of_a_forward_preset_lies_in_its_field_of_view(name):
    sensor = sensor_from_config(SENSOR_PRESETS[name])
    half_azimuth, half_elevation = FORWARD_PRESETS[name]
    assert (sensor.horizontal_fov_deg, sensor.vertical_fov_deg) == (2 * half_azimuth, 2 * half_elevation)
    for start_s in (0.0, 0.1, 12.345):
        directions = ray_directions(sensor, start_s)
        assert directions.shape == (sensor.num_columns, sensor.num_lasers, 3)
        np.testing.assert_allclose(np.linalg.norm(directions, axis=-1), 1.0, atol=1e-12)
        azimuth, elevation = _angles(directions)
        assert np.abs(azimuth).max() <= half_azimuth + 1e-9
        assert np.abs(elevation).max() <= half_elevation + 1e-9
        # and they reach out to its edges
        assert np.abs(azimuth).max() > 0.95 * half_azimuth
        assert np.abs(elevation).max() > 0.95 * half_elevation
    if sensor.pattern == "grid":  # a regular grid: 0.625 degrees apart both ways
        azimuth, elevation = _angles(ray_directions(sensor))
        np.testing.assert_allclose(np.diff(azimuth[:, 0]), -0.625, atol=1e-9)
        np.testing.assert_allclose(np.diff(elevation[0, :]), -0.625, atol=1e-9)
    else:  # an elliptical field of view: the rosette lies within the ellipse of the two widths
        azimuth, elevation = _angles(ray_directions(sensor))
        assert np.max((azimuth / half_azimuth) ** 2 + (elevation / half_elevation) ** 2) <= 1.0 + 1e-6


def test_forward_presets_make_the_expected_points_per_scan(closed_room):
    raycasting_scene, albedo, pose = closed_room
    # the rosette: 240k points/s for 0.1 s, all returned but the 2 % drop and the few inside 1 m
    assert AVIA.num_columns == 24_000 and AVIA.frame_period_s == pytest.approx(0.1)
    points = simulate_scan(raycasting_scene, albedo, AVIA, pose, np.random.default_rng(0))
    assert 0.95 * 24_000 < len(points) <= 0.99 * 24_000
    # a longer integration: ten times the points, and the frame lasts that long
    second = replace(AVIA, integration_s=1.0)
    assert second.num_columns == 240_000 and second.frame_period_s == 1.0
    # the grid: 192 x 144 rays, within the class's 10-30k points
    assert WIDE.num_columns * WIDE.num_lasers == 27_648
    points = simulate_scan(raycasting_scene, albedo, WIDE, pose, np.random.default_rng(0))
    assert 10_000 < len(points) < 30_000 and len(points) == pytest.approx(0.98 * 27_648, rel=0.01)
    # forward-looking: nothing behind the sensor
    assert points[:, 0].min() > 0.0


def test_rosette_frames_differ_and_go_on_where_the_last_one_stopped():
    first, second = rosette_offsets(AVIA, 0.0), rosette_offsets(AVIA, AVIA.frame_period_s)
    # consecutive frames trace other petals: their points lie far from the first frame's, compared with
    # the step along the track (a pattern that repeated would put each one within half a step)
    step = np.median(np.linalg.norm(np.diff(first, axis=0), axis=1))
    for later in (second, rosette_offsets(AVIA, 2 * AVIA.frame_period_s)):
        nearest, _ = cKDTree(first).query(later)
        assert np.median(nearest) > 5.0 * step
    # the pattern is continuous: two frames are one frame of twice the integration time
    twice = rosette_offsets(replace(AVIA, integration_s=2 * AVIA.integration_s), 0.0)
    np.testing.assert_allclose(np.concatenate([first, second]), twice, atol=1e-9)

    # and the coverage grows with time: 1-degree cells of the field of view hit after 0.1 and 0.5 s
    def cells_hit(offsets):
        return len({*zip(*np.floor(offsets * [35.2, 38.6]).astype(int).T)})

    assert cells_hit(rosette_offsets(replace(AVIA, integration_s=0.5), 0.0)) > 2.0 * cells_hit(first)


def _dataset_files(root: Path) -> dict[str, str]:
    return {
        str(path.relative_to(root)): hashlib.sha256(path.read_bytes()).hexdigest()
        for path in sorted(root.rglob("*"))
        if path.is_file()
    }


def test_a_rosette_dataset_is_the_same_twice_from_one_seed(tmp_path):
    config = SENSOR_PRESETS["livox_avia"]
    indoor = {"extent_m": 40.0}
    for run in ("a", "b"):
        generate_dataset(
            tmp_path / run, [0], 3, seed=5, sensor_cfg=config, progress=False,
            indoor_sequences=[0], indoor_scene_cfg=indoor,
        )  # fmt: skip
    assert _dataset_files(tmp_path / "a") == _dataset_files(tmp_path / "b")
    kitti = KittiOdometry(tmp_path / "a")[0]
    scans = [kitti.read_scan(frame).xyz for frame in range(3)]
    assert all(0.9 * 24_000 < len(scan) <= 24_000 for scan in scans)
    # the frames differ by more than their noise: their rays point elsewhere
    assert not np.allclose(scans[0][:1000], scans[1][:1000], atol=0.5)
    # the manifest records the pattern and its own fields, not a spinning head's
    record = json.loads((tmp_path / "a" / "dataset.json").read_text())["sequences"]["00"]["sensor"]
    assert record["pattern"] == "rosette" and record["prism_rates_hz"] == [121.57, 77.73]
    assert "elevations_deg" not in record and "grid_rows" not in record


@pytest.mark.parametrize("name", sorted(FORWARD_PRESETS))
def test_motion_skew_moves_each_ray_by_its_firing_time(closed_room, name):
    """The sensor moves 1 m along x during the frame: a ray fired at fraction f of it starts f metres
    further on, so its hit on the side walls (parallel to x) lies f metres further along x."""
    raycasting_scene, albedo, pose = closed_room
    sensor = replace(sensor_from_config(SENSOR_PRESETS[name]), dropout=0.0, range_noise_std=0.0)
    still = simulate_scan(raycasting_scene, albedo, sensor, pose, np.random.default_rng(0))
    moving = simulate_scan(
        raycasting_scene,
        albedo,
        sensor,
        pose,
        np.random.default_rng(0),
        next_pose=pose @ make_pose([1.0, 0, 0]),
    )
    assert len(still) == len(moving) == sensor.num_columns * sensor.num_lasers
    fraction = np.tile(np.arange(sensor.num_columns) / sensor.num_columns, sensor.num_lasers)

    def on_side_walls(points):  # y = +-4 in the room (-0.5 in the sensor frame), clear of the others
        clear = (np.abs(points[:, 2] + 1.2 - 2.0) < 1.9) & (points[:, 0] < 6.9)
        return (np.abs(points[:, 1] + 0.5) > 3.999) & clear

    side_wall = on_side_walls(still) & on_side_walls(moving)
    assert side_wall.sum() > 0.02 * len(still)
    shift = moving[side_wall, 0] - still[side_wall, 0]
    np.testing.assert_allclose(shift, fraction[side_wall], atol=1e-3)


def test_bad_sensor_configs_are_refused_by_name():
    base = SENSOR_PRESETS["livox_avia"]
    with pytest.raises(
        ValueError, match=r"pattern 'lissajous' is unknown; expected one of \['grid', 'rosette', 'spinning'\]"
    ):
        sensor_from_config({**base, "pattern": "lissajous"})
    without_rate = {key: value for key, value in base.items() if key != "points_per_second"}
    with pytest.raises(ValueError, match=r"'livox_avia' \(pattern rosette\) needs `points_per_second`"):
        sensor_from_config(without_rate)
    with pytest.raises(ValueError, match="prism_rates_hz"):
        sensor_from_config({**base, "prism_rates_hz": [100.0, 100.0]})
    with pytest.raises(ValueError, match=r"vertical_fov_deg=200.0 must be in \(0, 180\]"):
        sensor_from_config({**base, "vertical_fov_deg": 200.0})
    grid = SENSOR_PRESETS["solid_state_wide"]
    with pytest.raises(ValueError, match=r"grid_rows=0 must be a whole number >= 1"):
        sensor_from_config({**grid, "grid_rows": 0})
    with pytest.raises(ValueError, match=r"needs `grid_columns`"):
        sensor_from_config({key: value for key, value in grid.items() if key != "grid_columns"})
    # a key of another pattern is a mistake, not something to ignore
    with pytest.raises(ValueError, match=r"keys \['grid_rows'\] belong to another pattern"):
        sensor_from_config({**HDL64_CONFIG, "grid_rows": 4})
    with pytest.raises(ValueError, match=r"keys \['blocks'\] belong to another pattern"):
        sensor_from_config({**base, "blocks": HDL64_CONFIG["blocks"]})


def test_randomize_knobs_on_forward_sensors_scale_their_fields_or_are_refused():
    wide = randomize_sensor(WIDE, {"fov_scale": [0.5, 0.5], "beam_stride": [2]}, np.random.default_rng(0))
    assert (wide.horizontal_fov_deg, wide.vertical_fov_deg, wide.grid_rows) == (60.0, 45.0, 72)
    coarse = randomize_sensor(WIDE, {"azimuth_step_scale": [2.0, 2.0]}, np.random.default_rng(0))
    assert coarse.grid_columns == 96 and coarse.grid_rows == 144
    sparse = randomize_sensor(AVIA, {"azimuth_step_scale": [2.0, 2.0]}, np.random.default_rng(0))
    assert sparse.num_columns == 12_000 and sparse.pattern == "rosette"
    azimuth, _ = _angles(
        ray_directions(randomize_sensor(AVIA, {"fov_scale": [0.5, 0.5]}, np.random.default_rng(0)))
    )
    assert np.abs(azimuth).max() <= 17.6 + 1e-9
    with pytest.raises(ValueError, match="randomize.beam_stride: the rosette sensor 'livox_avia'"):
        randomize_sensor(AVIA, {"beam_stride": [1, 2]}, np.random.default_rng(0))
    with pytest.raises(ValueError, match="randomize.fov_scale: 2.000 widens .* 'solid_state_wide' past 180"):
        randomize_sensor(WIDE, {"fov_scale": [2.0, 2.0]}, np.random.default_rng(0))


def test_spinning_presets_keep_their_rays_and_records():
    """The rays of the formula spinning sensors had before other kinds existed, bit for bit, and a
    checksum of hdl64's (rounded, so that a last-bit difference of another CPU's sine does not count)
    computed with that code."""
    for name, config in SENSOR_PRESETS.items():
        sensor = sensor_from_config(config)
        if sensor.pattern != "spinning":
            continue
        azimuth = np.pi - 2.0 * np.pi * np.arange(sensor.num_columns) / sensor.num_columns
        elevation = np.radians(np.asarray(sensor.elevations_deg))
        expected = np.empty((sensor.num_columns, sensor.num_lasers, 3))
        expected[..., 0] = np.cos(azimuth)[:, None] * np.cos(elevation)[None, :]
        expected[..., 1] = np.sin(azimuth)[:, None] * np.cos(elevation)[None, :]
        expected[..., 2] = np.sin(elevation)[None, :]
        np.testing.assert_array_equal(ray_directions(sensor), expected, err_msg=name)
        assert "pattern" not in sensor_record(sensor) and "grid_rows" not in sensor_record(sensor)
    hdl64 = ray_directions(sensor_from_config(HDL64_CONFIG))
    digest = hashlib.sha256(np.round(hdl64, 9).tobytes()).hexdigest()[:16]
    assert digest == HDL64_RAYS_DIGEST
    assert set(sensor_record(sensor_from_config(HDL64_CONFIG))) == {
        "name", "elevations_deg", "azimuth_step_deg", "max_range", "min_range", "range_noise_std",
        "dropout", "mount_height", "mount_roll_deg", "mount_pitch_deg",
    }  # fmt: skip
