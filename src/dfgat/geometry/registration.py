"""Poses from two clouds: ICP refinement, overlap, weighted Kabsch and Open3D's feature-matching RANSAC
(the FPFH baseline), with Open3D called with keyword arguments only (its positional API changed across
releases). RANSAC over given correspondences is dfgat's own deterministic one: `geometry.ransac`."""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from dfgat.geometry.ransac import RansacResult, batched_kabsch
from dfgat.geometry.se3 import apply

if TYPE_CHECKING:
    import open3d


def _open3d() -> ModuleType:
    """Open3D, imported where it is called: the datasets import this module, and training on scans
    voxelised beforehand (datamodule.voxel_size=0, scripts/gpu_check.sh on an image without Open3D)
    never calls it."""
    import open3d

    return open3d


def _registration() -> ModuleType:
    return _open3d().pipelines.registration


def to_open3d(xyz: np.ndarray) -> open3d.geometry.PointCloud:
    """xyz: (N, 3) -> a legacy Open3D cloud (float64 inside)."""
    cloud = _open3d().geometry.PointCloud()
    cloud.points = _open3d().utility.Vector3dVector(np.asarray(xyz, dtype=np.float64))
    return cloud


def voxel_downsample(xyz: np.ndarray, voxel_size: float) -> np.ndarray:
    """xyz: (N, 3) -> (V, 3) float32, one point (the centroid) per occupied voxel."""
    if voxel_size <= 0:
        return np.asarray(xyz, dtype=np.float32)
    cloud = to_open3d(xyz).voxel_down_sample(voxel_size=voxel_size)
    return np.asarray(cloud.points, dtype=np.float32)


@dataclass
class IcpResult:
    transformation: np.ndarray  # (4, 4) maps source points into the target frame
    fitness: float  # fraction of source points with a correspondence
    inlier_rmse: float  # metres


def _estimate_normals(cloud: open3d.geometry.PointCloud, voxel_size: float) -> open3d.geometry.PointCloud:
    """Point-to-plane ICP's normals, in place: a hybrid radius search of 3 voxels (at least 0.3 m),
    30 neighbours at most. Returns the cloud."""
    radius = max(3.0 * voxel_size, 0.3)
    cloud.estimate_normals(search_param=_open3d().geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=30))
    return cloud


def icp_cloud(xyz: np.ndarray, voxel_size: float, normals: bool) -> open3d.geometry.PointCloud:
    """xyz (N, 3) as `icp` prepares it: voxelised at `voxel_size`, with point-to-plane's normals
    when `normals` (a target's; a source's are never read). For a caller that refines many pairs
    of the same scans (a drive's edges) and prepares each scan once."""
    cloud = to_open3d(voxel_downsample(xyz, voxel_size))
    return _estimate_normals(cloud, voxel_size) if normals else cloud


def icp(
    source_xyz: np.ndarray,
    target_xyz: np.ndarray,
    init: np.ndarray,
    max_correspondence_distance: float = 0.2,
    max_iteration: int = 200,
    voxel_size: float = 0.0,
    method: str = "point_to_point",
    relative_fitness: float = 1e-6,
    relative_rmse: float = 1e-6,
    deterministic: bool = False,
    clouds: tuple[open3d.geometry.PointCloud, open3d.geometry.PointCloud] | None = None,
) -> IcpResult:
    """Refine `init` (source -> target, (4, 4)) with Open3D ICP on optionally voxelised clouds.

    method: 'point_to_point' or 'point_to_plane' (the target's normals from a hybrid radius search,
    3 voxels or 0.3 m). deterministic: point-to-plane by `deterministic_point_to_plane_icp` instead
    (the same result bit for bit on every run and thread count, where Open3D's parallel sums vary in
    the last bits). clouds: the (source, target) already prepared by `icp_cloud` at `voxel_size`
    (the target with normals for point-to-plane), in place of the arrays (not with `deterministic`).
    """
    if deterministic:
        if method != "point_to_plane":
            raise ValueError(f"deterministic ICP is point-to-plane; got method={method!r}")
        return deterministic_point_to_plane_icp(
            source_xyz,
            target_xyz,
            init,
            max_correspondence_distance,
            max_iteration,
            voxel_size,
            relative_fitness,
            relative_rmse,
        )
    if clouds is None:
        source = icp_cloud(source_xyz, voxel_size, normals=False)
        target = icp_cloud(target_xyz, voxel_size, normals=method == "point_to_plane")
    else:
        source, target = clouds
    if method == "point_to_point":
        estimation = _registration().TransformationEstimationPointToPoint(with_scaling=False)
    elif method == "point_to_plane":
        if not target.has_normals():
            raise ValueError("point-to-plane ICP needs the target's normals: icp_cloud(..., normals=True)")
        estimation = _registration().TransformationEstimationPointToPlane()
    else:
        raise ValueError(f"icp method {method!r}: expected 'point_to_point' or 'point_to_plane'")
    result = _registration().registration_icp(
        source=source,
        target=target,
        max_correspondence_distance=max_correspondence_distance,
        init=np.asarray(init, dtype=np.float64),
        estimation_method=estimation,
        criteria=_registration().ICPConvergenceCriteria(
            relative_fitness=relative_fitness, relative_rmse=relative_rmse, max_iteration=max_iteration
        ),
    )
    return IcpResult(
        transformation=np.asarray(result.transformation).copy(),
        fitness=float(result.fitness),
        inlier_rmse=float(result.inlier_rmse),
    )


# the grid the start pose of a deterministic ICP is rounded to: far below ICP's accuracy, far above
# the last-bit differences of float32 network sums that follow the thread count (about 1e-9)
START_POSE_DECIMALS = 7


def _rotation_from_vector(omega: np.ndarray) -> np.ndarray:
    """Rodrigues: a rotation vector (3,) -> (3, 3)."""
    angle = float(np.sqrt(np.einsum("i,i->", omega, omega)))
    if angle < 1e-15:
        return np.eye(3)
    k = omega / angle
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * cross + (1.0 - np.cos(angle)) * np.einsum("ij,jk->ik", cross, cross)


def _orthonormal(transform: np.ndarray) -> np.ndarray:
    """The start pose rounded to START_POSE_DECIMALS with its rotation made orthonormal again (SVD)."""
    rounded = np.round(np.asarray(transform, dtype=np.float64), START_POSE_DECIMALS)
    u, _, vt = np.linalg.svd(rounded[:3, :3])
    rotation = np.einsum("ij,jk->ik", u, vt)
    if np.linalg.det(rotation) < 0:
        u[:, -1] *= -1
        rotation = np.einsum("ij,jk->ik", u, vt)
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rotation, rounded[:3, 3]
    return out


def deterministic_point_to_plane_icp(
    source_xyz: np.ndarray,
    target_xyz: np.ndarray,
    init: np.ndarray,
    max_correspondence_distance: float = 0.2,
    max_iteration: int = 200,
    voxel_size: float = 0.0,
    relative_fitness: float = 1e-6,
    relative_rmse: float = 1e-6,
) -> IcpResult:
    """Point-to-plane ICP that gives the same pose bit for bit on every run and thread count: the
    start pose rounded to START_POSE_DECIMALS (so that last-bit differences of the pose it refines
    do not reach it), nearest neighbours by one k-d tree search on one worker, every sum in float64
    in one fixed order (einsum, no BLAS), the 6x6 Gauss-Newton system solved directly. The target's
    normals are Open3D's (each point's own neighbourhood: no sum across points). Stops as Open3D's
    ICP does: after `max_iteration` rounds, or when fitness and inlier RMSE change by less than
    `relative_fitness` and `relative_rmse`. Shapes and result as `icp`."""
    source = np.asarray(voxel_downsample(source_xyz, voxel_size), dtype=np.float64)
    target_cloud = _estimate_normals(to_open3d(voxel_downsample(target_xyz, voxel_size)), voxel_size)
    target = np.asarray(target_cloud.points, dtype=np.float64)
    normals = np.asarray(target_cloud.normals, dtype=np.float64)
    tree = cKDTree(target)
    transform = _orthonormal(init)

    def correspondences(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        moved = np.einsum("ij,nj->ni", pose[:3, :3], source) + pose[:3, 3]
        distance, index = tree.query(moved, distance_upper_bound=max_correspondence_distance, workers=1)
        found = np.isfinite(distance)
        fitness = float(found.sum()) / max(len(source), 1)
        rmse = (
            float(np.sqrt(np.einsum("i,i->", distance[found], distance[found]) / found.sum()))
            if found.any()
            else 0.0
        )
        return moved[found], index[found], found, fitness, rmse

    moved, index, _, fitness, rmse = correspondences(transform)
    for _ in range(max_iteration):
        if len(index) < 6:
            break
        q, n = target[index], normals[index]
        residual = np.einsum("ni,ni->n", moved - q, n)
        jacobian = np.concatenate([np.cross(moved, n), n], axis=1)  # d residual / d (omega, t)
        system = np.einsum("ni,nj->ij", jacobian, jacobian)
        rhs = -np.einsum("ni,n->i", jacobian, residual)
        try:
            step = np.linalg.solve(system, rhs)
        except np.linalg.LinAlgError:
            break
        update = np.eye(4)
        update[:3, :3], update[:3, 3] = _rotation_from_vector(step[:3]), step[3:]
        transform = np.einsum("ij,jk->ik", update, transform)
        moved, index, _, new_fitness, new_rmse = correspondences(transform)
        converged = abs(new_fitness - fitness) < relative_fitness and abs(new_rmse - rmse) < relative_rmse
        fitness, rmse = new_fitness, new_rmse
        if converged:
            break
    return IcpResult(transformation=transform, fitness=fitness, inlier_rmse=rmse)


def fitness_at(
    source_xyz: np.ndarray, target_xyz: np.ndarray, transform: np.ndarray, distance: float
) -> float:
    """ICP's fitness of a pose without moving it: the share of the source, voxelised at a third of
    `distance` (as `icp` voxelises), that lands within `distance` of the target voxelised alike."""
    source = voxel_downsample(source_xyz, distance / 3.0)
    target = voxel_downsample(target_xyz, distance / 3.0)
    if len(source) == 0 or len(target) == 0:
        return 0.0
    found, _ = cKDTree(target).query(apply(transform, source), k=1, distance_upper_bound=distance, workers=1)
    return float(np.isfinite(found).mean())


def voxel_overlap(
    source_xyz: np.ndarray, target_xyz: np.ndarray, transform: np.ndarray, voxel_size: float = 0.3
) -> tuple[float, int]:
    """Overlap of two clouds under `transform` (source -> target, (4, 4)), measured on voxels.

    source_xyz: (N, 3), target_xyz: (M, 3) -> (fraction of source voxels that land within one voxel
    size of a target voxel, number of such voxels).
    """
    source = voxel_downsample(source_xyz, voxel_size)
    target = voxel_downsample(target_xyz, voxel_size)
    if len(source) == 0 or len(target) == 0:
        return 0.0, 0
    distances, _ = cKDTree(target).query(apply(transform, source), k=1, distance_upper_bound=voxel_size)
    matched = np.isfinite(distances)
    return float(matched.mean()), int(matched.sum())


# ---------------------------------------------------------------------------------------------
# Poses from correspondences


def weighted_kabsch(
    src_xyz: np.ndarray, ref_xyz: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Least-squares rigid transform from weighted correspondences.

    src_xyz: (K, 3), ref_xyz: (K, 3) matched row by row, weights: (K,) >= 0 -> (4, 4) mapping src
    onto ref. The reflection fix flips the smallest singular direction when det(V U^T) = -1, so the
    result is always a rotation.
    """
    src_xyz = np.asarray(src_xyz, dtype=np.float64)
    ref_xyz = np.asarray(ref_xyz, dtype=np.float64)
    if len(src_xyz) < 3:
        raise ValueError(f"Kabsch needs at least 3 correspondences, got {len(src_xyz)}")
    weights = np.ones(len(src_xyz)) if weights is None else np.asarray(weights, dtype=np.float64)
    if weights.sum() <= 0:
        raise ValueError("Kabsch weights sum to zero")
    # one Kabsch in the project: the batched one (elementwise float64, the same bits for any thread count)
    return batched_kabsch(src_xyz[None], ref_xyz[None], weights[None])[0]


def _ransac_settings(distance: float, max_iteration: int, confidence: float, seed: int | None) -> dict:
    """Open3D's RANSAC keyword arguments: point-to-point estimation from 3 samples,
    edge-length (0.9) and distance checkers, the convergence criteria. Seeds Open3D's generator."""
    if seed is not None:
        _open3d().utility.random.seed(seed)
    return {
        "max_correspondence_distance": distance,
        "estimation_method": _registration().TransformationEstimationPointToPoint(with_scaling=False),
        "ransac_n": 3,
        "checkers": [
            _registration().CorrespondenceCheckerBasedOnEdgeLength(similarity_threshold=0.9),
            _registration().CorrespondenceCheckerBasedOnDistance(distance_threshold=distance),
        ],
        "criteria": _registration().RANSACConvergenceCriteria(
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
    """Open3D's feature-matching RANSAC with the settings of the usual baseline (mutual filter, 1.5 voxels).

    src_xyz: (N, 3), ref_xyz: (M, 3) voxelised, src_features: (N, F), ref_features: (M, F)."""
    wrapped = []
    for feature_rows in (src_features, ref_features):
        feature = _registration().Feature()
        feature.data = np.asarray(feature_rows, dtype=np.float64).T
        wrapped.append(feature)
    result = _registration().registration_ransac_based_on_feature_matching(
        source=to_open3d(src_xyz),
        target=to_open3d(ref_xyz),
        source_feature=wrapped[0],
        target_feature=wrapped[1],
        mutual_filter=True,
        **_ransac_settings(1.5 * voxel_size, max_iteration, confidence, seed),
    )
    return _result(result, len(result.correspondence_set))
