"""MatcherModule: trains the DFGAT matcher on keypoint pairs and reports Table 1's matching metrics."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor, nn
from torchmetrics import MaxMetric, MeanMetric, SumMetric

from dfgat.geometry.ransac import ransac_on_correspondences
from dfgat.lit.optim import optimizer_config
from dfgat.metrics.registration import selection_score
from dfgat.metrics.torch_metrics import (
    MatchingAccuracy,
    MatchingF1,
    MatchingPrecision,
    MatchingRecall,
    RegistrationMetrics,
)
from dfgat.models.assignment import check_rule, extract_matches, ground_truth_assignment, matchable_share
from dfgat.models.attention import set_attention_kernel
from dfgat.models.encoders import plain_config
from dfgat.models.matcher import DFGATMatcher

# where a width mismatch between the encoder and the cache is fixed in the configs
_DIM_SETTINGS = {
    "descriptors": "cache_features.descriptor_dim",
    "global_feature": "cache_features.global_dim",
}


def threshold_key(threshold: float) -> str:
    """0.2 -> 'f1@0.2': the logged name of the F1 at one confidence threshold."""
    return f"f1@{threshold:g}"


class _StageMetrics(nn.Module):
    """Precision, accuracy, recall and F1 at the module's threshold, F1 at each candidate threshold,
    and the mean loss, for one stage (val or test)."""

    def __init__(self, thresholds: Sequence[float]):
        super().__init__()
        self.precision = MatchingPrecision()
        self.accuracy = MatchingAccuracy()
        self.recall = MatchingRecall()
        self.f1 = MatchingF1()
        self.threshold_f1 = nn.ModuleList(MatchingF1() for _ in thresholds)
        self.loss = MeanMetric()
        self.matchable_share = MeanMetric()  # over the pairs scored
        self.pairs_left_out = SumMetric()  # below min_positive_share
        self.registration = RegistrationMetrics()  # poses from the matcher's candidates, every pair

    def main(self) -> dict[str, nn.Module]:
        return {"precision": self.precision, "accuracy": self.accuracy, "recall": self.recall, "f1": self.f1}

    def reset(self) -> None:
        for metric in (
            *self.main().values(),
            *self.threshold_f1,
            self.loss,
            self.matchable_share,
            self.pairs_left_out,
            self.registration,
        ):
            metric.reset()


def candidate_rows(
    log_assignment: Tensor, src_mask: Tensor, ref_mask: Tensor, count: int
) -> list[np.ndarray]:
    """The matcher's pose candidates as the registration pipeline takes them: each real row's best
    real column, the `count` most confident rows of each pair.

    log_assignment: (B, M+1, N+1), src_mask: (B, M), ref_mask: (B, N) -> per pair (K, 2) int64
    (src index, ref index), K <= count. Dustbin mass does not hide a row's best column, so a matcher
    that abstains (matches nothing mutually) still proposes candidates: its poses are scored too."""
    scores = log_assignment[:, :-1, :-1].float().masked_fill(~ref_mask[:, None, :], float("-inf"))
    best, columns = scores.max(dim=2)
    best = best.masked_fill(~src_mask, float("-inf"))
    candidates = []
    for b in range(len(best)):
        rows = torch.argsort(best[b], descending=True)[:count]
        rows = rows[torch.isfinite(best[b, rows])]
        candidates.append(torch.stack([rows, columns[b, rows]], dim=1).cpu().numpy().astype(np.int64))
    return candidates


class MatcherModule(L.LightningModule):
    """Wires the matcher, its loss, the optimiser and the matching metrics.

    A batch (see `dfgat.data.keypoint_dataset.PadCollate`) holds src (source) and ref (reference)
    padded keypoint tensors with masks and `transform` (B, 4, 4) mapping src into ref. The ground-truth
    assignment is computed in the step by `gt_rule` (`mutual`: mutual nearest neighbours within
    `match_radius` metres; `mdgat`: each side's nearest within it, `dfgat.models.assignment`), for the
    loss and the metrics alike. Validation and test score only pairs whose matchable share (source
    keypoints with a partner) is at least `min_positive_share` (MDGAT drops test pairs under 10 %).
    Matches are mutual argmaxes with confidence above `match_threshold`; validation and test also
    score every threshold of `thresholds_for_best` and report the best one, to choose the threshold.

    Validation and test also register every pair from the matcher's `pose_candidates` most
    confident rows (RANSAC, seeded, `pose_ransac_distance` m): {val,test}/success, rte_cm, rre_deg,
    the yardstick a fine-tune keeps its best epoch by (`monitor: val/success`), which a matcher that
    learned to abstain cannot win the way it wins a loss.

    Logs train/loss; {val,test}/{loss,precision,accuracy,recall,f1}, {val,test}/matchable_share (the
    share of keypoints with a partner: at most that many can be matched correctly), {val,test}/pairs_left_out, {val,test}/f1@<t>,
    {val,test}/best_threshold, {val,test}/f1_at_best_threshold; val/f1_best (the best val/f1 of
    all epochs so far, kept in the checkpoint so a resumed run continues it). Metrics are averaged
    over pairs (see `dfgat.metrics.torch_metrics`).

    `schedule` is the decay schedule as configured ({name, self_k, cross_k}, `conf/model/schedule`),
    kept with the hyper-parameters so a checkpoint names it; the graph network is built from it by
    the config (`model.matcher.gnn.schedule`), not here. `attention_kernel` is how the attention
    computes during this run (`dfgat.models.attention.topk_attention`): "gathered" repeats runs made
    before the fused kernel bit for bit; bundles do not record it.
    """

    # constructor arguments that are modules or factories: built from the config, never stored
    networks_and_factories: tuple[str, ...] = ("matcher", "loss", "optimizer", "scheduler")

    def __init__(
        self,
        matcher: DFGATMatcher,
        loss: nn.Module,
        optimizer: Callable[..., torch.optim.Optimizer],
        scheduler: Callable[..., Any] | None = None,
        match_radius: float = 0.5,
        match_threshold: float = 0.0,
        gt_rule: str = "mutual",
        min_positive_share: float = 0.0,
        thresholds_for_best: Sequence[float] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5),
        schedule: Mapping[str, Any] | None = None,
        attention_kernel: str = "fused",
        pose_candidates: int = 128,
        pose_ransac_distance: float = 0.6,
        pose_ransac_iterations: int = 2000,
        scheduler_monitor: str | None = "val/f1",
    ):
        super().__init__()
        # the modules and the optimiser factories are built from the config; keep them out of the
        # checkpoint's hyper-parameters so it loads with torch's safe (weights-only) unpickler
        self.save_hyperparameters(logger=False, ignore=list(self.networks_and_factories))
        check_rule(gt_rule)
        # plain Python values only (the config hands over OmegaConf containers)
        self.thresholds = [float(t) for t in thresholds_for_best]
        self.hparams.thresholds_for_best = list(self.thresholds)
        self.hparams.schedule = plain_config(schedule) if schedule is not None else None
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.scheduler_monitor = scheduler_monitor  # what a ReduceLROnPlateau scheduler steps on
        self.matcher = matcher
        set_attention_kernel(self.matcher, attention_kernel)
        self.loss = loss
        self.train_loss = MeanMetric()
        self.stage_metrics = nn.ModuleDict(
            {stage: _StageMetrics(self.thresholds) for stage in ("val", "test")}
        )
        self.f1_best = MaxMetric()
        self.f1_best.persistent(True)

    def forward(self, src: Mapping[str, Tensor], ref: Mapping[str, Tensor]) -> tuple[Tensor, Tensor]:
        """-> scores: (B, M, N), log_assignment: (B, M+1, N+1)."""
        return self.matcher(src, ref)

    def setup(self, stage: str) -> None:
        # a cache from another backbone has other widths: say so now, not as a shape error mid-epoch
        dims = getattr(getattr(self.trainer, "datamodule", None), "feature_dims", None)
        if not dims:
            return
        for key, width in getattr(self.matcher.encoder, "input_dims", {}).items():
            if key in dims and dims[key] != width:
                setting = _DIM_SETTINGS.get(key, key)
                raise ValueError(
                    f"the {getattr(self.matcher.encoder, 'name', 'matcher')} encoder was built for {key} of width "
                    f"{width}, but the keypoint cache holds width {dims[key]}: set {setting}={dims[key]}"
                )

    def _step(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        return self._match_step(batch["src"], batch["ref"], batch["transform"])

    def _match_step(
        self, src: Mapping[str, Tensor], ref: Mapping[str, Tensor], transform: Tensor
    ) -> dict[str, Tensor]:
        """Padded keypoint batches and their (B, 4, 4) transforms -> the loss, the assignment, the
        ground-truth rows and the masks."""
        _, log_assignment = self.matcher(src, ref)
        # ground truth in float32 whatever the precision setting: bfloat16 steps by 0.25 m between
        # 32 and 64 m, which would move keypoints across the 0.5 m match radius
        with torch.autocast(device_type=self.device.type, enabled=False):
            gt_rows, gt_cols = ground_truth_assignment(
                src["xyz"].float(),
                ref["xyz"].float(),
                transform.float(),
                self.hparams.match_radius,
                src["mask"],
                ref["mask"],
                rule=self.hparams.gt_rule,
            )
            loss = self.loss(log_assignment.float(), gt_rows, gt_cols, src["mask"], ref["mask"])
        return {
            "loss": loss,
            "log_assignment": log_assignment,
            "gt_rows": gt_rows,
            "src_mask": src["mask"],
            "ref_mask": ref["mask"],
            "src_xyz": src["xyz"],
            "ref_xyz": ref["xyz"],
            "transform": transform,
        }

    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> Tensor:
        out = self._step(batch)
        self.train_loss(out["loss"].detach())
        self.log(
            "train/loss",
            self.train_loss,
            on_step=True,
            on_epoch=True,
            prog_bar=True,
            batch_size=len(batch["transform"]),
        )
        return out["loss"]

    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        self._evaluate(batch, "val")

    def test_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        self._evaluate(batch, "test")

    def _evaluate(self, batch: Mapping[str, Any], stage: str) -> None:
        self._score(self._step(batch), stage)

    def _score(self, out: Mapping[str, Tensor], stage: str) -> None:
        """One batch's step outputs -> the stage's matching metrics (pairs under the positive share left out)."""
        metrics = self.stage_metrics[stage]
        metrics.loss.update(out["loss"].detach())
        src_mask, ref_mask = out["src_mask"], out["ref_mask"]
        self._register(out, metrics)
        num_s = ref_mask.shape[1]
        share = matchable_share(out["gt_rows"], num_s, src_mask)
        keep = share >= self.hparams.min_positive_share
        metrics.pairs_left_out.update((~keep).sum())
        if not keep.any():
            return
        log_assignment, gt_rows = out["log_assignment"][keep], out["gt_rows"][keep]
        src_mask, ref_mask = src_mask[keep], ref_mask[keep]
        metrics.matchable_share.update(share[keep])
        matches, _ = extract_matches(log_assignment, self.hparams.match_threshold, src_mask, ref_mask)
        for metric in metrics.main().values():
            metric.update(matches, gt_rows, num_s, src_mask)
        for threshold, metric in zip(self.thresholds, metrics.threshold_f1):
            at_threshold, _ = extract_matches(log_assignment, threshold, src_mask, ref_mask)
            metric.update(at_threshold, gt_rows, num_s, src_mask)

    def _register(self, out: Mapping[str, Tensor], metrics: _StageMetrics) -> None:
        """Every pair's pose from the matcher's candidates -> the stage's registration metrics."""
        candidates = candidate_rows(
            out["log_assignment"], out["src_mask"], out["ref_mask"], self.hparams.pose_candidates
        )
        estimates = []
        for b, pairs in enumerate(candidates):
            result = ransac_on_correspondences(
                out["src_xyz"][b].float().cpu().numpy(),
                out["ref_xyz"][b].float().cpu().numpy(),
                pairs,
                distance=self.hparams.pose_ransac_distance,
                max_iteration=self.hparams.pose_ransac_iterations,
                seed=b,
            )
            estimates.append(torch.from_numpy(result.transformation))
        metrics.registration.update(torch.stack(estimates).double(), out["transform"].double().cpu())

    def _log_stage(self, stage: str) -> None:
        metrics = self.stage_metrics[stage]
        self.log(f"{stage}/loss", metrics.loss.compute())
        registration = metrics.registration.compute() if int(metrics.registration.pairs) > 0 else None
        if registration is not None:
            for key in ("success", "rte_cm", "rre_deg"):
                self.log(f"{stage}/{key}", registration[key].float())
        values = {name: metric.compute() for name, metric in metrics.main().items()}
        for name, value in values.items():
            self.log(f"{stage}/{name}", value)
        self.log(f"{stage}/matchable_share", metrics.matchable_share.compute())
        self.log(f"{stage}/pairs_left_out", metrics.pairs_left_out.compute())
        if self.thresholds:
            threshold_f1 = torch.stack([metric.compute() for metric in metrics.threshold_f1])
            for threshold, value in zip(self.thresholds, threshold_f1):
                self.log(f"{stage}/{threshold_key(threshold)}", value)
            best = int(threshold_f1.argmax())
            self.log(f"{stage}/best_threshold", self.thresholds[best])
            self.log(f"{stage}/f1_at_best_threshold", threshold_f1[best])
        if stage == "val" and not self.trainer.sanity_checking:
            self.f1_best(values["f1"])
            self.log("val/f1_best", self.f1_best.compute())
        if stage == "val" and registration is not None:
            # a fine-tune's best epoch: success, ties broken by F1 (a matcher still learning to match
            # after its poses saturate is the better one to keep)
            self.log("val/selection", selection_score(registration["success"], values["f1"]))
        metrics.reset()

    def on_validation_epoch_end(self) -> None:
        self._log_stage("val")

    def on_test_epoch_end(self) -> None:
        self._log_stage("test")

    def configure_optimizers(self) -> dict[str, Any]:
        return optimizer_config(
            self.parameters(), self.optimizer_factory, self.scheduler_factory, monitor=self.scheduler_monitor
        )

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # lets `dfgat.models.matcher.build_matcher` rebuild the network from the checkpoint alone
        checkpoint["matcher_config"] = self.matcher.config
