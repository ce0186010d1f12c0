"""The embedded synthetic dataset: sensors, scenes, drives, scans and the KITTI files they make."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from omegaconf import OmegaConf

from dfgat.data.kitti import KittiOdometry
from dfgat.data.synthetic.generate import generate_dataset, lidar_poses_to_camera_poses
from dfgat.data.synthetic.lidar import build_raycasting_scene, simulate_scan
from dfgat.data.synthetic.meshes import MATERIALS
from dfgat.data.synthetic.scene import build_scene
from dfgat.data.synthetic.sensors import (
    HDL64_CONFIG,
    SENSOR_PRESETS,
    sensor_for_sequence,
    sensor_from_config,
    with_presets,
)
from dfgat.data.synthetic.trajectory import frame_timestamps, plan_trajectory
from dfgat.geometry.registration import icp
from dfgat.geometry.se3 import invert, make_transform, rotation_about_axes
from dfgat.metrics.registration import transform_errors
from dfgat.viz.birdseye import render_birds_eye
from helpers.configs import CONFIG_DIR

SENSOR_CONF = Path(CONFIG_DIR) / "sensor"
SMALL_SCENE = {"extent_m": 150.0}
FRAMES = 12

# (lasers, top elevation, bottom elevation) from REFERENCE sections 7 and 8.
EXPECTED_SENSORS = {
    "hdl64": (64, 2.0, -24.9),
    "hdl32": (32, 10.67, -30.67),
    "vlp16": (16, 15.0, -15.0),
    "os1_64": (64, 22.5, -22.5),
    "pandar128": (128, 15.0, -25.0),
    "os0_64": (64, 45.0, -45.0),
}


def load_yaml(path: Path) -> dict:
    return OmegaConf.to_container(OmegaConf.load(path), resolve=True)


def read_matrices(path: Path) -> np.ndarray:
    rows = np.loadtxt(path, ndmin=2)
    assert rows.shape[1] == 12
    matrices = np.tile(np.eye(4), (len(rows), 1, 1))
    matrices[:, :3, :4] = rows.reshape(-1, 3, 4)
    return matrices


def read_calib(path: Path) -> dict[str, np.ndarray]:
    calib = {}
    for line in path.read_text().splitlines():
        key, values = line.split(":", 1)
        calib[key] = np.array(values.split(), dtype=np.float64)
    return calib


def read_scan(path: Path) -> np.ndarray:
    return np.fromfile(path, dtype="<f4").reshape(-1, 4)


def lidar_poses(root: Path, sequence: str) -> np.ndarray:
    """W_i = P_i Tr, the LiDAR poses in the world (cam0 of frame 0)."""
    tr = np.eye(4)
    tr[:3, :4] = read_calib(root / "sequences" / sequence / "calib.txt")["Tr"].reshape(3, 4)
    return read_matrices(root / "poses" / f"{sequence}.txt") @ tr


def icp_movement(source: np.ndarray, target: np.ndarray, initial: np.ndarray) -> tuple[float, float]:
    """Point-to-plane ICP (0.1 m voxels) of scan `source` onto `target` from `initial` -> how far it
    moved (m, deg)."""
    result = icp(
        source[:, :3],
        target[:, :3],
        init=initial,
        max_correspondence_distance=0.4,
        max_iteration=50,
        voxel_size=0.1,
        method="point_to_plane",
    )
    return transform_errors(result.transformation, initial)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("synthetic")
    summary = generate_dataset(
        root, [0, 1], FRAMES, seed=7, sensor_cfg=HDL64_CONFIG, scene_cfg=SMALL_SCENE, progress=False
    )
    return root, summary


@pytest.fixture(scope="module")
def default_scene_drive():
    """The default scene and an HDL-64E drive through it."""
    scene = build_scene(seed=11)
    sensor = sensor_from_config(HDL64_CONFIG)
    rng = np.random.default_rng(3)
    timestamps = frame_timestamps(40, rng)
    trajectory = plan_trajectory(scene, float(timestamps[-1]) + 0.1, sensor.mount_height, rng)
    raycasting_scene, albedo = build_raycasting_scene(scene.meshes)
    return scene, sensor, trajectory, timestamps, raycasting_scene, albedo


# ------------------------------------------------------------------------------------------------ sensors


@pytest.mark.parametrize("name", sorted(EXPECTED_SENSORS))
def test_sensor_presets_have_their_laser_count_and_field_of_view(name: str) -> None:
    from_yaml = load_yaml(SENSOR_CONF / f"{name}.yaml")
    sensor = sensor_from_config(from_yaml)
    lasers, top, bottom = EXPECTED_SENSORS[name]
    assert sensor.name == name
    assert sensor.num_lasers == lasers
    assert sensor.elevations_deg[0] == pytest.approx(top, abs=0.01)
    assert sensor.elevations_deg[-1] == pytest.approx(bottom, abs=0.01)
    assert np.all(np.diff(sensor.elevations_deg) < 0)  # top to bottom
    assert name in SENSOR_PRESETS  # the presets are these files (one copy)


def test_hdl64_matches_kitti_pattern() -> None:
    sensor = sensor_from_config(HDL64_CONFIG)
    spacing = -np.diff(sensor.elevations_deg)
    assert np.allclose(spacing[:31], 1.0 / 3.0, atol=0.01)  # upper block
    assert np.allclose(spacing[32:], 0.5, atol=0.03)  # lower block
    assert sensor.elevations_deg[31] == pytest.approx(-8.33, abs=0.01)
    assert 1800 <= sensor.num_columns <= 2100  # returns per laser per 10 Hz turn
    assert sensor.mount_height == pytest.approx(1.73)


def test_pandar128_is_dense_around_the_horizon() -> None:
    sensor = sensor_from_config(SENSOR_PRESETS["pandar128"])
    elevations = np.array(sensor.elevations_deg)
    dense = elevations[(elevations <= 2.0) & (elevations >= -6.0)]
    assert np.abs(np.diff(dense)).max() < 0.14
    assert np.abs(np.diff(elevations)).max() > 0.9  # sparse above


def test_mixed_sensor_draws_one_preset_per_sequence_reproducibly() -> None:
    mixed = load_yaml(SENSOR_CONF / "mixed.yaml")
    assert mixed["name"] == "mixed" and "presets" not in mixed  # one copy of each preset: its YAML file
    expanded = with_presets(mixed)
    for choice in mixed["choices"]:
        inline = sensor_from_config({"name": choice, **expanded["presets"][choice]})
        assert inline == sensor_from_config(load_yaml(SENSOR_CONF / f"{choice}.yaml"))
    # a preset the config carries itself wins over the shipped one
    own = with_presets({**mixed, "presets": {"vlp16": {**expanded["presets"]["vlp16"], "max_range": 50.0}}})
    assert (
        own["presets"]["vlp16"]["max_range"] == 50.0
        and own["presets"]["hdl64"] == expanded["presets"]["hdl64"]
    )
    drawn = [sensor_for_sequence(mixed, np.random.default_rng([0, sequence])).name for sequence in range(11)]
    again = [sensor_for_sequence(mixed, np.random.default_rng([0, sequence])).name for sequence in range(11)]
    assert drawn == again
    assert set(drawn) <= set(mixed["choices"]) and len(set(drawn)) > 1
    with pytest.raises(ValueError, match="choices"):
        sensor_from_config(mixed)


def test_sensor_config_needs_one_elevation_description() -> None:
    config = {key: value for key, value in HDL64_CONFIG.items() if key != "blocks"}
    with pytest.raises(ValueError):
        sensor_from_config(config)
    explicit = sensor_from_config({**config, "elevations_deg": [1.0, 0.0, -1.0]})
    assert explicit.num_lasers == 3
    with pytest.raises(ValueError):
        sensor_from_config({**config, "elevations_deg": [-1.0, 0.0, 1.0]})


# ------------------------------------------------------------------------------------------------ scene


def test_scene_is_deterministic_varied_and_sane() -> None:
    scene = build_scene(seed=5, extent_m=150.0)
    same = build_scene(seed=5, extent_m=150.0)
    other = build_scene(seed=6, extent_m=150.0)
    assert all(
        np.array_equal(a.vertices, b.vertices) and np.array_equal(a.triangles, b.triangles)
        for a, b in zip(scene.meshes, same.meshes)
    )
    assert scene.num_triangles != other.num_triangles
    names = {MATERIALS[mesh.material].name for mesh in scene.meshes}
    assert {"asphalt", "concrete", "vegetation", "bark", "soil", "metal", "glass"} <= names
    for mesh in scene.meshes:
        assert mesh.vertices.dtype == np.float32 and mesh.triangles.dtype == np.int32
        assert mesh.triangles.min() >= 0 and mesh.triangles.max() < len(mesh.vertices)
    for node in range(len(scene.roads.nodes)):  # no dead ends
        assert len(scene.roads.incident_edges(node)) >= 2
    assert all(7.0 <= edge.width <= 12.0 for edge in scene.roads.edges)


def test_default_scene_size_and_terrain() -> None:
    scene = build_scene(seed=2)
    assert 200_000 <= scene.num_triangles <= 1_500_000
    xy = np.random.default_rng(0).uniform(-100.0, 100.0, size=(500, 2))
    slope = np.linalg.norm(scene.terrain.gradient_at(xy[:, 0], xy[:, 1]), axis=1)
    assert np.degrees(np.arctan(slope)).max() < 4.0  # gently uneven
    # The analytic gradient is the derivative of height_at.
    step = 1e-3
    numeric = (scene.height_at(xy[:, 0] + step, xy[:, 1]) - scene.height_at(xy[:, 0] - step, xy[:, 1])) / (
        2 * step
    )
    assert np.allclose(numeric, scene.terrain.gradient_at(xy[:, 0], xy[:, 1])[:, 0], atol=1e-6)


# ------------------------------------------------------------------------------------------------ drive


def test_drive_is_smooth_level_and_moving(default_scene_drive) -> None:
    scene, sensor, trajectory, timestamps, _, _ = default_scene_drive
    poses = trajectory.poses_at(timestamps)
    assert poses.shape == (len(timestamps), 4, 4)
    assert np.allclose(np.diff(timestamps), 0.1, atol=1e-3) and timestamps[0] == 0.0
    assert np.allclose(poses[:, :3, :3] @ poses[:, :3, :3].transpose(0, 2, 1), np.eye(3), atol=1e-9)
    speeds = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1) / np.diff(timestamps)
    assert speeds.max() <= 20.5
    assert np.abs(np.diff(speeds) / 0.1).max() < 4.0  # no jumps in speed
    tilt = np.degrees(np.arccos(np.clip(poses[:, 2, 2], -1.0, 1.0)))
    assert tilt.max() < 3.5
    height = poses[:, 2, 3] - scene.height_at(poses[:, 0, 3], poses[:, 1, 3])
    assert np.allclose(height, sensor.mount_height, atol=0.02)
    assert np.linalg.norm(poses[-1, :3, 3] - poses[0, :3, 3]) > 10.0  # a 10 m pair exists


# ------------------------------------------------------------------------------------------------ scans


def test_default_hdl64_scan_matches_kitti_density(default_scene_drive) -> None:
    _, sensor, trajectory, timestamps, raycasting_scene, albedo = default_scene_drive
    pose = trajectory.poses_at(timestamps[:1])[0]
    points = simulate_scan(raycasting_scene, albedo, sensor, pose, np.random.default_rng(0))
    assert points.dtype == np.float32 and points.shape[1] == 4
    assert 80_000 <= len(points) <= 130_000
    assert points[:, 3].min() >= 0.0 and points[:, 3].max() <= 1.0
    ranges = np.linalg.norm(points[:, :3], axis=1)
    assert ranges.min() >= sensor.min_range - 0.1 and ranges.max() <= sensor.max_range + 0.1
    # The road is about mount_height below the sensor.
    assert np.median(points[points[:, 2] < -1.0, 2]) == pytest.approx(-sensor.mount_height, abs=0.15)


def test_motion_skew_smears_moving_scans_only(default_scene_drive) -> None:
    _, sensor, trajectory, timestamps, raycasting_scene, albedo = default_scene_drive
    speeds = np.abs(np.interp(timestamps, trajectory.times, trajectory.speeds))
    moving = int(np.argmax(speeds))
    assert speeds[moving] > 3.0
    pose, end_pose = trajectory.poses_at(np.array([timestamps[moving], timestamps[moving] + 0.1]))
    plain = simulate_scan(raycasting_scene, albedo, sensor, pose, np.random.default_rng(1))
    skewed = simulate_scan(
        raycasting_scene, albedo, sensor, pose, np.random.default_rng(1), next_pose=end_pose
    )
    tree = o3d.geometry.KDTreeFlann(
        geometry=o3d.geometry.PointCloud(points=o3d.utility.Vector3dVector(plain[:, :3].astype(np.float64)))
    )
    # Columns fired late in the sweep see the scene from up to 0.1 s of travel further on, so their
    # points leave the unskewed scan; without the skew every point would be on it (gap 0).
    late = skewed[np.linspace(0, len(skewed) - 1, 400).astype(int)]
    gaps = [
        np.sqrt(tree.search_knn_vector_3d(query=point.astype(np.float64), knn=1)[2][0])
        for point in late[:, :3]
    ]
    assert np.max(gaps) > 0.05
    stationary = simulate_scan(
        raycasting_scene, albedo, sensor, pose, np.random.default_rng(1), next_pose=pose
    )
    assert stationary.shape == plain.shape and np.allclose(stationary, plain, atol=1e-5)


def test_scans_are_deterministic_per_rng(default_scene_drive) -> None:
    _, sensor, trajectory, timestamps, raycasting_scene, albedo = default_scene_drive
    pose = trajectory.poses_at(timestamps[5:6])[0]
    first = simulate_scan(raycasting_scene, albedo, sensor, pose, np.random.default_rng([1, 2, 3]))
    second = simulate_scan(raycasting_scene, albedo, sensor, pose, np.random.default_rng([1, 2, 3]))
    third = simulate_scan(raycasting_scene, albedo, sensor, pose, np.random.default_rng([1, 2, 4]))
    assert first.tobytes() == second.tobytes()
    assert first.tobytes() != third.tobytes()


# ------------------------------------------------------------------------------------------------ files


def test_camera_pose_convention_recovers_lidar_motion() -> None:
    rng = np.random.default_rng(0)
    lidar = np.stack(
        [make_transform(rotation_about_axes(*rng.normal(0, 0.3, 3)), rng.normal(0, 10, 3)) for _ in range(4)]
    )
    tr = make_transform(
        rotation_about_axes(0.01, -0.005, 0.002) @ np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]]),
        [0.0, -0.06, -0.3],
    )
    camera = lidar_poses_to_camera_poses(lidar, tr)
    assert np.allclose(camera[0], np.eye(4), atol=1e-12)
    for i, j in [(0, 1), (1, 3), (2, 0)]:
        assert np.allclose(invert(camera[i] @ tr) @ (camera[j] @ tr), invert(lidar[i]) @ lidar[j], atol=1e-9)


def test_files_follow_the_kitti_layout(dataset) -> None:
    root, summary = dataset
    assert summary["scans_written"] == 2 * FRAMES and summary["sequences_generated"] == [0, 1]
    for sequence in ("00", "01"):
        folder = root / "sequences" / sequence
        scans = sorted((folder / "velodyne").iterdir())
        assert [path.name for path in scans] == [f"{frame:06d}.bin" for frame in range(FRAMES)]
        assert all(path.stat().st_size % 16 == 0 and path.stat().st_size > 0 for path in scans)
        assert not list(folder.rglob("*.tmp"))
        poses = read_matrices(root / "poses" / f"{sequence}.txt")
        assert len(poses) == FRAMES and np.allclose(poses[0], np.eye(4), atol=1e-9)
        calib = read_calib(folder / "calib.txt")
        assert list(calib) == ["P0", "P1", "P2", "P3", "Tr"]
        assert all(len(values) == 12 for values in calib.values())
        tr = calib["Tr"].reshape(3, 4)
        assert not np.allclose(tr, np.eye(4)[:3])
        # KITTI's axis permutation, up to a fraction of a degree, and a translation of a few cm to 0.4 m.
        assert np.allclose(tr[:, :3], [[0, -1, 0], [0, 0, -1], [1, 0, 0]], atol=0.03)
        assert 0.02 < np.linalg.norm(tr[:, 3]) < 0.4
        lines = (folder / "times.txt").read_text().splitlines()
        assert len(lines) == FRAMES and all(re.fullmatch(r"\d\.\d{6}e[+-]\d{2}", line) for line in lines)
        assert np.allclose(np.diff(np.array(lines, dtype=float)), 0.1, atol=1e-3)
    manifest = json.loads((root / "dataset.json").read_text())
    assert manifest["settings"]["seed"] == 7
    assert all(
        entry["complete"] and entry["sensor"]["name"] == "hdl64" for entry in manifest["sequences"].values()
    )


def test_same_seed_same_bytes_other_seed_other_bytes(dataset, tmp_path: Path) -> None:
    root, _ = dataset
    again, other = tmp_path / "again", tmp_path / "other"
    generate_dataset(
        again, [1], FRAMES, seed=7, sensor_cfg=HDL64_CONFIG, scene_cfg=SMALL_SCENE, progress=False
    )
    generate_dataset(other, [1], 2, seed=8, sensor_cfg=HDL64_CONFIG, scene_cfg=SMALL_SCENE, progress=False)
    for relative in ["poses/01.txt", "sequences/01/calib.txt", "sequences/01/times.txt"] + [
        f"sequences/01/velodyne/{frame:06d}.bin" for frame in range(FRAMES)
    ]:
        assert (again / relative).read_bytes() == (root / relative).read_bytes(), relative
    assert (other / "sequences/01/velodyne/000000.bin").read_bytes() != (
        root / "sequences/01/velodyne/000000.bin"
    ).read_bytes()


def test_generation_resumes_only_what_is_missing(dataset, tmp_path: Path) -> None:
    source, _ = dataset
    root = tmp_path / "copy"
    shutil.copytree(source, root)
    untouched = root / "sequences/00/velodyne/000003.bin"
    stamp = untouched.stat().st_mtime_ns
    missing = root / "sequences/01/velodyne/000005.bin"
    expected = missing.read_bytes()
    missing.unlink()

    def run(**options) -> dict:
        return generate_dataset(
            root,
            [0, 1],
            FRAMES,
            seed=7,
            sensor_cfg=HDL64_CONFIG,
            scene_cfg=SMALL_SCENE,
            progress=False,
            **options,
        )

    summary = run()
    assert summary["sequences_generated"] == [1] and summary["sequences_skipped"] == [0]
    assert summary["scans_written"] == 1
    assert missing.read_bytes() == expected
    assert untouched.stat().st_mtime_ns == stamp

    manifest_path = root / "dataset.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["sequences"]["00"]["complete"] = False  # as if killed before the flag was set
    manifest_path.write_text(json.dumps(manifest))
    summary = run()
    assert summary["sequences_generated"] == [0] and summary["sequences_skipped"] == [1]
    assert json.loads(manifest_path.read_text())["sequences"]["00"]["complete"]
    assert untouched.stat().st_mtime_ns == stamp  # finished, not redone: the scans on disk are the same
    assert run()["scans_written"] == 0

    other_settings = {"sensor_cfg": HDL64_CONFIG, "scene_cfg": SMALL_SCENE, "progress": False}
    with pytest.raises(ValueError, match="overwrite"):
        generate_dataset(root, [0], 2, seed=9, **other_settings)
    generate_dataset(root, [0], 2, seed=9, overwrite=True, **other_settings)
    assert len(list((root / "sequences/00/velodyne").iterdir())) == 2
    assert not (root / "sequences/01").exists()  # made with the old settings, so removed
    assert list(json.loads(manifest_path.read_text())["sequences"]) == ["00"]


def test_consecutive_scans_agree_with_the_written_poses(dataset) -> None:
    """Read back through the KITTI reader, 20 random consecutive pairs: ICP started from the ground
    truth T_ij = inv(W_i) W_j barely moves, so scans and poses agree."""
    root, _ = dataset
    kitti = KittiOdometry(root)
    rng = np.random.default_rng(0)
    movements = []
    for _ in range(20):
        sequence = kitti[int(rng.integers(0, 2))]
        i = int(rng.integers(0, len(sequence) - 1))
        movements.append(
            icp_movement(
                sequence.read_scan(i + 1).xyz,
                sequence.read_scan(i).xyz,
                sequence.relative_transform(i, i + 1),
            )
        )
    translation, rotation = np.median(np.array(movements), axis=0)
    assert translation < 0.01 and rotation < 0.03, (translation, rotation)


def test_birds_eye_picture(dataset, tmp_path: Path) -> None:
    root, _ = dataset
    png = render_birds_eye(root, 0, tmp_path / "birdseye.png", scans=3)
    image = np.asarray(o3d.io.read_image(filename=str(png)))
    assert image.ndim == 3 and image.shape[2] == 3 and min(image.shape[:2]) > 100
    assert (image == 255).all(axis=2).any()  # the trajectory is drawn
    from dfgat.viz.birdseye import LINK_COLOUR

    assert not (image == LINK_COLOUR).all(axis=2).any()
    linked = render_birds_eye(root, 0, tmp_path / "linked.png", scans=3, links=[(9, 0)])
    assert (np.asarray(o3d.io.read_image(filename=str(linked))) == LINK_COLOUR).all(axis=2).sum() > 20


def test_a_street_of_facades_alone_has_no_trees_bushes_or_cars() -> None:
    """Densities and probabilities of 0 (the feature-poor drives of bench/loop_drive.py) leave the
    streets and buildings and place nothing else."""
    bare = build_scene(
        seed=5,
        extent_m=150.0,
        parked_car_probability=0.0,
        street_tree_probability=0.0,
        yard_tree_density_per_ha=0.0,
        bush_density_per_ha=0.0,
    )
    names = {MATERIALS[mesh.material].name for mesh in bare.meshes}
    assert {"asphalt", "concrete", "glass"} <= names and not {"vegetation", "bark"} & names
    assert bare.num_triangles < build_scene(seed=5, extent_m=150.0).num_triangles
