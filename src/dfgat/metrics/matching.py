"""Matching precision, accuracy, recall and F1 (MDGAT's definitions).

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

Plain functions; their torchmetrics classes are in `dfgat.metrics.torch_metrics`.
"""

from __future__ import annotations

import torch
from torch import Tensor


def _ratio(numerator: Tensor, denominator: Tensor) -> Tensor:
    """numerator, denominator: (B,) counts -> (B,) float ratio, 0 where the denominator is 0."""
    numerator, denominator = numerator.float(), denominator.float()
    return torch.where(denominator > 0, numerator / denominator.clamp(min=1), torch.zeros_like(numerator))


def matching_scores(
    matches_q: Tensor, gt_rows: Tensor, num_s: int, src_mask: Tensor | None = None
) -> tuple[Tensor, Tensor, Tensor]:
    """Per-pair matching precision, accuracy and recall.

    matches_q: (B, M) long in 0..N-1 or -1, gt_rows: (B, M) long in 0..N (N = num_s = none),
    src_mask: (B, M) bool | None -> (precision: (B,), accuracy: (B,), recall: (B,)) as floats in [0, 1].
    """
    if src_mask is None:
        src_mask = torch.ones_like(matches_q, dtype=torch.bool)
    src_mask = src_mask.to(torch.bool)
    gt_none = (gt_rows < 0) | (gt_rows >= num_s)
    valid = (matches_q >= 0) & src_mask
    true_pos = valid & (matches_q == gt_rows)
    true_neg = ~valid & gt_none & src_mask
    n_true_pos = true_pos.sum(dim=1)
    precision = _ratio(n_true_pos, valid.sum(dim=1))
    accuracy = _ratio(n_true_pos + true_neg.sum(dim=1), src_mask.sum(dim=1))
    recall = _ratio(n_true_pos, (~gt_none & src_mask).sum(dim=1))
    return precision, accuracy, recall


def f1_score(precision: Tensor, recall: Tensor) -> Tensor:
    """precision, recall: (...) -> F1 = 2PR / (P + R), 0 where P + R = 0."""
    total = precision + recall
    return torch.where(total > 0, 2 * precision * recall / total.clamp(min=1e-12), torch.zeros_like(total))
