"""The torchmetrics classes over the plain functions of `matching.py` and `registration.py`: state
declared with add_state (summed over processes), arithmetic left to those functions. Only training
(`dfgat.lit`) imports this module, and with it torchmetrics.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from dfgat.metrics.matching import f1_score, matching_scores
from dfgat.metrics.registration import (
    CM_PER_M,
    SUCCESS_RRE_DEG,
    SUCCESS_RTE_M,
    is_success,
    mean_std_from_sums,
    registration_errors,
)


class _MatchingMetric(Metric):
    """Accumulates per-pair precision, accuracy and recall; subclasses report their average over pairs.

    update(matches_q: (B, M), gt_rows: (B, M), num_s: int, src_mask: (B, M) | None); every pair weighs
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

    def update(self, matches_q: Tensor, gt_rows: Tensor, num_s: int, src_mask: Tensor | None = None) -> None:
        precision, accuracy, recall = matching_scores(matches_q, gt_rows, num_s, src_mask)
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


class RegistrationMetrics(Metric):
    """Accumulates RTE, RRE and success over pairs; `compute()` returns a dict of the table's columns.

    update(transform: (B, 4, 4), transform_gt: (B, 4, 4)). Keys: rte_cm, rte_cm_std, rre_deg,
    rre_deg_std (over successful pairs), rte_cm_all, rte_cm_all_std, rre_deg_all, rre_deg_all_std
    (over all pairs), success (fraction), failure_rate (fraction), pairs.
    """

    # a dict of errors (lower is better) and success (higher is better): no one direction
    higher_is_better = None
    is_differentiable = False
    full_state_update = False

    def __init__(self, max_rte_m: float = SUCCESS_RTE_M, max_rre_deg: float = SUCCESS_RRE_DEG, **kwargs: Any):
        super().__init__(**kwargs)
        self.max_rte_m = max_rte_m
        self.max_rre_deg = max_rre_deg
        for name in ("rte", "rre"):
            for subset in ("all", "ok"):
                self.add_state(
                    f"{name}_{subset}_sum",
                    default=torch.tensor(0.0, dtype=torch.float64),
                    dist_reduce_fx="sum",
                )
                self.add_state(
                    f"{name}_{subset}_sq",
                    default=torch.tensor(0.0, dtype=torch.float64),
                    dist_reduce_fx="sum",
                )
        self.add_state("pairs", default=torch.tensor(0), dist_reduce_fx="sum")
        self.add_state("successes", default=torch.tensor(0), dist_reduce_fx="sum")

    def update(self, transform: Tensor, transform_gt: Tensor) -> None:
        rte, rre = registration_errors(transform, transform_gt)
        success = is_success(rte, rre, self.max_rte_m, self.max_rre_deg)
        for name, values in (("rte", rte * CM_PER_M), ("rre", rre)):
            for subset, selected in (("all", values), ("ok", values[success])):
                setattr(self, f"{name}_{subset}_sum", getattr(self, f"{name}_{subset}_sum") + selected.sum())
                setattr(
                    self, f"{name}_{subset}_sq", getattr(self, f"{name}_{subset}_sq") + (selected**2).sum()
                )
        self.pairs += len(rte)
        self.successes += int(success.sum())

    def _mean_std(self, name: str, subset: str, count: Tensor) -> tuple[Tensor, Tensor]:
        return mean_std_from_sums(
            getattr(self, f"{name}_{subset}_sum"), getattr(self, f"{name}_{subset}_sq"), count
        )

    def compute(self) -> dict[str, Tensor]:
        result: dict[str, Tensor] = {}
        for name, unit in (("rte", "cm"), ("rre", "deg")):
            result[f"{name}_{unit}"], result[f"{name}_{unit}_std"] = self._mean_std(
                name, "ok", self.successes
            )
            result[f"{name}_{unit}_all"], result[f"{name}_{unit}_all_std"] = self._mean_std(
                name, "all", self.pairs
            )
        success = self.successes.double() / self.pairs.clamp(min=1)
        result["success"] = success
        result["failure_rate"] = 1.0 - success
        result["pairs"] = self.pairs
        return result
