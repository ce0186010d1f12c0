"""Poses from matches: RANSAC + weighted refit, Kabsch, and ICP refinement."""

import numpy as np
import pytest

from dfgat.geometry.se3 import apply, invert, make_transform, rotation_about_axes, transform_errors
from dfgat.pipelines.poses import pose_from_matches, refine_with_icp


def noisy_matches(seed: int, outlier_fraction: float):
    rng = np.random.default_rng(seed)
    truth = make_transform(
        rotation_about_axes(0.02, -0.01, rng.uniform(-np.pi, np.pi)), rng.uniform(-10, 10, 3)
    )
    src = rng.uniform(-40, 40, size=(200, 3))
    ref = apply(truth, src) + rng.normal(0, 0.05, size=src.shape)
    outliers = rng.random(200) < outlier_fraction
    ref[outliers] = rng.uniform(-40, 40, size=(outliers.sum(), 3))
    confidence = np.where(outliers, rng.uniform(0.0, 0.3, 200), rng.uniform(0.5, 1.0, 200))
    return src, ref, confidence, truth, outliers


def test_ransac_then_weighted_refit_survives_most_matches_being_wrong():
    src, ref, confidence, truth, outliers = noisy_matches(0, outlier_fraction=0.7)
    result = pose_from_matches(src, ref, confidence, method="ransac", inlier_distance=0.6)
    rte, rre = transform_errors(result.transformation, truth)
    assert rte < 0.05 and rre < 0.1, (rte, rre)
    assert result.fitness == pytest.approx(1 - outliers.mean(), abs=0.05)
    assert result.num_matches == 200 and "pose" in result.timings
    plain = pose_from_matches(src, ref, confidence, method="kabsch")
    assert transform_errors(plain.transformation, truth)[0] > 1.0, "plain Kabsch cannot reject 70 % outliers"


def test_kabsch_on_clean_weighted_matches_and_bad_input():
    src, ref, confidence, truth, _ = noisy_matches(1, outlier_fraction=0.0)
    rte, rre = transform_errors(
        pose_from_matches(src, ref, confidence, method="kabsch").transformation, truth
    )
    assert rte < 0.03 and rre < 0.05
    assert pose_from_matches(src[:2], ref[:2]).num_matches == 2
    with pytest.raises(ValueError, match="pose method 'svd'"):
        pose_from_matches(src, ref, method="svd")


def test_icp_refinement_tightens_a_rough_pose():
    rng = np.random.default_rng(2)
    u, v = rng.uniform(0, 30, size=(2, 8000))
    scene = np.concatenate(
        [np.stack([u, v, 0 * u], 1), np.stack([0 * u, u, v / 3], 1), np.stack([u, 0 * u, v / 3], 1)]
    )
    truth = make_transform(rotation_about_axes(0, 0, 0.4), np.array([2.0, -1.0, 0.0]))
    src_scan = apply(invert(truth), scene)
    rough = pose_from_matches(
        src_scan[:50], apply(truth, src_scan[:50]) + rng.normal(0, 0.1, (50, 3)), method="kabsch"
    )
    refined = refine_with_icp(rough, src_scan, scene, voxel_size=0.2)
    assert (
        transform_errors(refined.transformation, truth)[0] < transform_errors(rough.transformation, truth)[0]
    )
    assert transform_errors(refined.transformation, truth)[0] < 0.02
    assert set(refined.timings) == {"pose", "icp"}
