"""The indoor layout of the synthetic generator: storeys that look like real indoor scans (a ceiling
above, walls close by, a flat floor), walked at a walking pace, with poses as exact as the streets'."""

from __future__ import annotations

import json

import numpy as np
import pytest
from omegaconf import OmegaConf

from dfgat.data.kitti import KittiOdometry
from dfgat.data.synthetic.generate import generate_dataset
from dfgat.data.synthetic.indoor import (
    INDOOR_SPEED_SCALE,
    STAIRS_STREAM,
    STEP_RISE_M,
    build_indoor_scene,
    plan_stair_flights,
    pose_facing_flight,
)
from dfgat.data.synthetic.lidar import build_raycasting_scene, simulate_scan
from dfgat.data.synthetic.meshes import polyline_arc_length
from dfgat.data.synthetic.scene import build_scene
from dfgat.data.synthetic.sensors import SENSOR_PRESETS, sensor_for_sequence, sensor_from_config, with_presets
from dfgat.data.synthetic.trajectory import frame_timestamps, plan_trajectory
from dfgat.geometry.se3 import make_transform
from helpers.configs import compose_config
from helpers.synthetic import generate_config_drive, icp_movement, median_icp_movement

OS0 = sensor_from_config(SENSOR_PRESETS["os0_64"])


def _drive(scene, frames: int = 40, seed: int = 1):
    rng = np.random.default_rng(seed)
    timestamps = frame_timestamps(frames, rng)
    trajectory = plan_trajectory(scene, float(timestamps[-1]) + 0.1, OS0.mount_height, rng)
    return timestamps, trajectory, trajectory.poses_at(timestamps)


def test_indoor_storey_is_deterministic_and_varies_with_the_seed():
    first, again, other = build_indoor_scene(3), build_indoor_scene(3), build_indoor_scene(4)
    assert first.layout == "indoor" and first.speed_scale == INDOOR_SPEED_SCALE
    assert first.num_triangles == again.num_triangles
    for mesh, same in zip(first.meshes, again.meshes):
        np.testing.assert_array_equal(mesh.vertices, same.vertices)
    assert first.num_triangles != other.num_triangles
    # a flat floor: every height query is 0
    assert np.all(first.height_at(np.linspace(-50, 50, 7), np.linspace(50, -50, 7)) == 0.0)
    # a street scene keeps its defaults
    street = build_scene(3, extent_m=150.0)
    assert street.layout == "street" and street.speed_scale == 1.0


def test_indoor_scan_sees_a_ceiling_close_walls_and_the_floor():
    scene = build_indoor_scene(0)
    _, _, poses = _drive(scene, frames=3)
    raycasting_scene, albedo = build_raycasting_scene(scene.meshes)
    points = simulate_scan(raycasting_scene, albedo, OS0, poses[0], np.random.default_rng(0))
    street = build_scene(0, extent_m=150.0)
    _, _, street_poses = _drive(street, frames=3)
    street_scene, street_albedo = build_raycasting_scene(street.meshes)
    street_points = simulate_scan(street_scene, street_albedo, OS0, street_poses[0], np.random.default_rng(0))

    ranges = np.linalg.norm(points[:, :3], axis=1)
    up = points[:, 2] > 0.3 * ranges  # rays more than 17 degrees above the horizon
    # indoors every upward ray returns (the ceiling), outdoors most go to the sky
    assert up.sum() > 0.2 * len(points)
    assert (street_points[:, 2] > 0.3 * np.linalg.norm(street_points[:, :3], axis=1)).sum() < 0.5 * up.sum()
    ceiling = points[up & (np.linalg.norm(points[:, :2], axis=1) < 2.0), 2]
    assert len(ceiling) and np.ptp(np.percentile(ceiling, [25, 75])) < 0.8  # one flat ceiling
    assert 0.9 < np.median(ceiling) < 7.0 - OS0.mount_height + 0.1
    floor = points[(points[:, 2] < -1.0) & (np.linalg.norm(points[:, :2], axis=1) < 4.0), 2]
    assert np.median(floor) == pytest.approx(-OS0.mount_height, abs=0.1)

    # walls close by: a quarter of the rays near the horizon return within 4 m (the side walls); on a
    # street the first quarter reaches beyond the sidewalk to the building fronts
    def horizontal_quartile(cloud: np.ndarray) -> float:
        distance = np.linalg.norm(cloud[:, :3], axis=1)
        return float(np.percentile(distance[np.abs(cloud[:, 2]) < 0.1 * distance], 25))

    assert (
        horizontal_quartile(points)
        < 4.0
        < 2.0 * horizontal_quartile(points)
        < horizontal_quartile(street_points)
    )


def test_indoor_drive_walks_and_never_leaves_the_corridors():
    scene = build_indoor_scene(2)
    timestamps, trajectory, poses = _drive(scene, frames=300)
    speeds = np.linalg.norm(np.diff(poses[:, :2, 3], axis=0), axis=1) / np.diff(timestamps)
    assert 0.3 < np.median(speeds) < 4.0  # a walking or robot pace, not a car's
    assert np.all(np.abs(poses[:, 2, 3] - OS0.mount_height) < 0.05)  # on the flat floor
    # every position lies inside some corridor (within its half width of the centreline)
    inside = np.zeros(len(poses), dtype=bool)
    for edge in scene.roads.edges:
        dense = edge.polyline
        distance = np.linalg.norm(poses[:, None, :2, 3] - dense[None], axis=2).min(axis=1)
        inside |= distance < 0.5 * edge.width + 0.3
    assert inside.mean() > 0.97


def test_indoor_sequences_draw_indoor_sensors_and_keep_street_draws():
    mixed = OmegaConf.to_container(compose_config("synth", ["sensor=randomized_indoor"]).sensor, resolve=True)
    street = [sensor_for_sequence(mixed, np.random.default_rng([0, s])).name for s in range(12)]
    without = {key: value for key, value in mixed.items() if key != "indoor_choices"}
    assert street == [sensor_for_sequence(without, np.random.default_rng([0, s])).name for s in range(12)]
    indoor = [
        sensor_for_sequence(mixed, np.random.default_rng([0, s]), layout="indoor").name for s in range(12)
    ]
    assert set(indoor) <= set(mixed["indoor_choices"]) and "os0_64" in indoor


def test_by_sequence_names_each_sequences_sensor_and_keeps_the_other_draws():
    """conf/sensor/campaign.yaml: the sensors named per sequence, not drawn; a named sequence's later
    random streams are those of a drawn one (the draw still happens)."""
    campaign = with_presets(
        OmegaConf.to_container(compose_config("synth", ["sensor=campaign"]).sensor, resolve=True)
    )
    named = campaign["by_sequence"]
    layouts = {s: "indoor" if s >= 18 else "street" for s in range(30)}
    chosen = {
        s: sensor_for_sequence(campaign, np.random.default_rng([21, s]), layouts[s], sequence=s)
        for s in range(30)
    }
    assert {s: sensor.name for s, sensor in chosen.items()} == named
    assert sum(sensor.pattern == "rosette" for sensor in chosen.values()) == 10
    assert sum(sensor.pattern == "grid" for sensor in chosen.values()) == 5
    rng_named, rng_drawn = np.random.default_rng([21, 3]), np.random.default_rng([21, 3])
    sensor_for_sequence(campaign, rng_named, "street", sequence=3)
    sensor_for_sequence(campaign, rng_drawn, "street")
    assert rng_named.random() == rng_drawn.random()
    # a sequence the mapping does not name is drawn as before, from `choices`
    drawn = sensor_for_sequence(campaign, np.random.default_rng([21, 40]), "street", sequence=40)
    assert drawn.name in campaign["choices"]
    with pytest.raises(KeyError, match="no_such_sensor"):
        with_presets({**campaign, "by_sequence": {0: "no_such_sensor"}})


def test_indoor_sequences_of_a_dataset_keep_exact_poses(tmp_path):
    """A dataset with one street and one indoor sequence: the manifest names each layout, the indoor
    drive moves at a walking pace, and point-to-plane ICP from the written ground truth barely moves.
    (With a 0.1 m correspondence distance: at 0.4 m the sensor-fixed ring pattern on the floor and the
    ceiling pulls ICP 5 cm back along a corridor, towards no motion, whatever the poses.)"""
    sensor_cfg = {**SENSOR_PRESETS["os0_64"], "randomize": {"tilt_deg": 4.0}}
    generate_dataset(
        tmp_path,
        [0, 1],
        8,
        seed=2,
        sensor_cfg=sensor_cfg,
        scene_cfg={"extent_m": 150.0},
        indoor_sequences=[1],
        progress=False,
    )
    manifest = json.loads((tmp_path / "dataset.json").read_text())
    assert manifest["settings"]["indoor"] == {"sequences": [1], "scene": {}}
    assert [manifest["sequences"][name]["layout"] for name in ("00", "01")] == ["street", "indoor"]
    assert manifest["sequences"]["01"]["path_length_m"] < 0.3 * manifest["sequences"]["00"]["path_length_m"]
    drive = KittiOdometry(tmp_path)[1]
    translation, rotation = median_icp_movement(drive, 7, max_correspondence_distance=0.1)
    assert translation < 0.01 and rotation < 0.15, (translation, rotation)
    # and the check can see a wrong pose: 5 cm across the corridor and 3 cm up are undone
    wrong = drive.relative_transform(0, 1) @ make_transform(np.eye(3), np.array([0.0, 0.05, 0.03]))
    assert icp_movement(drive, 0, 1, wrong, max_correspondence_distance=0.1)[0] > 0.04


def test_stairs_come_only_when_asked_and_the_sensor_sees_them_rise():
    plain, asked_none = build_indoor_scene(3), build_indoor_scene(3, stairs_probability=0.0)
    for mesh, same in zip(plain.meshes, asked_none.meshes, strict=True):
        np.testing.assert_array_equal(mesh.triangles, same.triangles)
        np.testing.assert_array_equal(mesh.vertices, same.vertices)
    scene = build_indoor_scene(3, stairs_probability=1.0)
    assert scene.num_triangles > plain.num_triangles
    ceiling = float(np.random.default_rng(3).uniform(2.8, 7.0))  # the storey's first draw
    flights = plan_stair_flights(scene.roads, ceiling, np.random.default_rng([3, *STAIRS_STREAM]), 1.0)
    assert flights and all(scene.roads.edges[f.edge_index].width >= 6.0 for f in flights)
    assert all(2.8 - STEP_RISE_M < f.steps * STEP_RISE_M <= min(3.6, ceiling) for f in flights)

    # stand beside the first flight, 3 m before its bottom step, looking along the corridor at it
    flight = flights[0]
    edge = scene.roads.edges[flight.edge_index]
    sensor = sensor_from_config(SENSOR_PRESETS["solid_state_wide"])
    pose = pose_facing_flight(scene.roads, flight, 3.0, sensor.mount_height)
    forward, left, point = pose[:2, 0], pose[:2, 1], pose[:2, 3]
    across = flight.side * (0.5 * edge.width - flight.width - 1.0)
    arc = polyline_arc_length(edge.polyline)
    centre = np.array([np.interp(flight.start - 3.0, arc, edge.polyline[:, k]) for k in (0, 1)])
    np.testing.assert_allclose(point, centre + across * left, atol=1e-9)  # a metre beside the flight
    raycasting_scene, albedo = build_raycasting_scene(scene.meshes)
    world = simulate_scan(raycasting_scene, albedo, sensor, pose, np.random.default_rng(0))[:, :3].astype(
        float
    )
    world = world @ pose[:3, :3].T + pose[:3, 3]
    # the flight's footprint: beside the wall, from its bottom step to its landing
    offset = (world[:, :2] - point) @ left * flight.side  # towards the flight's wall
    along = (world[:, :2] - point) @ forward + flight.start - 3.0
    on_flight = (offset > 1.05) & (along > flight.start + 0.05) & (along < flight.end)
    on_flight &= world[:, 2] > 0.05
    heights = world[on_flight, 2]
    assert len(heights) > 300
    assert heights.max() > 1.5  # the sensor sees the steps rise well above its own 0.6 m
    # and tread after tread: step tops at whole rises
    treads = np.abs(heights / STEP_RISE_M - np.round(heights / STEP_RISE_M)) * STEP_RISE_M < 0.01
    assert len(np.unique(np.round(heights[treads] / STEP_RISE_M))) >= 3


@pytest.mark.parametrize(
    ("data", "sensor", "scans", "path_m"),
    [
        ("synthetic_solid_state_indoor", "solid_state_wide", 200, 30.0),
        ("synthetic_rosette_indoor", "livox_avia", 200, 30.0),
        ("synthetic_rosette_drive", "livox_avia", 230, 92.0),
    ],
)
def test_short_drive_configs_cover_their_path(tmp_path, data, sensor, scans, path_m):
    """The configs' drives as they are (a few seconds each: their first tens of scans alone are no
    measure, as a walk accelerates and stops at junctions): the scans and metres their comments
    promise, one drive in every split."""
    generator = generate_config_drive(tmp_path, data, sensor)
    assert set(generator["splits"]) == {"all", "train", "val", "test"}
    assert all(list(sequences) == [0] for sequences in generator["splits"].values())
    assert generator["frames_per_sequence"] == scans
    entry = json.loads((tmp_path / "dataset.json").read_text())["sequences"]["00"]
    assert entry["sensor"]["name"] == sensor and entry["layout"] == (
        "street" if "drive" in data else "indoor"
    )
    assert entry["path_length_m"] == pytest.approx(path_m, rel=0.1)
