"""FPFH descriptors on Open3D; the RANSAC that matches them is in
`dfgat.geometry.registration`.

Normals are oriented towards the sensor (a LiDAR scan's origin) before FPFH: Open3D leaves their
signs arbitrary, FPFH depends on them, and on a scan turned to a new heading unoriented signs stop
agreeing. Every Open3D call uses keyword arguments: its positional API changed across releases.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from dfgat.geometry.registration import to_open3d

registration = o3d.pipelines.registration


def estimate_oriented_normals(
    cloud: o3d.geometry.PointCloud, radius: float, max_nn: int = 30, sensor_origin=(0.0, 0.0, 0.0)
) -> None:
    """Normals from a hybrid radius search, flipped to face `sensor_origin`; modifies `cloud`."""
    cloud.estimate_normals(search_param=o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
    cloud.orient_normals_towards_camera_location(camera_location=np.asarray(sensor_origin, dtype=np.float64))


def fpfh_features(
    xyz: np.ndarray,
    voxel_size: float,
    indices: np.ndarray | None = None,
    sensor_origin=(0.0, 0.0, 0.0),
) -> np.ndarray:
    """33-d FPFH of the points `indices` of `xyz` (default: every point).

    xyz: (N, 3) already voxelised at `voxel_size`, indices: (K,) -> (K, 33) float32. Normals with
    radius 2 voxels and 30 neighbours, oriented towards the sensor; FPFH with radius 5 voxels and
    100 neighbours.
    """
    cloud = to_open3d(xyz)
    estimate_oriented_normals(cloud, radius=2 * voxel_size, sensor_origin=sensor_origin)
    search = o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel_size, max_nn=100)
    if indices is None:
        feature = registration.compute_fpfh_feature(input=cloud, search_param=search)
    else:
        feature = registration.compute_fpfh_feature(
            input=cloud, search_param=search, indices=np.asarray(indices, dtype=np.int64).tolist()
        )
    return np.asarray(feature.data, dtype=np.float32).T
