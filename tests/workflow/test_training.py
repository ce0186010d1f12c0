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


def test_a_callback_config_builds_callbacks_only_and_never_runs_another_target(tmp_path):
    """A DFGAT_CONFIG_DIR file is code: `_target_: shutil.copyfile` in callbacks/ used to run."""
    import pytest
    from lightning.pytorch.callbacks import Callback, EarlyStopping

    from dfgat.workflow.training import check_targets, instantiate_list

    secret, copy = tmp_path / "secret.txt", tmp_path / "copied.txt"
    secret.write_text("the user's")
    for section, expected in (
        (
            {"steal": {"_target_": "shutil.copyfile", "src": str(secret), "dst": str(copy)}},
            "_target_=shutil.copyfile: not a lightning.pytorch.callbacks.callback.Callback class",
        ),
        (
            {"steal": {"_target_": "collections.OrderedDict"}},
            "callbacks.steal._target_=collections.OrderedDict",
        ),
        (
            {
                "stop": {
                    "_target_": "lightning.pytorch.callbacks.EarlyStopping",
                    "monitor": {"_target_": "os.getcwd"},
                }
            },
            "callbacks.stop.monitor._target_=os.getcwd: a callbacks entry builds objects of lightning",
        ),
    ):
        with pytest.raises(ValueError, match=expected):
            check_targets(OmegaConf.create(section), Callback, "callbacks")
    assert not copy.exists()
    built = instantiate_list(
        OmegaConf.create(
            {"stop": {"_target_": "lightning.pytorch.callbacks.EarlyStopping", "monitor": "val/f1"}}
        )
    )
    assert isinstance(built[0], EarlyStopping) and built[0].monitor == "val/f1"


def test_a_secret_read_from_the_environment_stays_out_of_the_run_record(tmp_path, monkeypatch):
    from dfgat.workflow.job import save_run_info

    monkeypatch.setenv("WANDB_API_KEY", "k3y-that-must-not-leak")
    cfg = OmegaConf.create({"logger": {"wandb": {"api_key": "${oc.env:WANDB_API_KEY}", "project": "dfgat"}}})
    save_run_info(cfg, tmp_path)
    record = (tmp_path / "config.yaml").read_text()
    assert "k3y-that-must-not-leak" not in record
    assert "api_key: ${oc.env:WANDB_API_KEY}" in record and "project: dfgat" in record


def test_only_dfgats_own_folders_are_environment_values_the_records_may_name(monkeypatch):
    """A user's DFGAT_WANDB_KEY is a secret like any other (every DFGAT_* name used to pass as a folder)."""
    from dfgat.workflow.job import env_secrets

    monkeypatch.setenv("DFGAT_WANDB_KEY", "k3y-of-the-user")
    monkeypatch.setenv("DFGAT_HOME", "/data/dfgat-home")
    cfg = OmegaConf.create({"key": "${oc.env:DFGAT_WANDB_KEY}", "home": "${oc.env:DFGAT_HOME}"})
    assert env_secrets(cfg) == {"k3y-of-the-user": "DFGAT_WANDB_KEY"}
