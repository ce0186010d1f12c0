"""BackboneModule: trains the KPConv backbone on registration pairs and validates it by registration."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torchmetrics import MaxMetric, MeanMetric

from dfgat.geometry.neighbors import PyramidLevel
from dfgat.lit.optim import optimizer_config
from dfgat.losses.descriptor import DescriptorDetectionLoss, correspondences
from dfgat.metrics.registration import MIN_INLIER_RATIO, is_feature_match, selection_score
from dfgat.metrics.torch_metrics import RegistrationMetrics
from dfgat.models.backbone import KPConvBackbone
from dfgat.pipelines.keypoint_registration import register_with_keypoints


def numpy(tensor: Tensor) -> np.ndarray:
    return tensor.detach().cpu().numpy()


def split_outputs(outputs: dict[str, Tensor], lengths: Tensor) -> list[dict[str, Tensor]]:
    """Per-point outputs of stacked clouds -> one dict per cloud (global features dropped)."""
    per_point = {k: torch.split(v, lengths.tolist()) for k, v in outputs.items() if k != "global_feature"}
    return [{k: chunks[b] for k, chunks in per_point.items()} for b in range(len(lengths))]


def pair_losses(
    loss: DescriptorDetectionLoss,
    batch: dict[str, Any],
    outputs: dict[str, Tensor],
    positive_radius: float,
    max_correspondences: int,
    seed: int,
) -> dict[str, Tensor]:
    """The backbone's descriptor and detection loss, averaged over the B pairs of a batch (2B clouds,
    sources first): correspondences within `positive_radius` under the pair's transform, at most
    `max_correspondences` a pair, drawn with `seed`. -> the loss's terms ('loss' and its parts)."""
    pyramid = batch["pyramid"]
    clouds = split_outputs(outputs, pyramid[0].lengths)
    points = torch.split(pyramid[0].points, pyramid[0].lengths.tolist())
    num_pairs = len(batch["transform"])
    generator = torch.Generator(device="cpu").manual_seed(seed)
    totals: dict[str, Tensor] = {}
    for b in range(num_pairs):
        src, ref = clouds[b], clouds[num_pairs + b]
        matches = correspondences(
            points[b],
            points[num_pairs + b],
            batch["transform"][b],
            positive_radius,
            max_correspondences=max_correspondences,
            generator=generator,
        )
        terms = loss(
            src["descriptors"],
            ref["descriptors"],
            src["scores"],
            ref["scores"],
            points[num_pairs + b],
            matches,
        )
        for key, value in terms.items():
            totals[key] = totals.get(key, 0.0) + value / num_pairs
    return totals


def pyramid_batch_to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    """A batch of stacked clouds with its KPConv pyramid (which Lightning cannot move) -> on `device`."""
    moved = {k: v.to(device) if isinstance(v, Tensor) else v for k, v in batch.items() if k != "pyramid"}
    moved["pyramid"] = [level.to(device) for level in batch["pyramid"]]
    return moved


class BackboneModule(L.LightningModule):
    """Wires the backbone, its loss, the optimiser and the validation protocol.

    A batch (see `dfgat.lit.datamodules.BackboneBatch`) holds B pairs stacked as 2B clouds, sources
    first, with their pyramid. Validation registers every pair with RANSAC on the top keypoints and
    reports the inlier ratio, feature-match recall (inlier ratio >= 5 %) and registration success.
    """

    def __init__(
        self,
        backbone: KPConvBackbone,
        backbone_loss: DescriptorDetectionLoss,
        optimizer: Callable[..., torch.optim.Optimizer],
        scheduler: Callable[..., Any] | None = None,
        positive_radius: float = 0.45,
        max_correspondences: int = 512,
        num_keypoints: int = 250,
        keypoint_radius: float = 0.9,
        inlier_radius: float = 1.0,
        inlier_ratio_threshold: float = MIN_INLIER_RATIO,
        ransac_distance: float = 0.6,
        ransac_iterations: int = 50_000,
    ):
        super().__init__()
        # the modules and the optimiser factories are built from the config; keep them out of the
        # checkpoint's hyper-parameters so it loads with torch's safe (weights-only) unpickler
        self.save_hyperparameters(
            logger=False, ignore=["backbone", "backbone_loss", "optimizer", "scheduler"]
        )
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.backbone = backbone
        self.loss = backbone_loss
        self.train_loss = MeanMetric()
        self.registration = RegistrationMetrics()
        self.inlier_ratio = MeanMetric()
        self.feature_match_recall = MeanMetric()
        self.success_best = MaxMetric()

    def forward(self, features: Tensor, pyramid: list[PyramidLevel]) -> dict[str, Tensor]:
        return self.backbone(features, pyramid)

    def _pair_losses(self, batch: dict[str, Any], outputs: dict[str, Tensor]) -> dict[str, Tensor]:
        return pair_losses(
            self.loss,
            batch,
            outputs,
            self.hparams.positive_radius,
            self.hparams.max_correspondences,
            seed=int(self.global_step),
        )

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> Tensor:
        outputs = self(batch["features"], batch["pyramid"])
        terms = self._pair_losses(batch, outputs)
        self.train_loss(terms["loss"].detach())
        size = len(batch["transform"])
        self.log("train/loss", self.train_loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=size)
        for key in (
            "descriptor_loss",
            "detection_loss",
            "feature_match_accuracy",
            "positive_distance",
            "hardest_negative_distance",
        ):
            self.log(f"train/{key}", terms[key].detach(), on_step=False, on_epoch=True, batch_size=size)
        return terms["loss"]

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._evaluate(batch, "val")

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._evaluate(batch, "test")

    def _evaluate(self, batch: dict[str, Any], stage: str) -> None:
        outputs = self(batch["features"], batch["pyramid"])
        terms = self._pair_losses(batch, outputs)
        size = len(batch["transform"])
        self.log(f"{stage}/loss", terms["loss"], on_epoch=True, batch_size=size)
        pyramid = batch["pyramid"]
        clouds = split_outputs({k: v.float() for k, v in outputs.items()}, pyramid[0].lengths)
        points = torch.split(pyramid[0].points, pyramid[0].lengths.tolist())
        estimates = []
        for b in range(size):
            src, ref = clouds[b], clouds[size + b]
            result = register_with_keypoints(
                numpy(points[b]),
                numpy(src["descriptors"]),
                numpy(src["scores"]),
                numpy(points[size + b]),
                numpy(ref["descriptors"]),
                numpy(ref["scores"]),
                transform_gt=numpy(batch["transform"][b]).astype(np.float64),
                num_keypoints=self.hparams.num_keypoints,
                keypoint_radius=self.hparams.keypoint_radius,
                inlier_radius=self.hparams.inlier_radius,
                ransac_distance=self.hparams.ransac_distance,
                ransac_iterations=self.hparams.ransac_iterations,
                src_raw_features=numpy(src["features"]),
                ref_raw_features=numpy(ref["features"]),
            )
            estimates.append(torch.from_numpy(result.transform))
            self.inlier_ratio(result.inlier_ratio)
            self.feature_match_recall(
                float(is_feature_match(result.inlier_ratio, self.hparams.inlier_ratio_threshold))
            )
        self.registration.update(torch.stack(estimates).to(self.device), batch["transform"].double())

    def _log_evaluation(self, stage: str) -> None:
        metrics = self.registration.compute()
        self.log(f"{stage}/inlier_ratio", self.inlier_ratio.compute())
        self.log(f"{stage}/feature_match_recall", self.feature_match_recall.compute())
        for key in ("success", "rte_cm", "rre_deg"):
            self.log(f"{stage}/{key}", metrics[key].float())
        if stage == "val":
            self.success_best(metrics["success"].float())
            self.log("val/success_best", self.success_best.compute())
            # what a fine-tune keeps its best epoch by: success, ties broken by the inlier ratio (a
            # short drive's few val pairs saturate success within an epoch or two)
            self.log("val/selection", selection_score(metrics["success"], self.inlier_ratio.compute()))
        for metric in (self.registration, self.inlier_ratio, self.feature_match_recall):
            metric.reset()

    def on_validation_epoch_end(self) -> None:
        self._log_evaluation("val")

    def on_test_epoch_end(self) -> None:
        self._log_evaluation("test")

    def configure_optimizers(self) -> dict[str, Any]:
        return optimizer_config(self.parameters(), self.optimizer_factory, self.scheduler_factory)

    def transfer_batch_to_device(
        self, batch: dict[str, Any], device: torch.device, dataloader_idx: int
    ) -> dict:
        return pyramid_batch_to_device(batch, device)

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # lets `load_backbone` rebuild the network from the checkpoint alone
        checkpoint["backbone_config"] = dict(self.backbone.config)
