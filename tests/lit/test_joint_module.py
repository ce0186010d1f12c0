"""JointModule (experiment=joint): the matching loss reaches the backbone, a checkpoint holds both
networks, the frozen control leaves the backbone untouched, and a seeded run repeats exactly."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import open_dict

from dfgat.weights import load_backbone, load_weights, matcher_from_checkpoint
from dfgat.workflow.training import start_from_weights
from helpers.configs import compose_config
from helpers.kitti_layout import TINY_PROTOCOL as PROTOCOL
from helpers.kitti_layout import tiny_pair_datamodule


def joint_module(*overrides: str):
    """experiment=joint as composed, both networks started from the shipped weights."""
    cfg = compose_config("train", ["experiment=joint", *overrides])
    HydraConfig.instance().set_config(cfg)
    with open_dict(cfg):
        del cfg.hydra
    model = instantiate(cfg.model)
    assert start_from_weights(model, "shipped") == "backbone and matcher"
    return model


@pytest.fixture(scope="module")
def datamodule(tmp_path_factory):
    # the shipped backbone's grid: 0.5 m first voxel, five levels
    module = tiny_pair_datamodule(
        tmp_path_factory.mktemp("joint"),
        PROTOCOL,
        voxel_size=0.5,
        num_levels=5,
        max_neighbors=[32, 40, 40, 40, 40],
    )
    module.setup("fit")
    return module


def test_matching_loss_alone_reaches_descriptors_scores_and_backbone_parameters(datamodule):
    model = joint_module("model.backbone_loss_weight=0").train()
    batch = next(iter(datamodule.train_dataloader()))
    outputs, src, ref = model.describe(batch)
    for key in ("descriptors", "scores"):
        outputs[key].retain_grad()
    out = model._match_step(src, ref, batch["transform"])
    out["loss"].backward()
    for key in ("descriptors", "scores"):
        assert outputs[key].grad is not None and outputs[key].grad.abs().sum() > 0, key
    touched = [
        name for name, p in model.backbone.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0
    ]
    # from the first KPConv layer to the head: the gradient crosses the whole network
    assert "head.weight" in touched and any(name.startswith("encoder.0") for name in touched), touched[:5]
    assert all(p.grad is not None for p in model.matcher.parameters() if p.requires_grad)
    # the shipped networks really were loaded (not the config's random initialisation)
    shipped = load_weights()
    assert torch.equal(model.backbone.head.weight, shipped.backbone.head.weight)


def test_frozen_control_trains_the_matcher_only(datamodule, tmp_path):
    model = joint_module("model.train_backbone=false")
    before = {k: v.clone() for k, v in model.backbone.state_dict().items()}
    matcher_before = {k: v.clone() for k, v in model.matcher.state_dict().items()}
    trainer = tiny_trainer(tmp_path, seed=0)
    trainer.fit(model, datamodule=datamodule)
    after = model.backbone.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # weights and batch-norm statistics
    assert any(not torch.equal(matcher_before[k], v) for k, v in model.matcher.state_dict().items())


def test_frozen_norm_trains_the_backbone_weights_but_keeps_its_statistics(datamodule, tmp_path):
    model = joint_module("model.freeze_backbone_norm=true")
    before = {k: v.clone() for k, v in model.backbone.state_dict().items()}
    tiny_trainer(tmp_path, seed=0).fit(model, datamodule=datamodule)
    after = model.backbone.state_dict()
    statistics = [k for k in before if k.endswith(("running_mean", "running_var", "num_batches_tracked"))]
    assert statistics and all(torch.equal(before[k], after[k]) for k in statistics)
    assert not torch.equal(before["head.weight"], after["head.weight"])


def tiny_trainer(tmp_path, seed: int) -> L.Trainer:
    L.seed_everything(seed, workers=True)
    return L.Trainer(
        default_root_dir=tmp_path,
        max_epochs=1,
        limit_train_batches=2,
        limit_val_batches=2,
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        deterministic=True,
        callbacks=[L.pytorch.callbacks.ModelCheckpoint(dirpath=tmp_path / "ck", save_last=True)],
    )


def test_a_seeded_joint_run_repeats_and_its_checkpoint_reads_as_both_networks(datamodule, tmp_path):
    runs = []
    for attempt in range(2):
        trainer = tiny_trainer(tmp_path / str(attempt), seed=0)
        model = joint_module()
        trainer.fit(model, datamodule=datamodule)
        runs.append({k: float(v) for k, v in trainer.callback_metrics.items()})
    assert runs[0] == runs[1]
    for key in ("val/f1", "val/precision", "val/recall", "val/repeatability", "val/matchable_share"):
        assert key in runs[0], sorted(runs[0])
    assert 0.0 < runs[0]["val/repeatability"] <= 1.0
    assert runs[0]["train/backbone_loss"] > 0  # the backbone's own loss took part

    checkpoint = tmp_path / "1" / "ck" / "last.ckpt"
    backbone = load_backbone(checkpoint)
    matcher, _ = matcher_from_checkpoint(checkpoint)
    assert torch.equal(backbone.head.weight, model.backbone.head.weight.detach())
    trained = dict(model.matcher.named_parameters())
    assert all(torch.equal(p, trained[name].detach()) for name, p in matcher.named_parameters())
    # the fine-tune moved the backbone away from the shipped one
    assert not torch.equal(backbone.head.weight, load_weights().backbone.head.weight)


def test_an_encoder_that_reads_fpfh_is_refused_by_name():
    cfg = compose_config("train", ["experiment=joint", "model/encoder=mdgat"])
    HydraConfig.instance().set_config(cfg)
    with pytest.raises(Exception, match="reads \\['fpfh'\\]"):
        instantiate(cfg.model)
