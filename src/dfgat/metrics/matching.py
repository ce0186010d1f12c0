"""Matching precision, accuracy, recall and F1 (REFERENCE section 5, MDGAT's definitions).

Per pair, over its real query keypoints i, with prediction m(i) and ground truth g(i):
valid(i) = m(i) is not none; TP(i) = valid(i) and m(i) = g(i); TN(i) = not valid(i) and g(i) is none;
P = sum TP / sum valid, R = sum TP / #{g(i) not none}, A = (sum TP + sum TN) / M.

Encodings: predictions `matches_q: (B, M)` in 0..N-1, -1 = none (as `extract_matches` returns them);
ground truth `gt_rows: (B, M)` in 0..N, N = `num_s` = dustbin (as `ground_truth_assignment` returns it;
-1 is read as none too).

Zero denominators: a ratio whose denominator is 0 is 0, and the pair still counts in the average.
So a pair with no predicted match has precision 0, a pair without ground-truth matches has recall 0,
and an empty pair scores 0 everywhere. This is the conservative choice: a matcher cannot raise its
average by abstaining. F1 = 2PR / (P + R) is 0 when P + R = 0.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric


def _ratio(numerator: Tensor, denominator: Tensor) -> Tensor:
    """numerator, denominator: (B,) counts -> (B,) float ratio, 0 where the denominator is 0."""
    numerator, denominator = numerator.float(), denominator.float()
    return torch.where(denominator > 0, numerator / denominator.clamp(min=1), torch.zeros_like(numerator))


def matching_scores(
    matches_q: Tensor, gt_rows: Tensor, num_s: int, q_mask: Tensor | None = None
) -> tuple[Tensor, Tensor, Tensor]:
    """Per-pair matching precision, accuracy and recall.

    matches_q: (B, M) long in 0..N-1 or -1, gt_rows: (B, M) long in 0..N (N = num_s = none),
    q_mask: (B, M) bool | None -> (precision: (B,), accuracy: (B,), recall: (B,)) as floats in [0, 1].
    """
    if q_mask is None:
        q_mask = torch.ones_like(matches_q, dtype=torch.bool)
    q_mask = q_mask.to(torch.bool)
    gt_none = (gt_rows < 0) | (gt_rows >= num_s)
    valid = (matches_q >= 0) & q_mask
    true_pos = valid & (matches_q == gt_rows)
    true_neg = ~valid & gt_none & q_mask
    n_true_pos = true_pos.sum(dim=1)
    precision = _ratio(n_true_pos, valid.sum(dim=1))
    accuracy = _ratio(n_true_pos + true_neg.sum(dim=1), q_mask.sum(dim=1))
    recall = _ratio(n_true_pos, (~gt_none & q_mask).sum(dim=1))
    return precision, accuracy, recall


def f1_score(precision: Tensor, recall: Tensor) -> Tensor:
    """precision, recall: (...) -> F1 = 2PR / (P + R), 0 where P + R = 0."""
    total = precision + recall
    return torch.where(total > 0, 2 * precision * recall / total.clamp(min=1e-12), torch.zeros_like(total))


class _MatchingMetric(Metric):
    """Accumulates per-pair precision, accuracy and recall; subclasses report their average over pairs.

    update(matches_q: (B, M), gt_rows: (B, M), num_s: int, q_mask: (B, M) | None); every pair weighs
    the same (macro average over pairs, as the papers report). 0 before any update.
    """

    higher_is_better = True
    is_differentiable = False
    full_state_update = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_state("precision_sum", default=torch.tensor(0.0), dist_reduce_fx="sum")
        self.add_state("accuracy_sum", default=torch.tensor(0.0), dist_reduce_fx="sum")
        self.add_state("recall_sum", default=torch.tensor(0.0), dist_reduce_fx="sum")
        self.add_state("pairs", default=torch.tensor(0), dist_reduce_fx="sum")

    def update(self, matches_q: Tensor, gt_rows: Tensor, num_s: int, q_mask: Tensor | None = None) -> None:
        precision, accuracy, recall = matching_scores(matches_q, gt_rows, num_s, q_mask)
        self.precision_sum += precision.sum()
        self.accuracy_sum += accuracy.sum()
        self.recall_sum += recall.sum()
        self.pairs += precision.numel()

    def _mean(self, total: Tensor) -> Tensor:
        """total: () sum over pairs -> () average over pairs."""
        return total / self.pairs.clamp(min=1)


class MatchingPrecision(_MatchingMetric):
    """Matching precision averaged over pairs."""

    def compute(self) -> Tensor:
        return self._mean(self.precision_sum)


class MatchingAccuracy(_MatchingMetric):
    """Matching accuracy averaged over pairs."""

    def compute(self) -> Tensor:
        return self._mean(self.accuracy_sum)


class MatchingRecall(_MatchingMetric):
    """Matching recall averaged over pairs."""

    def compute(self) -> Tensor:
        return self._mean(self.recall_sum)


class MatchingF1(_MatchingMetric):
    """F1 = 2PR / (P + R) from the pair-averaged precision P and recall R (not an average of F1s)."""

    def compute(self) -> Tensor:
        return f1_score(self._mean(self.precision_sum), self._mean(self.recall_sum))
