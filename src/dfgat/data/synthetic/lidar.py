"""A LiDAR scan of a scene (any pattern of `sensors.SCAN_PATTERNS`), ray cast with Open3D (Embree): ranges, noise, dropout, reflectance.

Build the `RaycastingScene` once per sequence with `build_raycasting_scene` (its BVH costs about as
much as a few scans) and call `simulate_scan` for every frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation

from dfgat.data.synthetic.meshes import MATERIALS, MaterialMesh
from dfgat.data.synthetic.rays import ray_directions
from dfgat.data.synthetic.sensors import SensorModel

REFLECTANCE_NOISE_STD = 0.02


def build_raycasting_scene(
    meshes: Sequence[MaterialMesh],
) -> tuple[o3d.t.geometry.RaycastingScene, np.ndarray]:
    """One geometry per material mesh -> (the scene, albedo per geometry id (G,) float32)."""
    raycasting_scene = o3d.t.geometry.RaycastingScene()
    albedo = np.zeros(len(meshes), dtype=np.float32)
    for mesh in meshes:
        geometry_id = raycasting_scene.add_triangles(
            vertex_positions=o3d.core.Tensor(np_array=np.ascontiguousarray(mesh.vertices, dtype=np.float32)),
            triangle_indices=o3d.core.Tensor(np_array=np.ascontiguousarray(mesh.triangles, dtype=np.uint32)),
        )
        albedo[geometry_id] = MATERIALS[mesh.material].albedo
    return raycasting_scene, albedo


def _column_motion(pose: np.ndarray, next_pose: np.ndarray, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """The sensor's motion during the sweep, per column, relative to `pose`:
    -> rotations (C, 3, 3), translations (C, 3) with column c at fraction c / C of the way to next_pose."""
    relative = np.linalg.inv(pose) @ next_pose
    fractions = np.arange(columns) / columns
    rotvec = Rotation.from_matrix(relative[:3, :3]).as_rotvec()
    # slerp from the identity to the relative rotation, lerp of the position.
    rotations = Rotation.from_rotvec(fractions[:, None] * rotvec[None, :]).as_matrix()
    translations = fractions[:, None] * relative[:3, 3][None, :]
    return rotations, translations


def simulate_scan(
    raycasting_scene: o3d.t.geometry.RaycastingScene,
    material_albedo_per_geometry: np.ndarray,
    sensor: SensorModel,
    pose: np.ndarray,
    rng: np.random.Generator,
    next_pose: np.ndarray | None = None,
    start_s: float = 0.0,
) -> np.ndarray:
    """One frame (a spinning sensor's 360-degree turn) from the sensor->scene `pose` (4, 4) -> points
    (N, 4) float32 [x, y, z, reflectance] in the sensor frame of `pose`, ring by ring (top laser or grid
    row first), each ring in firing order (a rosette's one ring: its points as the beam traced them).

    With `next_pose` (the pose at the end of the frame, sensor.frame_period_s later) every column is
    fired from the pose interpolated at its time and the hits are still written in the frame of `pose`:
    the smear of an un-deskewed scan. Without it, all columns fire from `pose` (a deskewed scan, as
    KITTI's are). `start_s`: the frame's time, where a rosette's prisms stand (see `ray_directions`).
    """
    directions = ray_directions(sensor, start_s)  # (C, L, 3) in the sensor frame
    columns, lasers = directions.shape[:2]
    if next_pose is None:
        column_rotations = np.broadcast_to(np.eye(3), (columns, 3, 3))
        column_translations = np.zeros((columns, 3))
    else:
        column_rotations, column_translations = _column_motion(pose, next_pose, columns)
    # Ray directions in the frame of `pose`, then in the scene.
    local_directions = np.einsum("cij,clj->cli", column_rotations, directions)
    world_directions = local_directions @ pose[:3, :3].T
    world_origins = column_translations @ pose[:3, :3].T + pose[:3, 3]
    rays = np.empty((columns, lasers, 6), dtype=np.float32)
    rays[..., :3] = world_origins[:, None, :]
    rays[..., 3:] = world_directions
    # Ring-major order, as KITTI's files are.
    rays = np.ascontiguousarray(rays.transpose(1, 0, 2).reshape(-1, 6))
    hits = raycasting_scene.cast_rays(rays=o3d.core.Tensor(np_array=rays))
    true_range = hits["t_hit"].numpy()
    geometry_ids = hits["geometry_ids"].numpy()
    normals = hits["primitive_normals"].numpy()

    # Noise for every ray, hit or not, so the random stream does not depend on the scene.
    count = len(rays)
    range_noise = rng.normal(0.0, sensor.range_noise_std, size=count)
    lost = rng.random(size=count) < sensor.dropout
    reflectance_noise = rng.normal(0.0, REFLECTANCE_NOISE_STD, size=count)

    keep = (
        np.isfinite(true_range) & (true_range >= sensor.min_range) & (true_range <= sensor.max_range) & ~lost
    )
    measured_range = (true_range[keep] + range_noise[keep]).astype(np.float64)
    column_index = np.tile(np.arange(columns), lasers)[keep]
    ray_local = local_directions.transpose(1, 0, 2).reshape(-1, 3)[keep]
    points = ray_local * measured_range[:, None] + column_translations[column_index]

    incidence = np.abs(np.einsum("nd,nd->n", normals[keep], rays[keep, 3:]))
    albedo = material_albedo_per_geometry[geometry_ids[keep]]
    # mostly albedo, partly incidence: calibrated sensors like KITTI's report reflectance that varies
    # far less with the angle than a pure cosine would (real median about 0.3)
    reflectance = np.clip(albedo * (0.4 + 0.6 * incidence) + reflectance_noise[keep], 0.0, 1.0)
    return np.concatenate([points, reflectance[:, None]], axis=1).astype(np.float32)
