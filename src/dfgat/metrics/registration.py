"""Registration metrics: RTE in cm, RRE in degrees, success, inlier ratio and feature-match recall.

Success (registration recall) = RTE < 2 m and RRE < 5 degrees (REFERENCE section 5). Errors are
reported both over the successful pairs (as the papers do) and over all pairs. Units are part of the
contract: RRE is never in radians, RTE is stored in metres and reported in centimetres.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

SUCCESS_RTE_M = 2.0
SUCCESS_RRE_DEG = 5.0


def registration_errors(transform: Tensor, transform_gt: Tensor) -> tuple[Tensor, Tensor]:
    """transform, transform_gt: (B, 4, 4) -> (rte_m: (B,), rre_deg: (B,)).

    RRE = arccos(clip((trace(R^T R*) - 1) / 2, -1, 1)) in degrees; RTE = ||t - t*|| in metres.
    """
    transform, transform_gt = transform.double(), transform_gt.double()
    rte = torch.linalg.norm(transform[:, :3, 3] - transform_gt[:, :3, 3], dim=1)
    trace = torch.einsum("bij,bij->b", transform[:, :3, :3], transform_gt[:, :3, :3])  # trace(R^T R*)
    rre = torch.rad2deg(torch.arccos(torch.clamp((trace - 1.0) / 2.0, -1.0, 1.0)))
    return rte, rre


def is_success(
    rte_m: Tensor, rre_deg: Tensor, max_rte_m: float = SUCCESS_RTE_M, max_rre_deg: float = SUCCESS_RRE_DEG
) -> Tensor:
    """(B,), (B,) -> (B,) bool: RTE < 2 m and RRE < 5 degrees by default."""
    return (rte_m < max_rte_m) & (rre_deg < max_rre_deg)


def inlier_ratio(
    src_matched: Tensor, ref_matched: Tensor, transform_gt: Tensor, inlier_radius: float = 1.0
) -> Tensor:
    """src_matched, ref_matched: (K, 3) matched points, transform_gt: (4, 4) src -> ref -> () the
    fraction of matches whose residual under the ground truth is below `inlier_radius` (0 when K = 0)."""
    if len(src_matched) == 0:
        return torch.zeros((), dtype=torch.float64)
    mapped = src_matched.double() @ transform_gt[:3, :3].double().T + transform_gt[:3, 3].double()
    return (torch.linalg.norm(mapped - ref_matched.double(), dim=1) < inlier_radius).double().mean()


class RegistrationMetrics(Metric):
    """Accumulates RTE, RRE and success over pairs; `compute()` returns a dict of the table's columns.

    update(transform: (B, 4, 4), transform_gt: (B, 4, 4)). Keys: rte_cm, rte_cm_std, rre_deg,
    rre_deg_std (over successful pairs), rte_cm_all, rte_cm_all_std, rre_deg_all, rre_deg_all_std
    (over all pairs), success (fraction), failure_rate (fraction), pairs.
    """

    higher_is_better = True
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
        for name, values in (("rte", rte * 100.0), ("rre", rre)):
            for subset, selected in (("all", values), ("ok", values[success])):
                setattr(self, f"{name}_{subset}_sum", getattr(self, f"{name}_{subset}_sum") + selected.sum())
                setattr(
                    self, f"{name}_{subset}_sq", getattr(self, f"{name}_{subset}_sq") + (selected**2).sum()
                )
        self.pairs += len(rte)
        self.successes += int(success.sum())

    def _mean_std(self, name: str, subset: str, count: Tensor) -> tuple[Tensor, Tensor]:
        if count == 0:
            nan = torch.tensor(float("nan"), dtype=torch.float64)
            return nan, nan
        mean = getattr(self, f"{name}_{subset}_sum") / count
        variance = getattr(self, f"{name}_{subset}_sq") / count - mean**2
        return mean, variance.clamp(min=0).sqrt()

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
