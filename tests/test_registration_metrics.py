"""Registration metrics: units, thresholds and values on hand-made poses."""

import math

import numpy as np
import pytest
import torch

from dfgat.geometry.se3 import make_transform, rotation_about_axes
from dfgat.metrics.registration import RegistrationMetrics, inlier_ratio, is_success, registration_errors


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


def test_success_thresholds_are_strict():
    rte = torch.tensor([1.99, 2.0, 0.1, 0.1])
    rre = torch.tensor([0.1, 0.1, 4.99, 5.0])
    assert is_success(rte, rre).tolist() == [True, False, True, False]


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
