"""Matching precision / accuracy / recall / F1 on hand-made match vectors."""

from __future__ import annotations

import pytest
import torch

from dfgat.metrics.matching import f1_score, matching_scores
from dfgat.metrics.torch_metrics import MatchingAccuracy, MatchingF1, MatchingPrecision, MatchingRecall

N = 5  # support keypoints; gt value 5 = dustbin


def _scores(pred: list[int], gt: list[int], mask: list[bool] | None = None) -> tuple[float, float, float]:
    src_mask = None if mask is None else torch.tensor([mask])
    p, a, r = matching_scores(torch.tensor([pred]), torch.tensor([gt]), N, src_mask)
    return p.item(), a.item(), r.item()


def test_perfect() -> None:
    assert _scores([0, 1, -1, 2], [0, 1, N, 2]) == (1.0, 1.0, 1.0)


def test_half_right() -> None:
    # Two correct, two swapped: P = 2/4, R = 2/4, A = 2/4.
    assert _scores([0, 1, 3, 2], [0, 1, 2, 3]) == (0.5, 0.5, 0.5)


def test_mixed_counts() -> None:
    # TP = {q0}; valid = {q0, q1, q3}; TN = {q2}; gt matches = {q0, q1, q4}.
    p, a, r = _scores([0, 4, -1, 3, -1], [0, 1, N, N, 2])
    assert (p, a, r) == pytest.approx((1 / 3, 2 / 5, 1 / 3))


def test_all_dustbin_prediction() -> None:
    # No valid prediction: precision has a zero denominator and is 0 by convention.
    assert _scores([-1, -1, -1, -1], [0, N, 1, N]) == (0.0, 0.5, 0.0)


def test_no_ground_truth_at_all() -> None:
    # Recall has a zero denominator and is 0 by convention; -1 also reads as "no ground truth".
    assert _scores([-1, -1, 0, -1], [N, N, N, -1]) == pytest.approx((0.0, 0.75, 0.0))
    assert _scores([-1, -1, -1, -1], [N, N, N, N]) == (0.0, 1.0, 0.0)


def test_masked_rows_are_ignored() -> None:
    # The two padded rows would add a wrong match and a missed match.
    assert _scores([0, 1, 3, -1, -1], [0, 1, 2, 4, N], [True, True, False, False, True]) == (1.0, 1.0, 1.0)
    # A pair with no real row at all scores 0 everywhere.
    assert _scores([0, 1], [0, 1], [False, False]) == (0.0, 0.0, 0.0)


def test_f1_score() -> None:
    torch.testing.assert_close(f1_score(torch.tensor(0.5), torch.tensor(1.0)), torch.tensor(2 / 3))
    assert f1_score(torch.tensor(0.0), torch.tensor(0.0)).item() == 0.0


def test_metric_classes_average_over_pairs() -> None:
    metrics = {
        "precision": MatchingPrecision(),
        "accuracy": MatchingAccuracy(),
        "recall": MatchingRecall(),
        "f1": MatchingF1(),
    }
    # Pair 1: P = 1/3, A = 2/5, R = 1/3 (test_mixed_counts). Pair 2: P = 1, A = 3/4, R = 1/2
    # (q3 padded; real rows: q0 correct, q1 missed, q2 and q4 true negatives).
    pair1 = (torch.tensor([[0, 4, -1, 3, -1]]), torch.tensor([[0, 1, N, N, 2]]), None)
    pair2 = (
        torch.tensor([[2, -1, -1, 1, -1]]),
        torch.tensor([[2, 3, N, 0, N]]),
        torch.tensor([[True, True, True, False, True]]),
    )
    for metric in metrics.values():
        assert metric.higher_is_better and not metric.full_state_update
        for matches, gt, mask in (pair1, pair2):
            metric.update(matches, gt, N, mask)
    precision, accuracy, recall = (1 / 3 + 1) / 2, (2 / 5 + 3 / 4) / 2, (1 / 3 + 1 / 2) / 2
    assert metrics["precision"].compute().item() == pytest.approx(precision)
    assert metrics["accuracy"].compute().item() == pytest.approx(accuracy)
    assert metrics["recall"].compute().item() == pytest.approx(recall)
    f1 = 2 * precision * recall / (precision + recall)
    assert metrics["f1"].compute().item() == pytest.approx(f1)

    # One batched update equals two single updates, and reset starts over.
    batched = MatchingF1()
    batched.update(
        torch.cat([pair1[0], pair2[0]]),
        torch.cat([pair1[1], pair2[1]]),
        N,
        torch.cat([torch.ones(1, 5, dtype=torch.bool), pair2[2]]),
    )
    assert batched.compute().item() == pytest.approx(f1)
    batched.reset()
    batched.update(*pair1[:2], N)
    assert batched.compute().item() == pytest.approx(1 / 3)
