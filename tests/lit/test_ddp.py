"""Two-process DDP on a CPU (gloo), as conf/trainer/ddp.yaml documents it, through dfgat-train."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from dfgat.data.pairs import PairProtocol
from helpers.configs import compose_config
from helpers.matcher import PAIRS, tiny_overrides, write_fake_cache

DFGAT_TRAIN = str(Path(sys.executable).with_name("dfgat-train"))


@pytest.fixture(scope="module")
def fake_cache(tmp_path_factory) -> tuple[Path, Path]:
    protocol = PairProtocol.from_config(
        OmegaConf.to_container(compose_config("train").protocol, resolve=True)
    )
    return write_fake_cache(tmp_path_factory.mktemp("fake_cache"), protocol)


def test_two_gloo_processes_train_the_matcher(fake_cache, tmp_path):
    run = tmp_path / "run"
    overrides = tiny_overrides(fake_cache) + [
        "trainer=ddp",
        "trainer.accelerator=cpu",
        "trainer.devices=2",
        "trainer.precision=32-true",
        "trainer.max_epochs=1",
        "datamodule.batch_size=1",  # the 2 train pairs: 2 steps on one process, 1 step on each of two
        "~callbacks.progress_bar",
        "~callbacks.model_summary",
        "callbacks.match_pictures.every_n_epochs=1",
        f"hydra.run.dir={run}",
    ]
    # Lightning starts the second process by running the same command line again (with Hydra's run
    # folder pinned), so it must be a real command, in a subprocess that keeps pytest out of it
    result = subprocess.run(
        [DFGAT_TRAIN, *overrides],
        cwd=tmp_path,
        env=dict(os.environ, OMP_NUM_THREADS="1", HYDRA_FULL_ERROR="1"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-4000:]
    assert "GLOBAL_RANK: 1, MEMBER: 2/2" in output and "distributed_backend=gloo" in output

    checkpoint = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert len(PAIRS["train"][1]) == 2 and checkpoint["global_step"] == 1, (
        "the pairs were split over 2 processes"
    )
    assert checkpoint["epoch"] == 0
    rows = list(csv.DictReader((run / "csv" / "version_0" / "metrics.csv").open()))
    for key in ("train/loss_epoch", "val/f1", "test/f1"):
        assert any(row.get(key) for row in rows), key
    # one picture, from the global-zero process only
    assert [p.name for p in (run / "csv" / "version_0" / "match_pictures").iterdir()] == ["epoch_000.png"]
