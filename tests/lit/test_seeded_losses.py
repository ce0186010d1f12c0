"""The speed-ups of issue 22 learn what the plain formulations learn: a few seeded training steps give
the losses of a reference computed here, and the loader's pyramids are the in-process ones."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import OmegaConf

import dfgat.models.attention as attention
from dfgat.data.pairs import PairProtocol
from helpers.configs import compose_config
from helpers.kitti_layout import TINY_PROTOCOL, tiny_pair_datamodule
from helpers.matcher import compose, tiny_overrides, tiny_trainer, write_fake_cache

STEPS = 4


def gathered_topk_attention(query, key, value, topk=None, key_mask=None, return_weights=False, kernel=None):
    """Top-k attention as written before issue 22 (and as the paper states it): each query's k
    largest logits, a softmax over those k, their k values gathered and weighted."""
    d = query.shape[-1]
    logits = torch.einsum("bhmd,bhnd->bhmn", query, key) / d**0.5
    masked = torch.finfo(logits.dtype).min
    if key_mask is not None:
        logits = logits.masked_fill(~key_mask[:, None, None, :], masked)
    b, h, m, n = logits.shape
    if topk is None or topk >= n:
        return torch.einsum("bhmn,bhnd->bhmd", torch.softmax(logits, dim=-1), value), None
    top_logits, top_index = torch.topk(logits, topk, dim=-1)
    if key_mask is not None:
        top_valid = torch.gather(key_mask[:, None, None, :].expand(b, h, m, n), 3, top_index)
        top_logits = top_logits.masked_fill(~top_valid, masked)
    gathered = torch.gather(
        value[:, :, None].expand(b, h, m, n, d), 3, top_index[..., None].expand(b, h, m, topk, d)
    )
    return torch.einsum("bhmk,bhmkd->bhmd", torch.softmax(top_logits, dim=-1), gathered), None


class Losses(L.Callback):
    def __init__(self) -> None:
        self.values: list[float] = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self.values.append(float(outputs["loss"]))


def seeded_matcher_losses(fake_cache, tmp_path, *overrides: str) -> list[float]:
    # 3 layers of the dfgat schedule at 32 keypoints: self top-k [full, full, 8], so both paths run;
    # one pair a batch, the short (padded) cloud among them
    cfg = compose([*tiny_overrides(fake_cache), "datamodule.batch_size=1", *overrides])
    L.seed_everything(0, workers=True)
    model = instantiate(cfg.model)
    assert [layer.topk for layer in model.matcher.gnn.self_layers] == [None, None, 8]
    losses = Losses()
    trainer = tiny_trainer(tmp_path, max_steps=STEPS, limit_val_batches=0, callbacks=[losses])
    trainer.fit(model, datamodule=instantiate(cfg.datamodule))
    return losses.values


@pytest.fixture(scope="module")
def fake_cache(tmp_path_factory):
    protocol = PairProtocol.from_config(
        OmegaConf.to_container(compose_config("train").protocol, resolve=True)
    )
    return write_fake_cache(tmp_path_factory.mktemp("seeded"), protocol)


def test_fused_topk_attention_trains_like_the_gathered_formulation(fake_cache, tmp_path, monkeypatch):
    fused = seeded_matcher_losses(fake_cache, tmp_path / "fused")
    gathered = seeded_matcher_losses(fake_cache, tmp_path / "gathered", "model.attention_kernel=gathered")
    monkeypatch.setattr(attention, "topk_attention", gathered_topk_attention)
    reference = seeded_matcher_losses(fake_cache, tmp_path / "reference")
    assert len(fused) == len(gathered) == len(reference) == STEPS
    assert len(set(reference)) == STEPS  # the steps really trained (the losses move)
    # the same sums in another order: equal to float32 rounding, which a few steps barely grow
    torch.testing.assert_close(torch.tensor(fused), torch.tensor(reference), rtol=1e-4, atol=0.0)
    torch.testing.assert_close(torch.tensor(gathered), torch.tensor(reference), rtol=1e-4, atol=0.0)
    assert gathered != fused  # the setting reached the attention: another sum order


def test_the_attention_kernel_is_a_way_of_computing_not_part_of_the_matcher(fake_cache):
    cfg = compose([*tiny_overrides(fake_cache), "model.attention_kernel=gathered"])
    model = instantiate(cfg.model)
    kernels = {layer.attention.kernel for layer in model.matcher.gnn.self_layers}
    assert kernels == {"gathered"}
    # the weights are the same tensors under either kernel; nothing of it is in the state dict
    assert not [name for name in model.matcher.state_dict() if "kernel" in name]
    with pytest.raises(InstantiationException, match="attention kernel must be one of"):
        instantiate(compose([*tiny_overrides(fake_cache), "model.attention_kernel=gatherd"]).model)


def test_pyramids_built_in_a_loader_worker_are_the_in_process_ones(tmp_path):
    # validation pairs carry no random augmentation, so both loaders see the same clouds
    module = tiny_pair_datamodule(tmp_path, TINY_PROTOCOL, voxel_size=0.5, num_levels=3, num_points=4000)
    module.setup("fit")
    batches = []
    for workers in (0, 1):
        module.num_workers = workers
        batches.append(next(iter(module.val_dataloader())))
    for here, there in zip(batches[0]["pyramid"], batches[1]["pyramid"]):
        for name in ("points", "lengths", "neighbors", "pools", "upsamples"):
            a, b = getattr(here, name), getattr(there, name)
            assert (a is None and b is None) or torch.equal(a, b), name
