"""Lightning callbacks of the training entry points (configured in conf/callbacks/default.yaml)."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.loggers import CSVLogger, Logger, TensorBoardLogger, WandbLogger

from dfgat.models.assignment import extract_matches, ground_truth_assignment
from dfgat.viz.matches import draw_matches, write_png

log = logging.getLogger(__name__)
# the loggers that keep pictures (see _log_image)
_IMAGE_LOGGERS = (TensorBoardLogger, WandbLogger, CSVLogger)


class LastCheckpoint(L.Callback):
    """Writes `<dirpath>/<filename>` with the true last state of training: after every training epoch
    (validation included), when training ends (max_epochs, max_time, early stop) and when it is
    interrupted (Ctrl-C, SIGTERM, an exception), so a resumed run loses at most the epoch in progress.

    Why not ModelCheckpoint(save_last=True): Lightning 2.6 writes `last.ckpt` only when it also writes a
    top-k checkpoint, i.e. only when the monitored metric improves; a saturated metric then freezes
    `last.ckpt` at an early epoch and a resume silently restarts there. Written to a temporary file and
    renamed, so a kill during the write leaves the previous `last.ckpt` intact.
    """

    def __init__(self, dirpath: str | Path, filename: str = "last.ckpt"):
        self.path = Path(dirpath) / filename
        self._saved_step: int | None = None

    def save(self, trainer: L.Trainer) -> None:
        if trainer.sanity_checking or self._saved_step == trainer.global_step:
            return
        tmp = self.path.with_name(self.path.name + ".tmp")
        # the whole state (optimiser, schedulers, callbacks): a resume needs it; said, so Lightning does not log its default
        trainer.save_checkpoint(
            tmp, weights_only=False
        )  # collective under DDP: every rank calls it, rank 0 writes
        if trainer.is_global_zero:
            os.replace(tmp, self.path)
        self._saved_step = trainer.global_step

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.save(trainer)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.save(trainer)

    def on_exception(
        self, trainer: L.Trainer, pl_module: L.LightningModule, exception: BaseException
    ) -> None:
        # a collective save could wait forever on ranks that died; one process can always write
        if trainer.world_size == 1 and trainer.global_step > 0:
            self.save(trainer)


class MatchPictureLogger(L.Callback):
    """A Figure-3 picture of the matcher's matches on the first `max_pairs` validation pairs, at the
    end of every `every_n_epochs`-th epoch's validation (epochs n, 2n, ... counted from 1; an epoch
    without validation draws nothing, nor does the sanity check).

    The keypoint cache holds no raw scans, so the keypoints of both clouds stand for the clouds. The
    source is drawn aligned by the ground-truth transform; a match is correct (green) when it is the
    ground-truth assignment the matching metrics use (mutual nearest neighbours within the module's
    `match_radius`), wrong (red) otherwise; matches are the module's mutual argmaxes above its
    `match_threshold`. Several pairs are drawn side by side in one picture.

    Logged as `tag` to TensorBoard (add_image) and Weights & Biases (log_image), and written as
    <log_dir>/match_pictures/epoch_XXX.png (XXX: the 0-based epoch, as in checkpoint names) next to a
    CSVLogger's metrics. Does nothing for a module without a `matcher` (the backbone) or when no
    logger takes images; runs on the global-zero process only.
    """

    def __init__(self, every_n_epochs: int = 5, max_pairs: int = 1, tag: str = "val/match_picture"):
        if every_n_epochs < 1 or max_pairs < 1:
            raise ValueError(f"every_n_epochs={every_n_epochs} and max_pairs={max_pairs} must be at least 1")
        self.every_n_epochs = every_n_epochs
        self.max_pairs = max_pairs
        self.tag = tag

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or not trainer.is_global_zero:
            return
        if (trainer.current_epoch + 1) % self.every_n_epochs:
            return
        matcher = getattr(pl_module, "matcher", None)
        loggers = [logger for logger in trainer.loggers if isinstance(logger, _IMAGE_LOGGERS)]
        if matcher is None or not loggers:
            return
        batch = self.first_pairs(trainer)
        if batch is None:
            return
        image = self.render(
            pl_module, matcher, pl_module.transfer_batch_to_device(batch, pl_module.device, 0)
        )
        for logger in loggers:
            _log_image(logger, self.tag, image, trainer)

    def first_pairs(self, trainer: L.Trainer) -> Mapping[str, Any] | None:
        """The first `max_pairs` items of the (first) validation dataset, collated as the loader does."""
        loader = trainer.val_dataloaders
        if isinstance(loader, Mapping):
            loader = next(iter(loader.values()), None)
        elif isinstance(loader, (list, tuple)):
            loader = loader[0] if loader else None
        dataset = getattr(loader, "dataset", None)
        if dataset is None or not hasattr(dataset, "__len__") or len(dataset) == 0:
            return None
        batch = loader.collate_fn([dataset[i] for i in range(min(self.max_pairs, len(dataset)))])
        if not isinstance(batch, Mapping) or not {"src", "ref", "transform"} <= set(batch):
            return None
        return batch

    @staticmethod
    def render(
        pl_module: L.LightningModule, matcher: torch.nn.Module, batch: Mapping[str, Any]
    ) -> np.ndarray:
        """A padded batch (see `dfgat.data.keypoint_dataset.PadCollate`) of B pairs
        -> (H, B * W, 3) uint8: one `draw_matches` picture per pair, side by side."""
        hparams = pl_module.hparams
        src, ref = batch["src"], batch["ref"]
        was_training = matcher.training
        matcher.eval()
        try:
            with torch.no_grad():
                _, log_assignment = matcher(src, ref)
        finally:
            matcher.train(was_training)
        src_matches, _ = extract_matches(
            log_assignment.float(), float(hparams.get("match_threshold", 0.0)), src["mask"], ref["mask"]
        )
        gt_rows, _ = ground_truth_assignment(
            src["xyz"].float(),
            ref["xyz"].float(),
            batch["transform"].float(),
            float(hparams.get("match_radius", 0.5)),
            src["mask"],
            ref["mask"],
        )
        pictures = []
        for b in range(len(src_matches)):
            # padding follows the real keypoints, so cache indices and padded indices agree
            src_xyz = src["xyz"][b][src["mask"][b]].cpu().numpy()
            ref_xyz = ref["xyz"][b][ref["mask"][b]].cpu().numpy()
            rows = torch.nonzero(src_matches[b] >= 0).squeeze(1)
            columns = src_matches[b][rows]
            matches = torch.stack([rows, columns], dim=1).cpu().numpy()
            correct = (gt_rows[b][rows] == columns).cpu().numpy()
            transform = batch["transform"][b].double().cpu().numpy()
            pictures.append(draw_matches(src_xyz, ref_xyz, transform, src_xyz, ref_xyz, matches, correct))
        return np.concatenate(pictures, axis=1)


def _log_image(logger: Logger, tag: str, image: np.ndarray, trainer: L.Trainer) -> None:
    """image: (H, W, 3) uint8 -> `logger`, in the way that logger keeps images."""
    if isinstance(logger, TensorBoardLogger):
        logger.experiment.add_image(tag, image, trainer.global_step, dataformats="HWC")
    elif isinstance(logger, WandbLogger):
        logger.log_image(key=tag, images=[image], step=trainer.global_step)
    elif isinstance(logger, CSVLogger):
        write_png(Path(logger.log_dir) / "match_pictures" / f"epoch_{trainer.current_epoch:03d}.png", image)


class RealPairsValidation(L.Callback):
    """Registers real pairs with the backbone being trained at every `every_n_epochs`-th validation and
    logs the figures beside the synthetic ones, so the training log holds both (model
    selection: the default monitor stays synthetic, `monitor=real/success` selects on these).

    root: a scan folder with a pairs file or a folder of such drives (`dfgat.data.scan_folders`, e.g.
    the shared real dev drives); pairs with ICP fitness under `min_fitness` are left out and at most
    `max_pairs_per_set` per drive kept, evenly spaced. Each pair: the backbone's top keypoints of both
    scans, RANSAC over their descriptor matches (D3Feat's protocol, as the module's own validation:
    the benchmark's keypoints_ransac row), the source turned to its seeded random heading when
    `robustness`. The pairs, headings and figures are dfgat-eval's (`dfgat.eval.runner`): the same
    `seed` turns the same pairs the same way as `dfgat-eval data=real_dev robustness=true seed=...`.
    Logs real/success (%), real/repeatability (%, one-way at 0.5 m), real/inlier_ratio (%, the
    mutual matches within 1 m). A missing root is warned about once and skipped, so a config that
    names the shared drives runs anywhere.
    """

    # the benchmark row it runs: the backbone's keypoints and RANSAC, nothing trained after them
    method = "keypoints_ransac"

    def __init__(
        self,
        root: str | Path,
        every_n_epochs: int = 1,
        max_pairs_per_set: int | None = 5,
        min_fitness: float = 0.3,
        num_keypoints: int = 256,
        keypoint_radius: float = 1.5,
        ransac_distance: float = 1.0,
        ransac_iterations: int = 50_000,
        robustness: bool = True,
        seed: int = 0,
    ):
        self.root = Path(root).expanduser()
        self.every_n_epochs = every_n_epochs
        self.max_pairs_per_set = max_pairs_per_set
        self.min_fitness = min_fitness
        self.num_keypoints = num_keypoints
        self.keypoint_radius = keypoint_radius
        self.ransac_distance = ransac_distance
        self.ransac_iterations = ransac_iterations
        self.robustness = robustness
        self.seed = seed
        self._dataset: Any = None
        self._warned = False

    def _pairs(self) -> Any:
        from dfgat.data.scan_folders import PairFolderDataset

        if self._dataset is None:
            self._dataset = PairFolderDataset(self.root, self.min_fitness, self.max_pairs_per_set)
        return self._dataset

    def benchmark_pairs(self) -> Any:
        """The pairs as the runner reads them (`dfgat.eval.pairs.BenchmarkPairs`): the sources turned
        by dfgat-eval's heading generator under `seed` when `robustness`."""
        from dfgat.eval.pairs import BenchmarkPairs

        dataset = self._pairs()
        return BenchmarkPairs(dataset, dataset.pairs(), self.seed, self.robustness)

    def evaluate(self, backbone: torch.nn.Module) -> dict[str, float]:
        """The backbone (eval mode) on the pairs -> {'real/success', 'real/repeatability',
        'real/inlier_ratio'} in percent."""
        from dfgat.eval.benchmark import (
            BackboneKeypoints,
            BenchmarkSettings,
            RegistrationBenchmark,
            summarise,
        )
        from dfgat.eval.loop import evaluate_pairs
        from dfgat.pipelines.describe import DescriptionSettings

        keypoints = BackboneKeypoints(
            backbone,
            DescriptionSettings(num_keypoints=self.num_keypoints, keypoint_radius=self.keypoint_radius),
            next(backbone.parameters()).device,
        )
        settings = BenchmarkSettings(
            keypoint_ransac_distance=self.ransac_distance,
            keypoint_ransac_iterations=self.ransac_iterations,
            seed=self.seed,
        )
        benchmark = RegistrationBenchmark([self.method], settings=settings, keypoints=keypoints)
        figures = summarise(evaluate_pairs(self.benchmark_pairs(), benchmark).records)[self.method]
        return {f"real/{name}": figures[name] for name in ("success", "repeatability", "inlier_ratio")}

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        backbone = getattr(pl_module, "backbone", None)
        if backbone is None or trainer.sanity_checking or trainer.current_epoch % self.every_n_epochs:
            return
        if not self.root.is_dir():
            if not self._warned:
                log.warning("real pairs validation: %s does not exist; skipped", self.root)
                self._warned = True
            return
        was_training = backbone.training
        backbone.eval()
        try:
            figures = self.evaluate(backbone)
        finally:
            backbone.train(was_training)
        for name, value in figures.items():
            pl_module.log(name, value, rank_zero_only=True)
