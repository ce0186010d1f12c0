"""The training job: Lightning's own reads of a checkpoint (a resumed fit, the test of the best one)
use the weights-only unpickler, as dfgat's own reader does."""

from __future__ import annotations

import torch
from omegaconf import OmegaConf

from dfgat.data.pairs import PairProtocol
from dfgat.workflow.training import train
from helpers.configs import compose_config
from helpers.matcher import compose, tiny_overrides, write_fake_cache


def test_a_resumed_fit_and_the_test_read_their_checkpoints_weights_only(tmp_path, monkeypatch):
    protocol = PairProtocol.from_config(
        OmegaConf.to_container(compose_config("train").protocol, resolve=True)
    )
    fake_cache = write_fake_cache(tmp_path / "cache", protocol)
    run = tmp_path / "run"
    overrides = tiny_overrides(fake_cache) + [
        "trainer.max_epochs=1",
        "logger=csv",
        "~callbacks.progress_bar",
        "~callbacks.model_summary",
        "~callbacks.match_pictures",
    ]
    reads: list[tuple[str, object]] = []
    load = torch.load

    def recording_load(file, *args, **kwargs):
        reads.append((str(getattr(file, "path", file)), kwargs.get("weights_only")))
        return load(file, *args, **kwargs)

    monkeypatch.setattr(torch, "load", recording_load)
    train(compose(overrides, output_dir=run))  # fit, then test the best checkpoint
    last = run / "checkpoints" / "last.ckpt"
    train(compose(overrides + ["trainer.max_epochs=2", f"ckpt_path={last}"], output_dir=run))
    assert torch.load(last, weights_only=True)["epoch"] == 1
    checkpoint_reads = [(path, flag) for path, flag in reads if path.endswith(".ckpt")]
    assert len(checkpoint_reads) >= 3, checkpoint_reads  # the test, the resume, the second test
    assert all(flag is True for _, flag in checkpoint_reads), checkpoint_reads
