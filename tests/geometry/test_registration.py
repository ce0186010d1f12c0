"""Kabsch, ICP, overlap and RANSAC on real computations."""

import numpy as np
import pytest

from dfgat.geometry.registration import icp, voxel_overlap, weighted_kabsch
from dfgat.geometry.se3 import apply, invert, make_transform, rotation_about_axes
from dfgat.metrics.registration import transform_errors


def random_transform(rng) -> np.ndarray:
    return make_transform(rotation_about_axes(*rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-10, 10, 3))


def test_kabsch_recovers_transform_from_noisy_weighted_matches():
    rng = np.random.default_rng(0)
    truth = random_transform(rng)
    src = rng.uniform(-30, 30, size=(400, 3))
    ref = apply(truth, src) + rng.normal(0, 0.02, size=src.shape)
    # a third of the matches are outliers, weighted (almost) to zero
    outliers = rng.random(400) < 0.33
    ref[outliers] = rng.uniform(-30, 30, size=(outliers.sum(), 3))
    weights = np.where(outliers, 1e-4, 1.0)
    rte, rre = transform_errors(weighted_kabsch(src, ref, weights), truth)
    assert rte < 0.02 and rre < 0.05
    rte_unweighted, _ = transform_errors(weighted_kabsch(src, ref), truth)
    assert rte_unweighted > 10 * rte, "the weights must matter"


def test_kabsch_never_returns_a_reflection():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(50, 3))
    mirrored = src * np.array([1.0, 1.0, -1.0])  # only a reflection maps these exactly
    transform = weighted_kabsch(src, mirrored)
    assert np.linalg.det(transform[:3, :3]) == pytest.approx(1.0)


def test_kabsch_needs_three_matches():
    with pytest.raises(ValueError, match="at least 3 correspondences, got 2"):
        weighted_kabsch(np.zeros((2, 3)), np.zeros((2, 3)))


def test_icp_and_overlap_on_a_structured_cloud():
    rng = np.random.default_rng(2)
    # three orthogonal walls and a floor constrain every direction
    u, v = rng.uniform(0, 20, size=(2, 6000))
    floor = np.stack([u, v, 0 * u], 1)
    wall_x = np.stack([0 * u, u, v / 2], 1)
    wall_y = np.stack([u, 0 * u, v / 2], 1)
    pole = np.stack([10 + 0.2 * np.cos(u), 7 + 0.2 * np.sin(u), v / 4], 1)
    ref = np.concatenate([floor, wall_x, wall_y, pole])
    truth = make_transform(rotation_about_axes(0.01, -0.02, 0.3), np.array([1.0, -0.5, 0.1]))
    src = apply(invert(truth), ref)
    start = make_transform(rotation_about_axes(0, 0, np.radians(1.0)), np.array([0.15, 0.1, 0.0])) @ truth
    result = icp(src, ref, init=start, max_correspondence_distance=0.5, max_iteration=100)
    rte, rre = transform_errors(result.transformation, truth)
    assert rte < 0.01 and rre < 0.02 and result.fitness > 0.99
    fraction, count = voxel_overlap(src, ref, truth, voxel_size=0.3)
    assert fraction > 0.95 and count > 1000
    fraction_far, _ = voxel_overlap(src + 100.0, ref, truth, voxel_size=0.3)
    assert fraction_far == 0.0


def test_fpfh_ransac_registers_a_synthetic_pair_turned_to_a_new_heading(synthetic_mini):
    from dfgat.data.kitti import KittiOdometry
    from dfgat.geometry.features import fpfh_features
    from dfgat.geometry.registration import ransac_on_features, voxel_downsample

    sequence = KittiOdometry(synthetic_mini)[1]
    ref, src = sequence.read_scan(0).xyz, sequence.read_scan(6).xyz
    truth = sequence.relative_transform(0, 6)
    # turn the source about its sensor: oriented normals keep FPFH consistent across headings
    turn = make_transform(rotation_about_axes(0.0, 0.0, np.radians(137.0)), np.zeros(3))
    downs = [voxel_downsample(xyz, 0.3) for xyz in (apply(turn, src), ref)]
    features = [fpfh_features(down, 0.3) for down in downs]
    result = ransac_on_features(*downs, *features, voxel_size=0.3, max_iteration=50_000)
    rte, rre = transform_errors(result.transformation, truth @ invert(turn))
    assert rte < 0.5 and rre < 1.0, (rte, rre)
    assert result.num_correspondences > 100
