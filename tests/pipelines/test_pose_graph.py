"""A drive's pose graph: a wrong skip edge pruned by the line process while the others hold the
poses, and the information matrices summed in one fixed order equal to Open3D's."""

from __future__ import annotations

import numpy as np

from dfgat.data.kitti import KittiOdometry
from dfgat.geometry.se3 import invert, make_transform, rotation_about_axes
from dfgat.pipelines.drive_odometry import DriveOdometrySettings, chain_poses
from dfgat.pipelines.pose_graph import edge_disagreement, information_matrix, optimise_pose_graph
from helpers.drives import edges_from

KEYFRAME_STRIDE = 4  # every 4th scan of a 10 Hz synthetic drive: 3-4 m apart


def test_a_wrong_edge_that_disagrees_is_pruned_by_the_pose_graph(synthetic_mini):
    drive = KittiOdometry(synthetic_mini)[1]
    frames = list(range(0, 5 * KEYFRAME_STRIDE, KEYFRAME_STRIDE))
    truth = invert(drive.lidar_poses[0]) @ drive.lidar_poses[frames]
    edges = edges_from(truth, skip=2)
    wrong = next(e for e in edges if (e.source, e.target) == (3, 1))  # a skip edge 1.5 m and 10 deg off
    wrong.transformation = wrong.transformation @ make_transform(
        rotation_about_axes(0.0, 0.0, np.radians(10.0)), np.array([1.5, 0.0, 0.0])
    )
    poses, _ = chain_poses(len(truth), edges)
    assert edge_disagreement(wrong, poses)[0] > 1.0
    clouds = {k: drive.read_scan(frame).xyz for k, frame in enumerate(frames)}
    optimised, pruned, kept = optimise_pose_graph(poses, edges, clouds.__getitem__, DriveOdometrySettings())
    assert pruned >= 1 and all(e is not wrong for e in kept)  # the line process dropped it
    assert np.abs(optimised[:, :3, 3] - truth[:, :3, 3]).max() < 0.05  # and the others held the poses


def test_the_deterministic_information_matrix_is_open3ds(synthetic_mini):
    """The pose graph's weights, summed in one fixed order: the same matrix Open3D computes."""
    import open3d as o3d

    from dfgat.geometry.registration import to_open3d, voxel_downsample

    drive = KittiOdometry(synthetic_mini)[0]
    source, target = (voxel_downsample(drive.read_scan(k).xyz.astype(np.float64), 0.1) for k in (2, 0))
    transformation = invert(drive.lidar_poses[0]) @ drive.lidar_poses[2]
    theirs = o3d.pipelines.registration.get_information_matrix_from_point_clouds(
        to_open3d(source), to_open3d(target), 0.3, transformation
    )
    ours = information_matrix(source, target, 0.3, transformation)
    assert ours[3, 3] > 1000  # thousands of correspondences
    np.testing.assert_allclose(ours, np.asarray(theirs), rtol=1e-9, atol=1e-6)
