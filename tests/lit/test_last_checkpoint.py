"""last.ckpt holds the true last step of training, whatever the monitored metric does."""

from pathlib import Path

import lightning as L
import pytest
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import open_dict
from torch.utils.data import DataLoader, TensorDataset

from helpers.configs import compose_config


class _NeverImproves(L.LightningModule):
    """A linear fit whose monitored validation metric is the same every epoch (a saturated metric,
    as registration success is on the synthetic val split)."""

    def __init__(self):
        super().__init__()
        self.layer = torch.nn.Linear(3, 1)

    def training_step(self, batch, batch_idx):
        x, y = batch
        return torch.nn.functional.mse_loss(self.layer(x), y)

    def validation_step(self, batch, batch_idx):
        self.log("val/inlier_ratio", 0.5)  # the backbone config's monitor

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def _loader():
    x = torch.randn(8, 3, generator=torch.Generator().manual_seed(0))
    return DataLoader(TensorDataset(x, x.sum(1, keepdim=True)), batch_size=2)


def _trainer(run: Path, max_epochs: int) -> L.Trainer:
    overrides = ["callbacks=default", "callbacks.progress_bar=null", "callbacks.learning_rate_monitor=null"]
    cfg = compose_config("train_backbone", overrides)
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(run)
    HydraConfig.instance().set_config(cfg)
    callbacks = [instantiate(c) for c in cfg.callbacks.values() if c is not None]
    return L.Trainer(
        max_epochs=max_epochs,
        callbacks=callbacks,
        logger=False,
        accelerator="cpu",
        enable_progress_bar=False,
        enable_model_summary=False,
    )


def test_last_checkpoint_holds_the_final_step_when_the_metric_never_improves(tmp_path):
    trainer = _trainer(tmp_path, max_epochs=4)
    trainer.fit(_NeverImproves(), train_dataloaders=_loader(), val_dataloaders=_loader())
    last = torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert last["global_step"] == trainer.global_step == 16
    assert last["epoch"] == 3
    # the monitored "best" stays at the first epoch: the case where save_last froze last.ckpt
    best = torch.load(trainer.checkpoint_callback.best_model_path, map_location="cpu", weights_only=True)
    assert best["global_step"] == 4
    assert not list((tmp_path / "checkpoints").glob("*.tmp"))

    # resuming from last.ckpt continues after the final step, not after the last improvement
    resumed = _trainer(tmp_path, max_epochs=6)
    resumed.fit(
        _NeverImproves(),
        train_dataloaders=_loader(),
        val_dataloaders=_loader(),
        ckpt_path=tmp_path / "checkpoints" / "last.ckpt",
    )
    assert resumed.global_step == 24
    last = torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert last["global_step"] == 24


def test_last_checkpoint_is_written_when_training_is_interrupted(tmp_path):
    class _Interrupted(_NeverImproves):
        def training_step(self, batch, batch_idx):
            if self.global_step == 6:
                raise KeyboardInterrupt  # Ctrl-C; Lightning turns SIGTERM into the same path
            return super().training_step(batch, batch_idx)

    trainer = _trainer(tmp_path, max_epochs=4)
    with pytest.raises(SystemExit):  # Lightning's graceful shutdown after an interrupt
        trainer.fit(_Interrupted(), train_dataloaders=_loader(), val_dataloaders=_loader())
    last = torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert last["global_step"] == 6
