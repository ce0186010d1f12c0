"""Write a synthetic LiDAR dataset in exactly the KITTI odometry layout.

    root/dataset.json                           settings, sensor per sequence, a `complete` flag each
    root/poses/XX.txt                           3x4 row-major cam0(i) -> cam0(0), one row per frame
    root/sequences/XX/calib.txt                 P0..P3 (3x4 camera matrices) and Tr (velodyne -> cam0)
    root/sequences/XX/times.txt                 one timestamp per frame, seconds
    root/sequences/XX/velodyne/NNNNNN.bin       float32 rows x, y, z, reflectance (sensor frame)

Each sequence is its own procedural scene and drive, seeded by (seed, sequence); each frame's noise by
(seed, sequence, frame), so the same seed gives byte-identical files and an interrupted run resumes
where it stopped: every file is written to a temporary name and renamed, so none is ever half there.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from dfgat.data.folder_lock import holds_folder_lock
from dfgat.data.kitti import write_calibration, write_poses, write_times
from dfgat.data.synthetic.indoor import build_indoor_scene
from dfgat.data.synthetic.layout import Scene
from dfgat.data.synthetic.lidar import build_raycasting_scene, simulate_scan
from dfgat.data.synthetic.rays import mount_rotation
from dfgat.data.synthetic.scene import build_scene
from dfgat.data.synthetic.sensors import (
    randomize_sensor,
    sensor_for_sequence,
    sensor_record,
    with_presets,
)
from dfgat.data.synthetic.trajectory import ROUTES, frame_timestamps, plan_trajectory
from dfgat.files.atomic import atomic_write_bytes, atomic_write_text
from dfgat.files.settings import SettingsMismatchError, describe_differences, settings_differences
from dfgat.geometry.se3 import invert, make_transform, rotation_about_axes

GENERATOR_VERSION = 1
DEFAULT_EXTENT_M = 300.0
# the sensor randomisation's stream: four seed words, never equal to a frame's [seed, sequence, frame]
RANDOMIZE_STREAM = (0, 1)
MANIFEST_NAME = "dataset.json"

# KITTI's cameras look along the LiDAR's x axis: x_cam = -y_velo, y_cam = -z_velo, z_cam = x_velo.
VELODYNE_TO_CAMERA_AXES = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def velodyne_to_camera(rng: np.random.Generator) -> np.ndarray:
    """A KITTI-like Tr (4, 4): the axis permutation, a calibration rotation of a fraction of a degree,
    and the LiDAR sitting a few cm left of and about 0.3 m behind camera 0."""
    small = rotation_about_axes(*np.radians(np.clip(rng.normal(0.0, 0.3, size=3), -0.8, 0.8)))
    translation = np.array([-0.01, -0.06, -0.28]) + rng.normal(0.0, 0.02, size=3)
    return make_transform(VELODYNE_TO_CAMERA_AXES @ small, translation)


def camera_matrices(rng: np.random.Generator) -> list[np.ndarray]:
    """P0..P3 (3, 4) like KITTI's rectified stereo rigs: grey pair 0.54 m apart, colour pair beside it."""
    focal = rng.uniform(700.0, 720.0)
    intrinsics = np.array(
        [[focal, 0.0, rng.uniform(600.0, 610.0)], [0.0, focal, rng.uniform(172.0, 186.0)], [0.0, 0.0, 1.0]]
    )
    baseline = rng.uniform(0.532, 0.540)
    # The last column is K t for each camera's offset t from camera 0 (x right, y down, z forward).
    offsets = [
        np.zeros(3),
        np.array([-baseline, 0.0, 0.0]),
        np.array([0.06, -0.0002, 0.0045]) + rng.normal(0.0, 0.0005, 3),
        np.array([-0.47, 0.003, 0.0046]) + rng.normal(0.0, 0.0005, 3),
    ]
    return [np.concatenate([intrinsics, (intrinsics @ offset)[:, None]], axis=1) for offset in offsets]


def lidar_poses_to_camera_poses(lidar_poses: np.ndarray, tr: np.ndarray) -> np.ndarray:
    """Sensor->scene poses L_i (N, 4, 4) -> KITTI poses P_i = Tr inv(L_0) L_i inv(Tr) (N, 4, 4),
    cam0 of frame i into cam0 of frame 0, so that inv(P_i Tr) (P_j Tr) = inv(L_i) L_j."""
    first_inverse = invert(lidar_poses[0])
    tr_inverse = invert(tr)
    camera_poses = np.stack([tr @ first_inverse @ pose @ tr_inverse for pose in lidar_poses])
    camera_poses[0] = np.eye(4)  # exactly, rather than up to rounding
    return camera_poses


def _plain(value: Any) -> Any:
    """Config objects (OmegaConf's included) -> JSON-ready dicts, lists and numbers."""
    if isinstance(value, Mapping):
        return {str(key): _plain(item) for key, item in value.items()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Sequence) and not isinstance(value, (str, bytes)):
        return [_plain(item) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _load_manifest(path: Path) -> dict[str, Any] | None:
    if not path.exists():
        return None
    return json.loads(path.read_text())


def _save_manifest(path: Path, manifest: dict[str, Any]) -> None:
    atomic_write_text(path, json.dumps(manifest, indent=2, sort_keys=True) + "\n")


def _sequence_name(sequence: int) -> str:
    return f"{sequence:02d}"


def _remove_sequence(root: Path, name: str) -> None:
    shutil.rmtree(root / "sequences" / name, ignore_errors=True)
    (root / "poses" / f"{name}.txt").unlink(missing_ok=True)


def _is_complete(root: Path, name: str, entry: dict[str, Any] | None, frames: int) -> bool:
    if not entry or not entry.get("complete") or entry.get("frames") != frames:
        return False
    folder = root / "sequences" / name
    scans = len(list((folder / "velodyne").glob("*.bin")))
    files = [folder / "calib.txt", folder / "times.txt", root / "poses" / f"{name}.txt"]
    return scans == frames and all(path.exists() for path in files)


def check_generation_request(
    sequences: Sequence[Any],
    frames_per_sequence: Any,
    indoor_sequences: Sequence[Any] = (),
    keys: Mapping[str, str] | None = None,
) -> None:
    """ValueError naming the setting (by `keys`: argument name -> the name the user gave it, e.g.
    a config key) unless the request is one the generator can write: sequence numbers 0-99 without
    repeats, at least one of them, and a whole number of frames >= 1. Checked before anything is
    written (a bad count used to leave a manifest recording it, a bad number its folder)."""
    keys = {
        "sequences": "sequences",
        "frames_per_sequence": "frames_per_sequence",
        "indoor_sequences": "indoor_sequences",
        **dict(keys or {}),
    }

    def whole(value: Any) -> bool:
        return isinstance(value, int) and not isinstance(value, bool)

    if not whole(frames_per_sequence) or frames_per_sequence < 1:
        raise ValueError(
            f"{keys['frames_per_sequence']}={frames_per_sequence!r}: expected a whole number of scans >= 1"
        )
    for name, numbers in (("sequences", list(sequences)), ("indoor_sequences", list(indoor_sequences))):
        wrong = [n for n in numbers if not whole(n) or not 0 <= n <= MAX_SEQUENCE]
        if wrong:
            raise ValueError(
                f"{keys[name]}={numbers}: {wrong[0]!r} is not a sequence number; expected whole numbers "
                f"0-{MAX_SEQUENCE} (the KITTI layout's two-digit folders)"
            )
        if len(set(numbers)) != len(numbers):
            raise ValueError(f"{keys[name]}={numbers}: a sequence is named twice")
    if not list(sequences):
        raise ValueError(f"{keys['sequences']}=[]: expected at least one sequence number")


# the KITTI odometry layout names its sequences with two digits
MAX_SEQUENCE = 99


@holds_folder_lock("root", "dfgat-synth")
def generate_dataset(
    root: Path,
    sequences: list[int],
    frames_per_sequence: int,
    seed: int,
    sensor_cfg: Mapping[str, Any],
    scene_cfg: Mapping[str, Any] | None = None,
    motion_skew: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    indoor_sequences: Sequence[int] = (),
    indoor_scene_cfg: Mapping[str, Any] | None = None,
    route: str = "random",
) -> dict[str, Any]:
    """Generate (or finish) the sequences under `root`; complete sequences are left untouched.

    sensor_cfg: a sensor mapping (`conf/sensor/*.yaml`); one with `choices` draws a sensor per sequence.
    scene_cfg: keyword arguments of `build_scene` (`extent_m` included, default 300 m).
    route: how the street drives are routed (`trajectory.ROUTES`: a random walk, or out and back, or
    round a circuit, for drives that come back to where they were).
    indoor_sequences: sequences whose scene is an indoor storey (`indoor.build_indoor_scene`, keyword
    arguments `indoor_scene_cfg`), scanned by a sensor of the sensor config's `indoor_choices` if any.
    overwrite: regenerate the requested sequences from scratch; needed when `root` holds a dataset made
    with other settings (its sequences are then removed).
    Holds the root's folder lock meanwhile (a second writer fails fast by name).
    Returns a summary: scans written, seconds, scans per second, points per scan, sequences done/skipped.
    """
    check_generation_request(sequences, frames_per_sequence, indoor_sequences)
    root = Path(root)
    sensor_cfg = with_presets(_plain(sensor_cfg))  # the manifest names every sensor it can draw
    scene_kwargs = {"extent_m": DEFAULT_EXTENT_M, **_plain(scene_cfg or {})}
    settings = {
        "generator": "dfgat.data.synthetic",
        "version": GENERATOR_VERSION,
        "seed": int(seed),
        "frames_per_sequence": int(frames_per_sequence),
        "sensor": _plain(sensor_cfg),
        "scene": scene_kwargs,
        "motion_skew": bool(motion_skew),
    }
    if route not in ROUTES:
        raise ValueError(f"data.generator.route={route!r}: expected one of {', '.join(ROUTES)}")
    if route != "random":  # only then, so that earlier datasets keep their settings
        settings["route"] = route
    indoor = sorted(int(sequence) for sequence in indoor_sequences)
    if indoor:  # only then, so that the manifests of street-only datasets keep their settings
        settings["indoor"] = {"sequences": indoor, "scene": _plain(indoor_scene_cfg or {})}
    manifest_path = root / MANIFEST_NAME
    manifest = _load_manifest(manifest_path)
    if manifest is not None and manifest.get("settings") != settings:
        if not overwrite:  # the policy: refuse (scans are costly and another run's data is not ours)
            differences = settings_differences(manifest.get("settings") or {}, settings)
            raise SettingsMismatchError(
                f"{root} holds a dataset generated with other settings ({describe_differences(differences)}); "
                "pass overwrite=True (dfgat-synth overwrite=true) to replace it, or write elsewhere"
            )
        for name in manifest.get("sequences", {}):
            _remove_sequence(root, name)
        manifest = None
    if manifest is None:
        manifest = {"format": "KITTI odometry", "settings": settings, "sequences": {}}
    root.mkdir(parents=True, exist_ok=True)
    (root / "poses").mkdir(exist_ok=True)
    _save_manifest(manifest_path, manifest)

    started = time.perf_counter()
    points_per_scan: list[int] = []
    generated, skipped = [], []
    for sequence in sequences:
        name = _sequence_name(sequence)
        if not overwrite and _is_complete(root, name, manifest["sequences"].get(name), frames_per_sequence):
            skipped.append(sequence)
            continue
        if overwrite or name not in manifest["sequences"]:
            # Files the manifest does not vouch for may come from other settings: start clean.
            _remove_sequence(root, name)
        points_per_scan += _generate_sequence(
            root,
            sequence,
            frames_per_sequence,
            seed,
            sensor_cfg,
            settings["indoor"]["scene"] if sequence in indoor else scene_kwargs,
            motion_skew,
            manifest,
            progress,
            layout="indoor" if sequence in indoor else "street",
            route=route,
        )
        _save_manifest(manifest_path, manifest)
        generated.append(sequence)
    seconds = time.perf_counter() - started
    counts = np.array(points_per_scan)
    return {
        "root": str(root),
        "scans_written": len(points_per_scan),
        "seconds": seconds,
        "scans_per_second": len(points_per_scan) / seconds if seconds > 0 else 0.0,
        "points_per_scan": (
            {"min": int(counts.min()), "mean": float(counts.mean()), "max": int(counts.max())}
            if len(counts)
            else None
        ),
        "sequences_generated": generated,
        "sequences_skipped": skipped,
    }


def _generate_sequence(
    root: Path,
    sequence: int,
    frames: int,
    seed: int,
    sensor_cfg: Mapping[str, Any],
    scene_kwargs: dict[str, Any],
    motion_skew: bool,
    manifest: dict[str, Any],
    progress: bool,
    layout: str = "street",
    route: str = "random",
) -> list[int]:
    """Write one sequence, keeping scans already on disk (they are byte-identical to what would be
    written). Marks it complete in `manifest`. Returns the point counts of the scans written."""
    name = _sequence_name(sequence)
    folder = root / "sequences" / name
    velodyne = folder / "velodyne"
    velodyne.mkdir(parents=True, exist_ok=True)
    for leftover in velodyne.glob(".*.tmp"):  # from a run killed mid-write
        leftover.unlink()

    # Every sequence-level draw comes from this one stream, in a fixed order.
    sequence_rng = np.random.default_rng([seed, sequence])
    sensor = sensor_for_sequence(sensor_cfg, sequence_rng, layout=layout, sequence=sequence)
    # its own stream, so a dataset without randomisation keeps every other draw (and its bytes)
    sensor = randomize_sensor(
        sensor, sensor_cfg.get("randomize"), np.random.default_rng([seed, sequence, *RANDOMIZE_STREAM])
    )
    scene_seed = int(sequence_rng.integers(2**63))
    tr = velodyne_to_camera(sequence_rng)
    cameras = camera_matrices(sequence_rng)
    drive_rng = np.random.default_rng(sequence_rng.integers(2**63))

    scene: Scene = (build_indoor_scene if layout == "indoor" else build_scene)(scene_seed, **scene_kwargs)
    # a frame is a spinning head's turn or a grid's readout (0.1 s), or a rosette's integration time
    period = sensor.frame_period_s
    timestamps = frame_timestamps(frames, drive_rng, period_s=period)
    trajectory = plan_trajectory(
        scene,
        float(timestamps[-1]) + period,
        sensor.mount_height,
        drive_rng,
        route_kind=route if layout == "street" else "random",
    )
    # a tilted head: the sensor frame turns on its mount, so the written poses are the tilted ones
    tilt = mount_rotation(sensor)
    poses = trajectory.poses_at(timestamps) @ tilt
    sweep_end_poses = trajectory.poses_at(timestamps + period) @ tilt if motion_skew else None

    manifest["sequences"][name] = {
        "sensor": sensor_record(sensor),
        "layout": layout,
        "scene_seed": scene_seed,
        "scene_triangles": scene.num_triangles,
        "frames": frames,
        "path_length_m": float(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1).sum()),
        "complete": False,
    }
    _save_manifest(root / MANIFEST_NAME, manifest)
    write_calibration(folder / "calib.txt", cameras, tr)
    write_times(folder / "times.txt", timestamps)
    write_poses(root / "poses" / f"{name}.txt", lidar_poses_to_camera_poses(poses, tr))

    raycasting_scene, albedo = build_raycasting_scene(scene.meshes)
    counts = []
    frame_range = tqdm(
        range(frames), desc=f"sequence {name} ({sensor.name})", unit="scan", disable=not progress, leave=False
    )
    for frame in frame_range:
        path = velodyne / f"{frame:06d}.bin"
        if path.exists():
            continue
        points = simulate_scan(
            raycasting_scene,
            albedo,
            sensor,
            poses[frame],
            np.random.default_rng([seed, sequence, frame]),
            next_pose=None if sweep_end_poses is None else sweep_end_poses[frame],
            start_s=float(timestamps[frame]),  # a rosette's pattern goes on from frame to frame
        )
        atomic_write_bytes(path, points.astype("<f4").tobytes())
        counts.append(len(points))
    manifest["sequences"][name]["complete"] = True
    return counts
