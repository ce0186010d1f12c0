"""Registration metrics: units, thresholds and values on hand-made poses; the NumPy and torch faces
of each rule agree."""

import math

import numpy as np
import pytest
import torch

from dfgat.geometry.se3 import make_transform, rotation_about_axes
from dfgat.metrics.registration import (
    MIN_INLIER_RATIO,
    SUCCESS_RRE_DEG,
    SUCCESS_RTE_M,
    feature_match_recall,
    inlier_ratio,
    is_success,
    matched_inlier_ratio,
    mean_std,
    pose_error,
    registration_errors,
    transform_errors,
)
from dfgat.metrics.torch_metrics import RegistrationMetrics


def pose(yaw_deg: float, translation) -> torch.Tensor:
    return torch.from_numpy(
        make_transform(rotation_about_axes(0, 0, math.radians(yaw_deg)), np.array(translation))
    )


def test_a_90_degree_rotation_reads_90_not_1_57():
    rte, rre = registration_errors(pose(90, [0, 0, 0])[None], torch.eye(4, dtype=torch.float64)[None])
    assert rre.item() == pytest.approx(90.0, abs=1e-9)
    assert rte.item() == 0.0
    _, rre_180 = registration_errors(pose(180, [0, 0, 0])[None], torch.eye(4, dtype=torch.float64)[None])
    assert rre_180.item() == pytest.approx(180.0, abs=1e-6)


def test_rte_is_euclidean_in_metres():
    rte, _ = registration_errors(pose(0, [3.0, 4.0, 0.0])[None], torch.eye(4, dtype=torch.float64)[None])
    assert rte.item() == pytest.approx(5.0)


def test_the_numpy_rotation_error_reads_degrees():
    rte, rre = transform_errors(pose(90, [0, 0, 0]).numpy(), np.eye(4))
    assert rre == pytest.approx(90.0, abs=1e-9) and rte == 0.0
    assert transform_errors(pose(0, [3.0, 4.0, 0.0]).numpy(), np.eye(4))[0] == pytest.approx(5.0)


def test_the_numpy_and_torch_faces_agree():
    rng = np.random.default_rng(0)
    estimates = [
        make_transform(rotation_about_axes(*rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-5, 5, 3))
        for _ in range(20)
    ]
    truth = make_transform(rotation_about_axes(0.1, -0.2, 2.0), np.array([1.0, 2.0, 0.5]))
    rte, rre = registration_errors(torch.from_numpy(np.stack(estimates)), torch.from_numpy(truth)[None])
    for b, estimate in enumerate(estimates):
        assert transform_errors(estimate, truth) == pytest.approx((rte[b].item(), rre[b].item()), abs=1e-9)
    # one success rule for floats, arrays and tensors
    assert [bool(is_success(float(t), float(r))) for t, r in zip(rte, rre)] == is_success(rte, rre).tolist()
    assert is_success(rte.numpy(), rre.numpy()).tolist() == is_success(rte, rre).tolist()
    # mean and std: the benchmark's (values) and the torchmetrics class's (sums)
    metric = RegistrationMetrics()
    metric.update(torch.from_numpy(np.stack(estimates)), torch.from_numpy(truth)[None].expand(20, 4, 4))
    result = metric.compute()
    mean, std = mean_std([100 * float(x) for x in rte])
    assert (result["rte_cm_all"].item(), result["rte_cm_all_std"].item()) == pytest.approx((mean, std))
    assert mean_std([1.0, math.nan, 3.0]) == (2.0, 1.0)
    assert all(math.isnan(x) for x in mean_std([math.nan]))


def test_success_thresholds_are_strict():
    rte = torch.tensor([1.99, 2.0, 0.1, 0.1])
    rre = torch.tensor([0.1, 0.1, 4.99, 5.0])
    assert is_success(rte, rre).tolist() == [True, False, True, False]
    assert (SUCCESS_RTE_M, SUCCESS_RRE_DEG) == (2.0, 5.0)


def test_pose_error_in_the_tables_units():
    error = pose_error(pose(4.0, [1.5, 0, 0]).numpy(), np.eye(4))
    assert error.rte_cm == pytest.approx(150.0) and error.rre_deg == pytest.approx(4.0)
    assert error.success  # 1.5 m and 4 deg: inside both thresholds (swapped ones would fail it)
    assert not pose_error(pose(0.0, [2.0, 0, 0]).numpy(), np.eye(4)).success  # 2 m is not < 2 m
    assert not pose_error(pose(6.0, [0.1, 0, 0]).numpy(), np.eye(4)).success


def test_feature_match_recall_counts_pairs_from_5_percent():
    assert MIN_INLIER_RATIO == 0.05
    assert feature_match_recall([0.5, 0.05, 0.049, 0.0]) == pytest.approx(0.5)
    assert math.isnan(feature_match_recall([]))


def test_metric_values_on_hand_made_poses():
    gt = torch.stack([torch.eye(4, dtype=torch.float64)] * 4)
    estimates = torch.stack(
        [
            pose(1.0, [0.10, 0, 0]),  # success: 10 cm, 1 deg
            pose(3.0, [0, 0.30, 0]),  # success: 30 cm, 3 deg
            pose(10.0, [0, 0, 0]),  # failure: rotation
            pose(0.0, [5.0, 0, 0]),  # failure: translation
        ]
    )
    metric = RegistrationMetrics()
    metric.update(estimates[:2], gt[:2])
    metric.update(estimates[2:], gt[2:])
    result = metric.compute()
    assert result["success"].item() == pytest.approx(0.5)
    assert result["failure_rate"].item() == pytest.approx(0.5)
    assert result["rte_cm"].item() == pytest.approx(20.0)
    assert result["rte_cm_std"].item() == pytest.approx(10.0)
    assert result["rre_deg"].item() == pytest.approx(2.0)
    assert result["rre_deg_std"].item() == pytest.approx(1.0)
    assert result["rte_cm_all"].item() == pytest.approx((10 + 30 + 0 + 500) / 4)
    assert result["rre_deg_all"].item() == pytest.approx((1 + 3 + 10 + 0) / 4)
    assert int(result["pairs"]) == 4
    metric.reset()
    assert int(metric.compute()["pairs"]) == 0 and math.isnan(metric.compute()["rte_cm"].item())


def test_inlier_ratio():
    src = torch.tensor([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    truth = pose(0, [10.0, 0, 0])
    ref = src + torch.tensor([10.0, 0, 0])
    ref[3] += torch.tensor([0, 1.5, 0])  # one wrong match
    assert inlier_ratio(src, ref, truth, inlier_radius=1.0).item() == pytest.approx(0.75)
    assert inlier_ratio(src[:0], ref[:0], truth).item() == 0.0
    matches = np.array([[0, 0], [3, 3], [1, 1]])
    assert matched_inlier_ratio(src.numpy(), ref.numpy(), matches, truth.numpy(), 1.0) == pytest.approx(2 / 3)


def test_registration_metrics_declare_no_single_direction():
    # errors fall and success rises: a sweeper must read one key, never the dict's "direction"
    assert RegistrationMetrics.higher_is_better is None


def test_one_rotation_angle_behind_rre_and_icp_corrections():
    """RRE (metrics) and how far ICP moved a pair's pose (pair lists, odometry checks, drive edges) are
    one formula (geometry.se3)."""
    from dfgat.geometry.se3 import pose_difference, rotation_angle_deg

    start = make_transform(rotation_about_axes(0.02, -0.01, 0.7), np.array([3.0, -1.0, 0.2]))
    turn = make_transform(rotation_about_axes(0.0, 0.0, np.radians(3.0)), np.array([0.3, 0.4, 0.0]))
    moved_m, moved_deg = pose_difference(start, start @ turn)
    assert moved_m == pytest.approx(0.5) and moved_deg == pytest.approx(3.0)
    assert rotation_angle_deg(np.eye(3)) == 0.0
    assert rotation_angle_deg(rotation_about_axes(0.0, 0.0, np.pi)) == pytest.approx(180.0)
    rte_m, rre_deg = transform_errors(start @ turn, start)
    assert rre_deg == pytest.approx(moved_deg)


def test_selection_score_ranks_by_success_then_by_the_tie_break():
    """A fine-tune's best epoch: one more registered pair of a thousand outweighs any tie-break; at
    equal success the better inlier ratio or F1 wins; a NaN tie-break counts as none."""
    import torch

    from dfgat.metrics.registration import selection_score

    def score(success, tie):
        return float(selection_score(torch.tensor(success), torch.tensor(tie)))

    assert score(0.501, 0.0) > score(0.500, 1.0)
    assert score(1.0, 0.06) > score(1.0, 0.01)
    assert score(1.0, float("nan")) == score(1.0, 0.0) == 1.0
