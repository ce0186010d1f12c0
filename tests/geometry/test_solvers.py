"""The pose solvers behind the registration's pose stage: each recovers a known pose from
candidates that are 95 % outliers, and says which candidates are its inliers."""

import numpy as np
import pytest

from dfgat.geometry.kiss_matcher import kiss_matcher_available
from dfgat.geometry.se3 import apply
from dfgat.geometry.solvers import RansacSolver, RobinGncSolver, build_solver
from dfgat.metrics.registration import transform_errors
from helpers.matches import correspondences_with_outliers

SOLVER_CASES = [
    pytest.param(RansacSolver(distance=0.3, iterations=60_000), id="ransac"),
    pytest.param(
        RobinGncSolver(distance=0.3, noise_bound=0.2),
        id="robin_gnc",
        marks=pytest.mark.skipif(not kiss_matcher_available(), reason="kiss-matcher is not installed"),
    ),
]


@pytest.mark.parametrize("solver", SOLVER_CASES)
def test_each_solver_recovers_a_known_pose_among_95_percent_outliers(solver):
    src, ref, _, truth, wrong = correspondences_with_outliers(num=600, outlier_share=0.95, noise=0.03, seed=4)
    assert 0.93 < wrong.mean() < 0.97 and (~wrong).sum() >= 20
    result = solver.solve(src, ref)
    rte, rre = transform_errors(result.transformation, truth)
    assert rte < 0.1 and rre < 0.3, (rte, rre)
    # its inliers are the correct candidates (a chance outlier near its true image may join them)
    assert result.inliers[~wrong].all()
    assert result.inliers[wrong].sum() <= 2
    assert result.num_inliers == int(result.inliers.sum())


def test_ransac_scores_by_the_clouds_overlap_when_given_the_clouds():
    src, ref, _, truth, _ = correspondences_with_outliers(num=400, outlier_share=0.9, noise=0.02, seed=1)
    rng = np.random.default_rng(2)
    cloud = rng.uniform(-30, 30, (3000, 3))
    solver = RansacSolver(distance=0.3)
    with_clouds = solver.solve(src, ref, cloud, apply(truth, cloud))
    assert transform_errors(with_clouds.transformation, truth)[0] < 0.1
    # seeded: the same bits on repeat
    again = solver.solve(src, ref, cloud, apply(truth, cloud))
    assert np.array_equal(with_clouds.transformation, again.transformation)


def test_ransac_recovers_the_pose_from_clouds_of_different_lengths():
    """A scan pair rarely has as many points on both sides: the candidates are found in the stacked
    clouds by each cloud's own length, whichever of the two is longer."""
    src, ref, _, truth, _ = correspondences_with_outliers(num=400, outlier_share=0.9, noise=0.02, seed=3)
    world = np.random.default_rng(5).uniform(-30, 30, (3000, 3))
    solver = RansacSolver(distance=0.3)
    for src_cloud, ref_cloud in ((world, apply(truth, world[:2500])), (world[:2500], apply(truth, world))):
        result = solver.solve(src, ref, src_cloud, ref_cloud)
        rte, rre = transform_errors(result.transformation, truth)
        assert rte < 0.1 and rre < 0.3, (len(src_cloud), len(ref_cloud), rte, rre)
        assert result.inliers.shape == (400,) and result.num_inliers >= 30


def test_too_few_candidates_give_the_identity_and_names_are_checked():
    src = np.zeros((2, 3))
    for solver in (RansacSolver(), RobinGncSolver()):
        result = solver.solve(src, src)
        assert np.array_equal(result.transformation, np.eye(4)) and result.inliers.shape == (2,)
    assert isinstance(build_solver("ransac", 0.5, iterations=10, noise_bound=0.2), RansacSolver)
    robin = build_solver("robin_gnc", 0.5, iterations=10, noise_bound=0.2)
    assert isinstance(robin, RobinGncSolver) and robin.noise_bound == 0.2 and robin.distance == 0.5
    with pytest.raises(ValueError, match="solver 'teaser': expected one of ransac, robin_gnc"):
        build_solver("teaser", 0.5)
