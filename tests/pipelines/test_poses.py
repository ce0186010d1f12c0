"""The pose maths: a solver and its weighted refit, the dense fine stage, and ICP refinement."""

import numpy as np
import pytest

from dfgat.geometry.registration import weighted_kabsch
from dfgat.geometry.se3 import apply, invert, make_transform, rotation_about_axes
from dfgat.geometry.solvers import RansacSolver
from dfgat.metrics.registration import transform_errors
from dfgat.pipelines.poses import (
    RegistrationResult,
    dense_patch_matches,
    refine_with_dense_matches,
    refine_with_icp,
    solve_and_refit,
)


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


def test_the_solver_then_a_weighted_refit_survive_most_matches_being_wrong():
    src, ref, confidence, truth, outliers = noisy_matches(0, outlier_fraction=0.7)
    transform, inliers, rmse = solve_and_refit(RansacSolver(distance=0.6), src, ref, confidence)
    rte, rre = transform_errors(transform, truth)
    assert rte < 0.05 and rre < 0.1, (rte, rre)
    assert inliers.mean() == pytest.approx(1 - outliers.mean(), abs=0.05) and 0.0 < rmse < 0.6
    plain = weighted_kabsch(src, ref, confidence)
    assert transform_errors(plain, truth)[0] > 1.0, "plain Kabsch cannot reject 70 % outliers"
    # clean matches: the refit keeps every match; under 3 candidates: the identity
    src, ref, confidence, truth, _ = noisy_matches(1, outlier_fraction=0.0)
    transform, inliers, _ = solve_and_refit(RansacSolver(distance=0.6), src, ref, confidence)
    assert inliers.all() and transform_errors(transform, truth)[0] < 0.03
    assert np.array_equal(
        solve_and_refit(RansacSolver(distance=0.6), src[:2], ref[:2], confidence[:2])[0], np.eye(4)
    )


def test_icp_refinement_tightens_a_rough_pose():
    rng = np.random.default_rng(2)
    u, v = rng.uniform(0, 30, size=(2, 8000))
    scene = np.concatenate(
        [np.stack([u, v, 0 * u], 1), np.stack([0 * u, u, v / 3], 1), np.stack([u, 0 * u, v / 3], 1)]
    )
    truth = make_transform(rotation_about_axes(0, 0, 0.4), np.array([2.0, -1.0, 0.0]))
    src_scan = apply(invert(truth), scene)
    matched = apply(truth, src_scan[:50]) + rng.normal(0, 0.1, (50, 3))
    rough = RegistrationResult(
        weighted_kabsch(src_scan[:50], matched, np.ones(50)), 0.8, 0.12, 50, {"pose": 0.0}, 40, 50
    )
    assert np.isnan(rough.icp_fitness) and np.isnan(rough.icp_rmse)  # no ICP yet
    refined = refine_with_icp(rough, src_scan, scene, voxel_size=0.2)
    # one meaning of fitness: the matches' share stays; the scans' overlap after ICP sits beside it
    assert (refined.fitness, refined.inlier_rmse, refined.num_inliers, refined.num_candidates) == (
        0.8,
        0.12,
        40,
        50,
    )
    assert refined.icp_fitness > 0.95 and 0.0 < refined.icp_rmse < 0.1
    assert (
        transform_errors(refined.transformation, truth)[0] < transform_errors(rough.transformation, truth)[0]
    )
    assert transform_errors(refined.transformation, truth)[0] < 0.02
    assert set(refined.timings) == {"pose", "icp"}


def dense_scene(seed: int, count: int = 3000, dim: int = 16):
    """Source points with unit descriptors; the reference holds the same points moved by `truth`
    (plus noise) with the same descriptors (slightly perturbed), shuffled, and 20 % extra clutter."""
    rng = np.random.default_rng(seed)
    truth = make_transform(rotation_about_axes(0.01, 0.02, rng.uniform(-np.pi, np.pi)), rng.uniform(-5, 5, 3))
    src = rng.uniform(-20, 20, size=(count, 3)) * [1, 1, 0.1]
    descriptors = rng.normal(size=(count, dim))
    descriptors /= np.linalg.norm(descriptors, axis=1, keepdims=True)
    order = rng.permutation(count)
    clutter = rng.uniform(-20, 20, size=(count // 5, 3)) * [1, 1, 0.1]
    ref = np.concatenate([apply(truth, src)[order] + rng.normal(0, 0.02, (count, 3)), apply(truth, clutter)])
    ref_descriptors = np.concatenate(
        [descriptors[order] + rng.normal(0, 0.05, (count, dim)), rng.normal(size=(len(clutter), dim))]
    )
    ref_descriptors /= np.linalg.norm(ref_descriptors, axis=1, keepdims=True)
    return src, descriptors, ref, ref_descriptors, order, truth


def test_pose_candidates_are_the_most_confident_rows():
    from dfgat.pipelines.candidates import confident_rows

    probability = np.array([[0.1, 0.2, 0.05], [0.0, 0.1, 0.9], [0.6, 0.1, 0.1], [0.3, 0.0, 0.1]])
    pairs, confidence = confident_rows(probability, 2)
    assert pairs.tolist() == [[1, 2], [2, 0]] and confidence.tolist() == [0.9, 0.6]
    assert confident_rows(probability, 10)[0][:, 0].tolist() == [1, 2, 3, 0]


def test_dense_patch_matches_are_descriptor_mutual_neighbours_inside_matched_patches():
    src, src_desc, ref, ref_desc, order, truth = dense_scene(0)
    centres = src[[10, 500, 1500]]
    pairs, similarity = dense_patch_matches(src, src_desc, ref, ref_desc, centres, apply(truth, centres), 2.0)
    position_in_ref = np.argsort(order)  # src point i sits at reference row position_in_ref[i]
    assert len(pairs) > 20 and len(np.unique(pairs, axis=0)) == len(pairs)
    assert np.mean(pairs[:, 1] == position_in_ref[pairs[:, 0]]) > 0.95
    assert np.all(np.linalg.norm(src[pairs[:, 0]][:, None] - centres[None], axis=-1).min(axis=1) <= 2.0)
    assert np.all(similarity > 0.9)
    # patches that do not overlap give (almost) nothing consistent with the truth
    swapped = apply(truth, centres[[1, 2, 0]])
    wrong, _ = dense_patch_matches(src, src_desc, ref, ref_desc, centres, swapped, 2.0)
    assert not np.any(wrong[:, 1] == position_in_ref[wrong[:, 0]])


def test_dense_patch_matches_keep_only_mutual_neighbours():
    # src 0 and 1 both see ref 0 as their best, but ref 0 sees src 0 as its best: (1, 0) is dropped
    points = np.array([[0.0, 0, 0], [0.5, 0, 0]])
    src_desc = np.array([[1.0, 0.0], [0.8, 0.6]])
    ref_desc = np.array([[1.0, 0.0], [-0.6, 0.8]])
    centre = points[:1]
    pairs, similarity = dense_patch_matches(points, src_desc, points, ref_desc, centre, centre, 1.0)
    assert pairs.tolist() == [[0, 0]] and similarity.tolist() == [1.0]


def test_dense_refit_follows_the_weights():
    # two groups of correspondences that agree with two poses 10 cm apart: the heavy group wins
    rng = np.random.default_rng(2)
    src = rng.uniform(-20, 20, size=(400, 3)) * [1, 1, 0.1]
    heavy = make_transform(rotation_about_axes(0.0, 0.0, 0.3), [2.0, 1.0, 0.0])
    light = make_transform(np.eye(3), [0.1, 0.0, 0.0]) @ heavy
    ref = np.concatenate([apply(heavy, src[:200]), apply(light, src[200:])])
    pairs = np.stack([np.arange(400), np.arange(400)], axis=1)
    weights = np.r_[np.ones(200), np.full(200, 1e-3)]
    refined, used = refine_with_dense_matches(light, src, ref, pairs, weights, (0.3,))
    assert used == 400 and transform_errors(refined, heavy)[0] < 0.005


def test_dense_refit_tightens_a_coarse_pose_and_keeps_it_without_support():
    src, src_desc, ref, ref_desc, order, truth = dense_scene(1)
    position_in_ref = np.argsort(order)
    rng = np.random.default_rng(1)
    pairs = np.stack([np.arange(len(src)), position_in_ref], axis=1)
    wrong = rng.random(len(pairs)) < 0.4
    pairs[wrong, 1] = rng.integers(0, len(ref), wrong.sum())  # 40 % wrong matches
    coarse = make_transform(rotation_about_axes(0.0, 0.0, np.radians(0.5)), [0.1, -0.05, 0.0]) @ truth
    refined, used = refine_with_dense_matches(coarse, src, ref, pairs, np.ones(len(pairs)), (0.5, 0.3))
    rte_before, rre_before = transform_errors(coarse, truth)
    rte, rre = transform_errors(refined, truth)
    assert rre < 0.05 < rre_before and rte < 0.02 < rte_before, (rte, rre, rte_before, rre_before)
    assert 0.5 * len(src) < used < 0.7 * len(src)
    few, used_few = refine_with_dense_matches(coarse, src, ref, pairs[:8], np.ones(8), (0.5, 0.3))
    assert np.array_equal(few, coarse) and used_few == 0, "8 survivors are under min_correspondences"
    far = make_transform(np.eye(3), [50.0, 0.0, 0.0]) @ truth  # no correspondence within 0.3 m
    same, none = refine_with_dense_matches(far, src, ref, pairs, np.ones(len(pairs)), (0.3,))
    assert np.array_equal(same, far) and none == 0
