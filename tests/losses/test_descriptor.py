"""Ground-truth correspondences, circle / contrastive / detection losses, and their combination."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from dfgat.losses.descriptor import (
    CircleLoss,
    ContrastiveLoss,
    DescriptorDetectionLoss,
    correspondences,
    descriptor_distances,
    detection_loss,
    negative_mask,
)


def _yaw_transform(angle_deg: float, translation: tuple[float, float, float]) -> torch.Tensor:
    angle = math.radians(angle_deg)
    transform = torch.eye(4)
    transform[:2, :2] = torch.tensor(
        [[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]]
    )
    transform[:3, 3] = torch.tensor(translation)
    return transform


def test_correspondences_by_hand():
    transform = _yaw_transform(90.0, (10.0, 0.0, 0.0))  # (x, y, z) -> (10 - y, x, z)
    src = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 5.0, 5.0], [2.0, 2.0, 0.0]])
    ref = torch.tensor(
        [
            [30.0, 30.0, 30.0],  # nobody's partner
            [10.0, 1.0, 0.5],  # src 1 maps to (10, 1, 0): 0.5 away, outside the radius
            [5.1, 5.0, 5.0],  # src 2 maps to (5, 5, 5): 0.1 away
            [10.0, 0.2, 0.0],  # src 0 maps to (10, 0, 0): 0.2 away
            [10.0, 0.25, 0.0],  # farther from src 0's image than ref 3
        ]
    )
    pairs = correspondences(src, ref, transform, positive_radius=0.3)
    assert pairs.dtype == torch.long
    assert pairs.tolist() == [[0, 3], [2, 2]]


def test_correspondences_are_subsampled_reproducibly():
    torch.manual_seed(0)
    src = torch.rand(300, 3) * 10
    transform = _yaw_transform(30.0, (1.0, 2.0, 0.0))
    ref = src @ transform[:3, :3].T + transform[:3, 3] + 0.01 * torch.randn(300, 3)
    every = correspondences(src, ref, transform, positive_radius=0.1)
    assert len(every) == 300 and torch.equal(every[:, 0], every[:, 1])
    sub = correspondences(
        src, ref, transform, 0.1, max_correspondences=40, generator=torch.Generator().manual_seed(5)
    )
    again = correspondences(
        src, ref, transform, 0.1, max_correspondences=40, generator=torch.Generator().manual_seed(5)
    )
    assert torch.equal(sub, again) and len(sub) == 40 and len(torch.unique(sub[:, 0])) == 40


def _pair(seed: int, count: int = 64, dim: int = 32):
    """K correspondences: ref partner positions spread over 20 m, matching descriptors with noise."""
    generator = torch.Generator().manual_seed(seed)
    partners = torch.rand(count, 3, generator=generator) * 20
    ref = F.normalize(torch.randn(count, dim, generator=generator), dim=1)
    src = F.normalize(ref + 0.1 * torch.randn(count, dim, generator=generator), dim=1)
    shuffled = src[torch.randperm(count, generator=generator)]
    return partners, src, ref, shuffled


@pytest.mark.parametrize(
    "loss", [CircleLoss(safe_radius=1.0), ContrastiveLoss(safe_radius=1.0)], ids=["circle", "contrastive"]
)
def test_losses_are_lower_for_matching_descriptors(loss):
    for seed in range(3):
        partners, src, ref, shuffled = _pair(seed)
        negatives = negative_mask(partners, loss.safe_radius)
        matching = loss(descriptor_distances(src, ref), negatives)
        random = loss(descriptor_distances(shuffled, ref), negatives)
        assert torch.isfinite(matching) and matching >= 0
        assert matching < 0.5 * random


def test_detection_loss_by_hand():
    distances = torch.tensor([[0.2, 1.0, 0.5], [0.9, 0.3, 1.2], [0.1, 0.8, 1.1]])
    negatives = ~torch.eye(3, dtype=torch.bool)
    negatives[0, 2] = negatives[2, 0] = False  # partners 0 and 2 are within the safe radius
    src_scores, ref_scores = torch.tensor([1.0, 0.5, 0.2]), torch.tensor([0.5, 0.5, 0.4])
    # hardest negative over row i and column i: 0 -> min(1.0, 0.9) = 0.9; 1 -> min(0.9, 1.2, 1.0, 0.8) = 0.8;
    # 2 -> min(0.8, 1.2) = 0.8
    expected = ((0.2 - 0.9) * 1.5 + (0.3 - 0.8) * 1.0 + (1.1 - 0.8) * 0.6) / 3
    assert torch.isclose(detection_loss(distances, negatives, src_scores, ref_scores), torch.tensor(expected))


def _combined_inputs(seed: int, src: torch.Tensor, ref: torch.Tensor, partners: torch.Tensor):
    scores = torch.rand(2, len(src), generator=torch.Generator().manual_seed(seed))
    return {
        "src_descriptors": src.clone().requires_grad_(True),
        "ref_descriptors": ref.clone().requires_grad_(True),
        "src_scores": scores[0].clone().requires_grad_(True),
        "ref_scores": scores[1].clone().requires_grad_(True),
        "ref_points": partners,
        "correspondences": torch.arange(len(src))[:, None].repeat(1, 2),
    }


@pytest.mark.parametrize("descriptor_loss", [CircleLoss(), ContrastiveLoss()], ids=["circle", "contrastive"])
def test_combined_loss_statistics_and_gradients(descriptor_loss):
    criterion = DescriptorDetectionLoss(descriptor_loss, detection_weight=1.0)
    partners, src, ref, shuffled = _pair(7)
    src[1] = ref[1]  # a zero descriptor distance must not produce a NaN gradient
    partners[3] = partners[4] + 0.1  # a pair of correspondences that are not each other's negatives
    inputs = _combined_inputs(7, src, ref, partners)
    out = criterion(**inputs)
    assert set(out) >= {"loss", "descriptor_loss", "detection_loss", "feature_match_accuracy"}
    assert torch.isclose(out["loss"], out["descriptor_loss"] + out["detection_loss"])
    assert out["feature_match_accuracy"] == 1.0 and out["num_correspondences"] == len(src)
    assert out["positive_distance"] < out["hardest_negative_distance"]
    out["loss"].backward()
    for name in ("src_descriptors", "ref_descriptors", "src_scores", "ref_scores"):
        assert torch.isfinite(inputs[name].grad).all(), name
    # distinctive matches: a higher score lowers the loss
    assert (inputs["src_scores"].grad < 0).all()

    shuffled_out = criterion(**_combined_inputs(7, shuffled, ref, partners))
    assert shuffled_out["feature_match_accuracy"] < 0.2
    assert shuffled_out["descriptor_loss"] > out["descriptor_loss"]


def test_combined_loss_without_negatives_is_zero_with_finite_gradients():
    partners, src, ref, _ = _pair(8, count=6)
    inputs = _combined_inputs(8, src, ref, 0.01 * partners)  # every partner within the safe radius
    out = DescriptorDetectionLoss(CircleLoss())(**inputs)
    assert out["loss"] == 0
    out["loss"].backward()
    assert torch.isfinite(inputs["src_descriptors"].grad).all()
    one = _combined_inputs(8, src[:1], ref[:1], partners[:1])
    assert DescriptorDetectionLoss(ContrastiveLoss())(**one)["loss"] == 0


def test_the_circle_loss_of_a_hand_worked_example():
    """Two correspondences, each with one negative, at the default margins (m_p 0.1, m_n 1.4) and
    optima (o_p 0.1, o_n 1.4), log scale 10: the positive logits are 10 * 0.2 * 0.2 = 0.4 and
    10 * 0.4 * 0.4 = 1.6, the negative ones 10 * 0.5 * 0.5 = 2.5 (d 0.9) and 10 * 0.2 * 0.2 = 0.4 (d 1.2);
    rows softplus(2.9), softplus(2.0), columns softplus(0.8), softplus(4.1), each over 10."""
    distances = torch.tensor([[0.3, 0.9], [1.2, 0.5]])
    negatives = torch.tensor([[False, True], [True, False]])

    def softplus(x: float) -> float:
        return math.log1p(math.exp(x))

    rows = (softplus(2.9) + softplus(2.0)) / 2
    columns = (softplus(0.8) + softplus(4.1)) / 2
    expected = (rows + columns) / 2 / 10
    assert float(CircleLoss()(distances, negatives)) == pytest.approx(expected, rel=1e-6)
