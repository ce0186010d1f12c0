"""`trainer.precision=bf16-mixed` (trainer=gpu's setting) on this CPU: a few training steps of the
backbone, the matcher and the joint module, trained the way their entry points train them (the
composed experiment, its trainer config with the precision override), give finite losses and
gradients, while the Sinkhorn layer and the ground truth stay in float32."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf, open_dict

from dfgat.data.pairs import PairProtocol
from helpers.configs import compose_config
from helpers.kitti_layout import TINY_PROTOCOL as PROTOCOL
from helpers.kitti_layout import tiny_pair_datamodule
from helpers.matcher import compose, tiny_overrides, write_fake_cache

STEPS = 3
# the shipped backbone's grid (experiment=backbone_transfer and experiment=joint)
GRID = {"voxel_size": 0.5, "num_levels": 5, "max_neighbors": [32, 40, 40, 40, 40]}
# a narrower backbone of the same layout, on sparse scans: bfloat16 batched matmuls run as loops of
# small ones on CPUs without AVX-512 BF16 (about 10 s a step of two 12,000-point scans at full width)
SMALL = ["model.backbone.base_channels=8"]


class StepRecorder(L.Callback):
    """Each training step's loss, and the dtype every gradient had after its backward pass."""

    def __init__(self) -> None:
        self.losses: list[torch.Tensor] = []
        self.finite_gradients: list[bool] = []

    def on_after_backward(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        grads = [p.grad for p in pl_module.parameters() if p.grad is not None]
        self.finite_gradients.append(bool(grads) and all(torch.isfinite(g).all() for g in grads))

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self.losses.append(outputs["loss"].detach().clone())


def fit_a_few_steps(cfg, model: L.LightningModule, datamodule) -> StepRecorder:
    """The composed trainer config (its precision included), STEPS steps, no validation or logging."""
    recorder = StepRecorder()
    trainer = instantiate(
        cfg.trainer,
        max_steps=STEPS,
        limit_val_batches=0,
        logger=False,
        callbacks=[recorder],
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    assert trainer.precision == "bf16-mixed"
    L.seed_everything(0, workers=True)
    trainer.fit(model, datamodule=datamodule)
    assert len(recorder.losses) == STEPS
    assert all(torch.isfinite(loss) and loss > 0 for loss in recorder.losses), recorder.losses
    assert all(recorder.finite_gradients)
    return recorder


def watch_sinkhorn(model: L.LightningModule) -> list[tuple[torch.dtype, torch.dtype]]:
    """(scores dtype, log-assignment dtype) of every Sinkhorn call of the model's matcher."""
    calls: list[tuple[torch.dtype, torch.dtype]] = []
    model.matcher.sinkhorn.register_forward_hook(
        lambda _, args, out: calls.append((args[0].dtype, out.dtype))
    )
    return calls


def assert_autocast_reached_sinkhorn_which_stayed_float32(calls) -> None:
    assert len(calls) == STEPS
    # the scores come from bfloat16 matmuls (autocast really ran); the assignment is float32
    assert all(scores == torch.bfloat16 and out == torch.float32 for scores, out in calls), calls


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    module = tiny_pair_datamodule(tmp_path_factory.mktemp("bf16_pairs"), PROTOCOL, num_points=3000, **GRID)
    module.setup("fit")
    return module


def test_backbone_trains_in_bf16_mixed(pairs, tmp_path):
    cfg = compose(
        ["experiment=backbone_transfer", "trainer.precision=bf16-mixed", "~callbacks.real_pairs", *SMALL],
        config="train_backbone",
        output_dir=tmp_path,
    )
    model = instantiate(cfg.model)
    fit_a_few_steps(cfg, model, pairs)


def test_joint_module_trains_in_bf16_mixed(pairs, tmp_path):
    cfg = compose(["experiment=joint", "trainer.precision=bf16-mixed", *SMALL], output_dir=tmp_path)
    model = instantiate(cfg.model)
    calls = watch_sinkhorn(model)
    fit_a_few_steps(cfg, model, pairs)
    assert_autocast_reached_sinkhorn_which_stayed_float32(calls)


def test_matcher_trains_in_bf16_mixed(tmp_path):
    protocol = PairProtocol.from_config(
        OmegaConf.to_container(compose_config("train").protocol, resolve=True)
    )
    fake_cache = write_fake_cache(tmp_path / "cache", protocol)
    cfg = compose(
        ["experiment=demo", "trainer.precision=bf16-mixed", *tiny_overrides(fake_cache)], output_dir=tmp_path
    )
    with open_dict(cfg):
        cfg.datamodule.batch_size = 1  # two pairs: a step each, and a third in the second epoch
    model = instantiate(cfg.model)
    calls = watch_sinkhorn(model)
    fit_a_few_steps(cfg, model, instantiate(cfg.datamodule))
    assert_autocast_reached_sinkhorn_which_stayed_float32(calls)
