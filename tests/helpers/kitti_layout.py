"""Write small KITTI-layout datasets by hand, for tests of the readers and the pair builder."""

from pathlib import Path

import numpy as np

from dfgat.geometry.se3 import apply, invert, make_transform, rotation_about_axes

# velodyne -> cam0 as KITTI mounts it: x_cam = -y_velo, y_cam = -z_velo, z_cam = x_velo, plus an offset
TR = make_transform(
    np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    @ rotation_about_axes(0.004, -0.003, 0.002),
    np.array([-0.012, -0.054, -0.292]),
)


def row12(transform: np.ndarray) -> str:
    return " ".join(f"{v:.12e}" for v in transform[:3, :4].reshape(-1))


def write_sequence(
    root: Path,
    sequence: int,
    world_points: np.ndarray,
    lidar_poses: np.ndarray,
    max_range: float = 60.0,
    field_of_view_deg: float = 360.0,
) -> None:
    """Scans of `world_points` seen from each LiDAR pose (sensor -> world) within `max_range` m and a
    horizontal `field_of_view_deg` about the sensor's x axis (a forward-looking sensor below 360),
    with KITTI's files."""
    directory = root / "sequences" / f"{sequence:02d}"
    (directory / "velodyne").mkdir(parents=True, exist_ok=True)
    (root / "poses").mkdir(parents=True, exist_ok=True)
    for frame, pose in enumerate(lidar_poses):
        local = apply(invert(pose), world_points)
        bearing = np.degrees(np.abs(np.arctan2(local[:, 1], local[:, 0])))
        near = (np.linalg.norm(local, axis=1) < max_range) & (bearing <= field_of_view_deg / 2.0)
        rows = np.hstack([local[near], np.full((near.sum(), 1), 0.5)]).astype(np.float32)
        rows.tofile(directory / "velodyne" / f"{frame:06d}.bin")
    (directory / "calib.txt").write_text(
        "".join(f"P{k}: {row12(np.eye(4))}\n" for k in range(4)) + f"Tr: {row12(TR)}\n"
    )
    (directory / "times.txt").write_text("".join(f"{0.1 * f:.6e}\n" for f in range(len(lidar_poses))))
    cam0_poses = [TR @ invert(lidar_poses[0]) @ pose @ invert(TR) for pose in lidar_poses]
    (root / "poses" / f"{sequence:02d}.txt").write_text("".join(row12(p) + "\n" for p in cam0_poses))


def straight_drive(num_frames: int, step: float, yaw_rate: float = 0.01) -> np.ndarray:
    """(F, 4, 4) LiDAR poses along a gently curving road, `step` metres a frame."""
    poses, position, yaw = [], np.array([5.0, -3.0, 1.73]), 0.3
    for _ in range(num_frames):
        poses.append(make_transform(rotation_about_axes(0.002, -0.003, yaw), position.copy()))
        position = position + step * np.array([np.cos(yaw), np.sin(yaw), 0.0])
        yaw += yaw_rate
    return np.stack(poses)


# one sequence split three ways, partners within 4 m: pairs for the backbone and joint module tests
TINY_PROTOCOL = {
    "name": "tiny",
    "splits": {"train": [0], "val": [0], "test": [0]},
    "partner": "random_within",
    "min_distance": 0.0,
    "max_distance": 4.0,
    "hop": True,
    "icp": {"enabled": False},
}


def tiny_pair_datamodule(
    tmp_path: Path,
    protocol: dict,
    voxel_size: float = 0.3,
    num_levels: int = 3,
    max_neighbors: int | list[int] = 24,
    num_frames: int = 10,
    num_points: int = 12000,
    **datamodule_options,
):
    """A straight drive of `num_frames` scans through `num_points` random points (each scan sees
    nearly all), its pair lists by `protocol` (ICP off for speed), and the backbone's
    KittiPairDataModule on them (`datamodule_options`: its other arguments)."""
    from dfgat.data.pairs import PairProtocol, build_pair_lists
    from dfgat.lit.datamodules import KittiPairDataModule

    world = np.random.default_rng(0).uniform([-30, -30, -2], [40, 40, 6], size=(num_points, 3))
    write_sequence(tmp_path / "kitti", 0, world, straight_drive(num_frames, step=1.0))
    build_pair_lists(
        tmp_path / "kitti",
        PairProtocol.from_config(protocol),
        tmp_path / "pairs",
        num_workers=1,
        progress=False,
    )
    pyramid = {"first_voxel_size": voxel_size, "num_levels": num_levels, "max_neighbors": max_neighbors}
    return KittiPairDataModule(
        tmp_path / "kitti",
        tmp_path / "pairs",
        protocol,
        voxel_size=voxel_size,
        pyramid=pyramid,
        **datamodule_options,
    )
