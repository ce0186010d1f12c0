"""Networks built from files: a backbone from a checkpoint, a weights file or a bundle, each refusal
naming the file."""

from __future__ import annotations

import pytest
import torch

from dfgat.checkpoints import CheckpointError
from dfgat.models.backbone import KPConvBackbone
from dfgat.weights import DEFAULT_WEIGHTS, load_backbone, load_weights

TINY = {"base_channels": 8, "num_levels": 3, "descriptor_dim": 16, "max_neighbors": 24}


def test_corrupt_or_foreign_checkpoint(tmp_path):
    (tmp_path / "broken.ckpt").write_bytes(b"\x80\x04garbage")
    with pytest.raises(CheckpointError, match=r"broken\.ckpt: not a readable checkpoint"):
        load_backbone(tmp_path / "broken.ckpt")
    torch.save({"weights": 1}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match=r"foreign\.pt: no 'state_dict' inside"):
        load_backbone(tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match=r"missing\.ckpt: no such checkpoint"):
        load_backbone(tmp_path / "missing.ckpt")
    torch.save({"state_dict": KPConvBackbone(**TINY).state_dict()}, tmp_path / "bare.pt")
    with pytest.raises(CheckpointError, match=r"bare\.pt: records no backbone_config"):
        load_backbone(tmp_path / "bare.pt")
    with pytest.raises(CheckpointError, match=r"bare\.pt: weights do not fit"):
        load_backbone(tmp_path / "bare.pt", config={**TINY, "base_channels": 16})


def test_the_shipped_weights_file_gives_its_backbone():
    """extract.yaml's ckpt_path takes a weights bundle too: its backbone, in float32."""
    backbone, shipped = load_backbone(DEFAULT_WEIGHTS), load_weights().backbone
    assert backbone.config == shipped.config
    for name, tensor in shipped.state_dict().items():
        assert torch.equal(backbone.state_dict()[name], tensor)
