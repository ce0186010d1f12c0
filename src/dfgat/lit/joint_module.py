"""JointModule: the backbone and the matcher trained together through the matching loss (the paper's
stated future work). Keypoints are chosen on the backbone's dense outputs inside the step and their
descriptors and detection scores gathered inside the autograd graph, so the assignment's loss reaches
the backbone's parameters; the backbone's own descriptor + detection loss can be added to keep its
dense features from drifting away from what registration's fine stage needs."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from torch import Tensor, nn
from torchmetrics import MeanMetric

from dfgat.lit.backbone_module import pair_losses, pyramid_batch_to_device, split_outputs
from dfgat.lit.matcher_module import MatcherModule
from dfgat.lit.optim import optimizer_config
from dfgat.losses.descriptor import DescriptorDetectionLoss
from dfgat.metrics.keypoints import keypoint_repeatability
from dfgat.models.backbone import KPConvBackbone
from dfgat.models.keypoints import gather_keypoints, select_keypoints
from dfgat.models.matcher import DFGATMatcher

# encoders whose inputs the backbone gives in the step (FPFH and raw patches are not learned features)
JOINT_INPUTS = frozenset({"descriptors", "global_feature"})


class JointModule(MatcherModule):
    """MatcherModule's loss, metrics and logs, on keypoints the backbone finds in the step.

    A batch is the backbone's (`dfgat.lit.datamodules.KittiPairDataModule`): B pairs stacked as 2B
    voxelised clouds, sources first, with their KPConv pyramid and `transform` (B, 4, 4). Each cloud's
    top `num_keypoints` keypoints (`dfgat.models.keypoints.select_keypoints`, the extraction's rule)
    are gathered with their descriptors and scores (`gather_keypoints`) and matched as in
    MatcherModule. The index choice is discrete and carries no gradient; the gathered descriptors and
    scores do. Loss = matching loss + backbone_loss_weight * the backbone's descriptor/detection loss
    (skipped when backbone_loss is None or the weight is 0).

    `freeze_backbone_norm=True` trains the backbone's weights but keeps its batch-norm statistics.
    `train_backbone=False` trains the matcher alone on the same online pairs (the backbone frozen,
    its batch-norm statistics too): the control that isolates what the backbone's gradients add.
    The backbone learns at `backbone_lr` (its own parameter group), the matcher at the optimiser's lr.

    Logs MatcherModule's figures plus {val,test}/repeatability (one-way at 0.5 m, top keypoints) and
    train/matching_loss, train/backbone_loss.
    """

    networks_and_factories = (*MatcherModule.networks_and_factories, "backbone", "backbone_loss")

    def __init__(
        self,
        backbone: KPConvBackbone,
        matcher: DFGATMatcher,
        loss: nn.Module,
        optimizer: Callable[..., torch.optim.Optimizer],
        scheduler: Callable[..., Any] | None = None,
        backbone_loss: DescriptorDetectionLoss | None = None,
        backbone_loss_weight: float = 1.0,
        backbone_lr: float = 1.0e-5,
        train_backbone: bool = True,
        freeze_backbone_norm: bool = False,
        num_keypoints: int = 256,
        keypoint_radius: float = 1.5,
        positive_radius: float = 0.75,
        max_correspondences: int = 512,
        match_radius: float = 0.5,
        match_threshold: float = 0.0,
        gt_rule: str = "mutual",
        min_positive_share: float = 0.0,
        thresholds_for_best: Sequence[float] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5),
        schedule: Mapping[str, Any] | None = None,
        attention_kernel: str = "fused",
        scheduler_monitor: str | None = "val/f1",
    ):
        super().__init__(
            matcher,
            loss,
            optimizer,
            scheduler,
            match_radius=match_radius,
            match_threshold=match_threshold,
            gt_rule=gt_rule,
            min_positive_share=min_positive_share,
            thresholds_for_best=thresholds_for_best,
            schedule=schedule,
            attention_kernel=attention_kernel,
            scheduler_monitor=scheduler_monitor,
        )
        unsupported = set(getattr(matcher.encoder, "input_dims", {})) - JOINT_INPUTS
        if unsupported:
            raise ValueError(
                f"joint training needs an encoder that reads the backbone's outputs; the "
                f"{getattr(matcher.encoder, 'name', 'given')} encoder reads {sorted(unsupported)} "
                "(use model/encoder=dfgat or global)"
            )
        self.backbone = backbone
        self.backbone_loss = backbone_loss
        self.backbone.requires_grad_(train_backbone)
        self.repeatability = nn.ModuleDict({stage: MeanMetric() for stage in ("val", "test")})

    def on_train_batch_start(self, batch: Any, batch_idx: int) -> None:
        # Lightning puts every submodule back in training mode after each validation, so this is set
        # per batch: a frozen backbone keeps its batch-norm statistics too; with freeze_backbone_norm
        # the trained backbone keeps the statistics it starts with (a fine-tune on a few pairs would
        # otherwise move them, and every descriptor with them)
        if not self.hparams.train_backbone:
            self.backbone.eval()
        elif self.hparams.freeze_backbone_norm:
            for module in self.backbone.modules():
                if isinstance(module, nn.BatchNorm1d):
                    module.eval()

    def describe(
        self, batch: Mapping[str, Any]
    ) -> tuple[dict[str, Tensor], dict[str, Tensor], dict[str, Tensor]]:
        """The backbone on the batch's 2B clouds -> (dense outputs, src keypoints, ref keypoints), the
        keypoint batches as `gather_keypoints` makes them."""
        pyramid = batch["pyramid"]
        outputs = self.backbone(batch["features"], pyramid)
        clouds = split_outputs(outputs, pyramid[0].lengths)
        for cloud, points, global_feature in zip(
            clouds, torch.split(pyramid[0].points, pyramid[0].lengths.tolist()), outputs["global_feature"]
        ):
            cloud["points"], cloud["global_feature"] = points, global_feature
        indices = [
            select_keypoints(
                cloud["points"],
                cloud["features"],
                cloud["scores"],
                radius=self.hparams.keypoint_radius,
                num_keypoints=self.hparams.num_keypoints,
            )
            for cloud in clouds
        ]
        size, count = len(batch["transform"]), self.hparams.num_keypoints
        src = gather_keypoints(clouds[:size], indices[:size], count)
        ref = gather_keypoints(clouds[size:], indices[size:], count)
        return outputs, src, ref

    def _step(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        outputs, src, ref = self.describe(batch)
        out = self._match_step(src, ref, batch["transform"])
        out["matching_loss"] = out["loss"].detach()
        weight = float(self.hparams.backbone_loss_weight)
        # in training only: val/loss and test/loss stay the matching loss, comparable with dfgat-train's
        if self.training and self.backbone_loss is not None and weight > 0 and self.hparams.train_backbone:
            terms = pair_losses(
                self.backbone_loss,
                batch,
                outputs,
                self.hparams.positive_radius,
                self.hparams.max_correspondences,
                seed=int(self.global_step),
            )
            out["backbone_loss"] = terms["loss"].detach()
            out["loss"] = out["loss"] + weight * terms["loss"]
        out["src_xyz"], out["ref_xyz"] = src["xyz"].detach(), ref["xyz"].detach()
        out["transform"] = batch["transform"]
        return out

    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> Tensor:
        out = self._step(batch)
        size = len(batch["transform"])
        self.train_loss(out["loss"].detach())
        self.log("train/loss", self.train_loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=size)
        for key in ("matching_loss", "backbone_loss"):
            if key in out:
                self.log(f"train/{key}", out[key], on_step=False, on_epoch=True, batch_size=size)
        return out["loss"]

    def _evaluate(self, batch: Mapping[str, Any], stage: str) -> None:
        out = self._step(batch)
        self._score(out, stage)
        for b in range(len(out["transform"])):
            src = out["src_xyz"][b][out["src_mask"][b]].cpu().numpy()
            ref = out["ref_xyz"][b][out["ref_mask"][b]].cpu().numpy()
            transform = out["transform"][b].double().cpu().numpy()
            self.repeatability[stage].update(keypoint_repeatability(src, ref, transform))

    def _log_stage(self, stage: str) -> None:
        self.log(f"{stage}/repeatability", self.repeatability[stage].compute())
        self.repeatability[stage].reset()
        super()._log_stage(stage)

    def configure_optimizers(self) -> dict[str, Any]:
        groups = [{"params": list(self.matcher.parameters())}]
        if self.hparams.train_backbone:
            groups.append({"params": list(self.backbone.parameters()), "lr": float(self.hparams.backbone_lr)})
        return optimizer_config(
            groups, self.optimizer_factory, self.scheduler_factory, monitor=self.scheduler_monitor
        )

    def transfer_batch_to_device(
        self, batch: dict[str, Any], device: torch.device, dataloader_idx: int
    ) -> dict[str, Any]:
        return pyramid_batch_to_device(batch, device)

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # a joint checkpoint reads as a backbone checkpoint and as a matcher checkpoint alike
        # (dfgat-eval backbone_ckpt=... matcher_ckpt=..., python -m dfgat.weights export)
        super().on_save_checkpoint(checkpoint)
        checkpoint["backbone_config"] = dict(self.backbone.config)
