"""The campaign's matcher stage: runs with no fixed length (a plateau schedule, early stopping on val
F1), the best of several runs bundled under the keypoint count it trained on, and a matcher started
from the shipped weights at another keypoint count."""

from __future__ import annotations

import csv

import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from dfgat.checkpoints import CheckpointError, read_checkpoint
from dfgat.data.pairs import PairProtocol
from dfgat.lit.optim import optimizer_config
from dfgat.weights import DEFAULT_WEIGHTS, load_weights
from dfgat.workflow.choose import bundle_best, choose_run, logged_value
from dfgat.workflow.handover import chosen_checkpoint
from dfgat.workflow.training import start_from_weights, train
from helpers.configs import compose_config
from helpers.matcher import K, compose, tiny_overrides, write_fake_cache

SHIPPED = "shipped"


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """Two tiny matcher runs on one fake cache, at K and K/2 keypoints, with the plateau schedule and
    early stopping (val every epoch, as experiment=matcher_campaign)."""
    root = tmp_path_factory.mktemp("choose")
    protocol = PairProtocol.from_config(
        OmegaConf.to_container(compose_config("train").protocol, resolve=True)
    )
    fake_cache = write_fake_cache(root / "cache", protocol)
    runs = {}
    for name, keypoints in (("full", K), ("half", K // 2)):
        run = root / name
        overrides = tiny_overrides(fake_cache) + [
            f"datamodule.num_keypoints={keypoints}",
            "model/lr_schedule=plateau",
            "model.scheduler.patience=0",
            "+callbacks.early_stopping._target_=lightning.pytorch.callbacks.EarlyStopping",
            "+callbacks.early_stopping.monitor=val/f1",
            "+callbacks.early_stopping.mode=max",
            "+callbacks.early_stopping.patience=1",
            "trainer.max_epochs=4",
            "trainer.check_val_every_n_epoch=1",
            "logger=csv",
            "test=false",
            "~callbacks.progress_bar",
            "~callbacks.model_summary",
            "~callbacks.match_pictures",
        ]
        train(compose(overrides, output_dir=run))
        runs[name] = run
    return runs


def test_a_plateau_schedule_steps_on_val_f1_and_needs_a_monitor():
    network = torch.nn.Linear(2, 2)
    adam = lambda params: torch.optim.Adam(params, lr=1e-3)  # noqa: E731
    plateau = lambda optimizer: torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer, mode="max")  # noqa: E731
    config = optimizer_config(network.parameters(), adam, plateau, monitor="val/f1")
    assert config["lr_scheduler"]["monitor"] == "val/f1"
    with pytest.raises(ValueError, match="model.scheduler_monitor"):
        optimizer_config(network.parameters(), adam, plateau, monitor=None)
    step = lambda optimizer: torch.optim.lr_scheduler.MultiStepLR(optimizer, [3])  # noqa: E731
    assert (
        "monitor" not in optimizer_config(network.parameters(), adam, step, monitor="val/f1")["lr_scheduler"]
    )


def test_the_runs_save_their_plateau_state_and_the_best_is_bundled_with_its_keypoints(two_runs, tmp_path):
    for run in two_runs.values():
        last = read_checkpoint(run / "checkpoints" / "last.ckpt")
        assert "best" in last["lr_schedulers"][0] and "num_bad_epochs" in last["lr_schedulers"][0]
        assert any(key.startswith("EarlyStopping") for key in last["callbacks"])

    chosen, scores, checkpoints = choose_run(two_runs, "val/f1")
    # each score is what the run's own CSV log says at its best checkpoint's epoch
    for name, run in two_runs.items():
        epoch = read_checkpoint(checkpoints[name])["epoch"]
        rows = [
            row for row in csv.DictReader(next(run.glob("csv/**/metrics.csv")).open()) if row.get("val/f1")
        ]
        assert scores[name] == pytest.approx(
            float([r for r in rows if int(r["epoch"]) == epoch][-1]["val/f1"])
        )
        assert checkpoints[name] == chosen_checkpoint(run, "best")
    assert scores[chosen] == max(scores.values())

    result = bundle_best(
        {
            "candidates": {name: str(run) for name, run in two_runs.items()},
            "monitor": "val/f1",
            "backbone": str(DEFAULT_WEIGHTS),
            "out": str(tmp_path / "bundle.pt"),
            "keypoint_radius": 1.5,
        }
    )
    bundle = load_weights(tmp_path / "bundle.pt")
    assert result["chosen"] == chosen
    assert bundle.inference["num_keypoints"] == (K if chosen == "full" else K // 2)
    assert bundle.inference["keypoint_radius"] == 1.5
    assert (tmp_path / "bundle.pt.choice.json").is_file() and chosen in result["say"]

    # a tie goes to the run listed first
    same = two_runs["half"]
    assert choose_run({"b": same, "a": same}, "val/f1")[0] == "b"
    with pytest.raises(ValueError, match="no val/no_such_metric logged"):
        logged_value(same, "val/no_such_metric", 0)
    with pytest.raises(ValueError, match="candidates"):
        choose_run({}, "val/f1")


def test_the_campaign_matcher_starts_from_the_shipped_one_at_512_keypoints_but_not_at_another_width():
    cfg = compose_config("train", ["experiment=matcher_campaign", "datamodule.num_keypoints=512"])
    assert OmegaConf.select(cfg, "model.scheduler._target_").endswith("ReduceLROnPlateau")
    assert cfg.callbacks.early_stopping.monitor == cfg.monitor == "val/f1"
    model = instantiate(cfg.model)
    shipped = load_weights().matcher
    assert model.matcher.config["self_k"] != shipped.config["self_k"]  # k scales with the keypoints
    assert start_from_weights(model, SHIPPED) == "matcher"
    for name, value in shipped.state_dict().items():
        assert torch.equal(model.matcher.state_dict()[name], value.to(model.matcher.state_dict()[name].dtype))

    wider = instantiate(
        compose_config("train", ["experiment=matcher_campaign", "model.matcher.width=32"]).model
    )
    with pytest.raises(CheckpointError, match="width"):
        start_from_weights(wider, SHIPPED)
