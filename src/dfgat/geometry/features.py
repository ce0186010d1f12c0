"""FPFH descriptors and the FPFH + RANSAC baseline on Open3D (REFERENCE section 6). RANSAC over given
correspondences (the learned methods' pose) is dfgat's own, deterministic one: `geometry.ransac`.

Normals are oriented towards the sensor (a LiDAR scan's origin) before FPFH: Open3D leaves their
signs arbitrary, FPFH depends on them, and on a scan turned to a new heading unoriented signs stop
agreeing. Every Open3D call uses keyword arguments: its positional API changed across releases.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from dfgat.geometry.ransac import RansacResult
from dfgat.geometry.registration import to_open3d, voxel_downsample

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


def _ransac_settings(distance: float, max_iteration: int, confidence: float, seed: int | None) -> dict:
    """Open3D's RANSAC keyword arguments: point-to-point estimation from 3 samples,
    edge-length (0.9) and distance checkers, the convergence criteria. Seeds Open3D's generator."""
    if seed is not None:
        o3d.utility.random.seed(seed)
    return {
        "max_correspondence_distance": distance,
        "estimation_method": registration.TransformationEstimationPointToPoint(with_scaling=False),
        "ransac_n": 3,
        "checkers": [
            registration.CorrespondenceCheckerBasedOnEdgeLength(similarity_threshold=0.9),
            registration.CorrespondenceCheckerBasedOnDistance(distance_threshold=distance),
        ],
        "criteria": registration.RANSACConvergenceCriteria(
            max_iteration=max_iteration, confidence=confidence
        ),
    }


def _result(result, num_correspondences: int) -> RansacResult:
    return RansacResult(
        np.asarray(result.transformation).copy(),
        float(result.fitness),
        float(result.inlier_rmse),
        num_correspondences,
    )


def fpfh_ransac(
    src_xyz: np.ndarray,
    ref_xyz: np.ndarray,
    voxel_size: float = 0.3,
    max_iteration: int = 100_000,
    confidence: float = 0.999,
    seed: int | None = 0,
) -> RansacResult:
    """The FPFH + RANSAC baseline: voxelise, oriented normals, FPFH, mutual-filtered RANSAC.

    src_xyz: (N, 3), ref_xyz: (M, 3) raw scans in their own sensor frames -> src -> ref transform.
    """
    downs = [voxel_downsample(xyz, voxel_size) for xyz in (src_xyz, ref_xyz)]
    features = [fpfh_features(down, voxel_size) for down in downs]
    return ransac_on_features(*downs, *features, voxel_size, max_iteration, confidence, seed)


def ransac_on_features(
    src_xyz: np.ndarray,
    ref_xyz: np.ndarray,
    src_features: np.ndarray,
    ref_features: np.ndarray,
    voxel_size: float = 0.3,
    max_iteration: int = 100_000,
    confidence: float = 0.999,
    seed: int | None = 0,
) -> RansacResult:
    """Open3D's feature-matching RANSAC with REFERENCE 6's settings (mutual filter, 1.5 voxels).

    src_xyz: (N, 3), ref_xyz: (M, 3) voxelised, src_features: (N, F), ref_features: (M, F)."""
    wrapped = []
    for feature_rows in (src_features, ref_features):
        feature = registration.Feature()
        feature.data = np.asarray(feature_rows, dtype=np.float64).T
        wrapped.append(feature)
    result = registration.registration_ransac_based_on_feature_matching(
        source=to_open3d(src_xyz),
        target=to_open3d(ref_xyz),
        source_feature=wrapped[0],
        target_feature=wrapped[1],
        mutual_filter=True,
        **_ransac_settings(1.5 * voxel_size, max_iteration, confidence, seed),
    )
    return _result(result, len(result.correspondence_set))
