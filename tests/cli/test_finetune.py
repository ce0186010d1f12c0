"""Fine-tuning (issue 14): experiment=backbone_finetune (dfgat-train-backbone) and experiment=finetune
(dfgat-train) build the shipped architectures and start both networks from the shipped bundle; a
config that builds another architecture is refused by the setting that differs."""

from __future__ import annotations

import pytest
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate

from dfgat.checkpoints import CheckpointError
from dfgat.weights import load_weights, starting_network
from dfgat.workflow.training import start_from_weights
from helpers.configs import compose_config


@pytest.mark.parametrize(
    ("command", "experiment", "network"),
    [("train_backbone", "backbone_finetune", "backbone"), ("train", "finetune", "matcher")],
)
def test_finetune_starts_from_the_shipped_networks(command, experiment, network):
    cfg = compose_config(command, [f"experiment={experiment}", "data.drive=lab"])
    HydraConfig.instance().set_config(cfg)
    assert cfg.init_weights == "shipped" and cfg.protocol.name == "own_finetune"
    assert cfg.data.root.endswith("own/lab")
    model = instantiate(cfg.model)
    shipped = getattr(load_weights(), network).state_dict()
    before = getattr(model, network).state_dict()
    assert any(not torch.equal(before[k], shipped[k]) for k in shipped if shipped[k].is_floating_point())
    assert start_from_weights(model, "shipped") == network
    after = getattr(model, network).state_dict()
    for key, value in shipped.items():
        torch.testing.assert_close(after[key], value)


def test_another_architecture_is_refused_by_the_setting_that_differs():
    cfg = compose_config(
        "train_backbone", ["experiment=backbone_finetune", "model.backbone.first_voxel_size=0.3"]
    )
    HydraConfig.instance().set_config(cfg)
    model = instantiate(cfg.model)
    with pytest.raises(
        CheckpointError, match=r"init_weights=shipped: its backbone .*first_voxel_size: stored 0.5, now 0.3"
    ):
        start_from_weights(model, "shipped")
    with pytest.raises(CheckpointError, match=r"no such weights bundle or checkpoint"):
        starting_network("/nonexistent/weights.pt", "backbone")


def test_train_false_needs_a_checkpoint_or_starting_weights(tmp_path):
    from dfgat.workflow.training import train

    cfg = compose_config("train", ["experiment=joint", "train=false", "init_weights=null"])
    HydraConfig.instance().set_config(cfg)
    with pytest.raises(ValueError, match="ckpt_path=<a checkpoint of this task> or init_weights="):
        train(cfg)
