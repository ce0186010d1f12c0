"""Every config file composes and resolves; trainer, logger and callback configs build real objects."""

from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.errors import ConfigCompositionException
from hydra.utils import instantiate
from omegaconf import OmegaConf, open_dict

from dfgat.data.pairs import PairProtocol, build_pair_lists
from helpers.configs import CONFIG_DIR, compose_config
from helpers.kitti_layout import straight_drive, write_sequence

CONF = Path(CONFIG_DIR)
# the Hydra commands' root configs (recipe.yaml composes recipes, not a job: tests/workflow)
ROOTS = sorted(p.stem for p in CONF.glob("*.yaml") if p.stem != "recipe")
# a command's own experiments live under experiments/<command>/experiment/ (its Hydra search path)
GROUPS = sorted(
    (str(p.parent.relative_to(CONF)), p.stem)
    for p in CONF.rglob("*.yaml")
    # the recipes compose with recipe.yaml, each of their steps with its command: tests/workflow
    if p.parent != CONF and "experiments" not in p.parts and "recipe" not in p.parts
)
EXPERIMENTS = sorted((p.parts[-3], p.stem) for p in (CONF / "experiments").glob("*/experiment/*.yaml"))


def resolved(cfg):
    HydraConfig.instance().set_config(cfg)
    return {key: _resolve(cfg, key) for key in cfg if key != "hydra" and not OmegaConf.is_missing(cfg, key)}


def _resolve(cfg, key):
    value = cfg[key]
    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value


@pytest.mark.parametrize("root", ROOTS)
def test_root_config_composes(root):
    container = resolved(compose_config(root))
    assert container["task_name"] == root
    assert container["paths"]["data_dir"].endswith("data")


@pytest.mark.parametrize("root", ROOTS)
def test_help_prints_the_usage_comments_of_the_root_config(root):
    from dfgat.cli.common import usage

    text = usage(root)
    assert (
        text.startswith(f"dfgat-{root.replace('_', '-')}: ") and f"  dfgat-{root.replace('_', '-')}" in text
    )
    assert compose_config(root).hydra.help.header == text


def test_the_configs_are_found_inside_the_package(monkeypatch):
    from dfgat.cli.common import PACKAGE_CONFIG_DIR, config_dir

    monkeypatch.delenv("DFGAT_CONFIG_DIR", raising=False)
    assert config_dir() == str(PACKAGE_CONFIG_DIR) and PACKAGE_CONFIG_DIR == Path(CONFIG_DIR)


def test_the_shipped_configs_missing_are_named(monkeypatch, tmp_path):
    import dfgat.cli.common as common

    monkeypatch.setattr(common, "PACKAGE_CONFIG_DIR", tmp_path)
    with pytest.raises(FileNotFoundError, match="configs were not found"):
        common.config_dir()


def test_a_user_config_folder_joins_the_search_path(monkeypatch, tmp_path):
    """DFGAT_CONFIG_DIR adds options (data=my_drive) and replaces shipped files of the same name,
    while every shipped option still composes."""
    import dfgat.cli.common  # noqa: F401  (registers the search-path plugin)

    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "my_drive.yaml").write_text(
        "defaults:\n  - folder\n  - _self_\nname: my_drive\nroot: /data/my_drive\n"
    )
    (tmp_path / "ground_truth").mkdir()
    (tmp_path / "ground_truth" / "mutual.yaml").write_text(
        "rule: mutual\nradius: 0.75\nmin_positive_share: 0.1\n"
    )
    monkeypatch.setenv("DFGAT_CONFIG_DIR", str(tmp_path))
    cfg = compose_config("eval", ["data=my_drive"])
    assert (cfg.data.name, cfg.data.type, cfg.data.root) == ("my_drive", "folder", "/data/my_drive")
    assert cfg.ground_truth.radius == 0.75  # the user's file of a shipped name wins
    assert compose_config("eval", ["data=kitti"]).data.name == "kitti"
    assert compose_config("train", ["experiment=demo"]).task_name == "train"
    monkeypatch.setenv("DFGAT_CONFIG_DIR", str(tmp_path / "absent"))
    with pytest.raises(FileNotFoundError, match="DFGAT_CONFIG_DIR"):
        compose_config("eval")


def test_a_user_config_folder_reaches_the_commands(tmp_path):
    import os
    import subprocess
    import sys

    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "my_drive.yaml").write_text("defaults:\n  - folder\n  - _self_\nname: my_drive\n")
    env = {**os.environ, "DFGAT_CONFIG_DIR": str(tmp_path)}
    job = subprocess.run(
        [sys.executable, "-m", "dfgat.cli.eval", "data=my_drive", "data.root=/x", "--cfg", "job"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert job.returncode == 0, job.stderr
    assert "name: my_drive" in job.stdout


# group -> (the root config that uses it, how an option of it is selected there)
_GROUP_USES = {
    "sensor": ("synth", "sensor={}"),
    "data": ("pairs", "data={}"),
    "protocol": ("pairs", "protocol={}"),
    "odometry": ("pairs", "odometry={}"),
    "paths": ("pairs", "paths={}"),
    "hydra": ("pairs", None),
    "hydra/launcher": ("train", "hydra/launcher={}"),
    "model/backbone": ("train_backbone", "model/backbone={}"),
    "model/backbone_loss": ("train_backbone", "model/backbone_loss={}"),
    "trainer": ("train_backbone", "trainer={}"),
    "logger": ("train_backbone", "logger={}"),
    "callbacks": ("train_backbone", "callbacks={}"),
    "debug": ("train_backbone", "debug={}"),
    "datamodule": ("train_backbone", "datamodule={}"),
    "model": ("train", "model={}"),
    "model/encoder": ("train", "model/encoder={}"),
    "model/schedule": ("train", "model/schedule={}"),
    "model/loss": ("train", "model/loss={}"),
    "model/lr_schedule": ("train", "model/lr_schedule={}"),
    "ground_truth": ("eval", "ground_truth={}"),
}
# options that belong to another root than the rest of their group
_OPTION_USES = {
    ("datamodule", "keypoints"): ("train", "datamodule={}"),
}


@pytest.mark.parametrize(("group", "option"), GROUPS, ids=[f"{g}/{o}" for g, o in GROUPS])
def test_group_option_composes(group, option):
    root, pattern = _OPTION_USES.get((group, option)) or _GROUP_USES[group]
    overrides = [pattern.format(option)] if pattern else []
    if group == "data" and option == "kitti":
        overrides.append("data.root=/data/kitti")
    resolved(compose_config(root, overrides))


@pytest.mark.parametrize(("command", "experiment"), EXPERIMENTS, ids=[f"{c}/{e}" for c, e in EXPERIMENTS])
def test_each_experiment_composes_for_its_command_only(command, experiment):
    """Experiment groups per command: another command's experiment is refused when composing."""
    resolved(compose_config(command, [f"experiment={experiment}"]))
    other = {"train": "train_backbone", "train_backbone": "train"}[command]
    with pytest.raises(ConfigCompositionException, match=f"Could not find 'experiment/{experiment}'"):
        compose_config(other, [f"experiment={experiment}"])


@pytest.mark.parametrize(("command", "experiment"), EXPERIMENTS, ids=[f"{c}/{e}" for c, e in EXPERIMENTS])
def test_each_experiments_learning_rate_schedule_builds(command, experiment):
    """The schedule an experiment composes builds on an optimiser: matcher_campaign inherited demo's
    MultiStepLR milestones into its ReduceLROnPlateau, which refused them when the training started."""
    cfg = compose_config(command, [f"experiment={experiment}"])
    scheduler = OmegaConf.select(cfg, "model.scheduler")
    if scheduler is None:
        pytest.skip(f"{experiment} sets no scheduler")
    optimizer = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=1e-3)
    assert isinstance(
        instantiate(scheduler)(optimizer),
        torch.optim.lr_scheduler.LRScheduler | torch.optim.lr_scheduler.ReduceLROnPlateau,
    )


def test_the_splits_come_with_the_data():
    """A data config says which of its sequences train, validate and test; a protocol brings only its
    pairing rules, except the papers' protocols, whose own KITTI split is part of the protocol."""

    def splits(*overrides):
        return OmegaConf.to_container(compose_config("pairs", list(overrides)).protocol.splits, resolve=True)

    assert splits() == {"train": [0, 1, 2, 3, 4, 5], "val": [6, 7], "test": [8, 9, 10]}
    assert splits("data=synthetic_random", "protocol=transfer") == {
        "train": list(range(16)),
        "val": [16, 17, 18],
        "test": [19, 20, 21],
    }
    assert splits("data=synthetic_indoor_mix", "protocol=transfer")["test"] == [19, 20, 21, 29]
    assert splits("data=synthetic_mixed", "protocol=dfgat") == {
        "train": [0, 1, 2, 3, 4, 5, 6, 7, 9],
        "val": [8],
        "test": [10],
    }
    assert splits("data=own", "protocol=own_drive") == {"all": [0]}
    assert splits("data=own", "protocol=own_finetune") == {"train": [0], "val": [0], "test": [0]}


def test_config_typo_is_named():
    with pytest.raises(ConfigCompositionException, match=r"rooot"):
        compose_config("pairs", ["data.rooot=/x"])
    with pytest.raises(ConfigCompositionException, match=r"protocol.*standrad"):
        compose_config("pairs", ["protocol=standrad"])


def test_kitti_needs_a_root():
    cfg = compose_config("pairs", ["data=kitti"])
    with pytest.raises(Exception, match=r"data.root"):
        OmegaConf.to_container(cfg.data, resolve=True, throw_on_missing=True)


class _TinyRegressor(L.LightningModule):
    """Learns the pair's yaw from the clouds' means: enough to exercise data, trainer, loggers, callbacks."""

    def __init__(self):
        super().__init__()
        self.layer = torch.nn.Linear(6, 1)

    def _loss(self, batch):
        src = torch.stack(
            [c.mean(0) for c in torch.split(batch["src_points"], batch["src_lengths"].tolist())]
        )
        ref = torch.stack(
            [c.mean(0) for c in torch.split(batch["ref_points"], batch["ref_lengths"].tolist())]
        )
        target = torch.atan2(batch["transform"][:, 1, 0], batch["transform"][:, 0, 0])
        return torch.nn.functional.mse_loss(self.layer(torch.cat([src, ref], 1)).squeeze(1), target)

    def training_step(self, batch, batch_idx):
        loss = self._loss(batch)
        self.log("train/loss", loss, batch_size=len(batch["transform"]))
        return loss

    def validation_step(self, batch, batch_idx):
        self.log("val/score", -self._loss(batch), batch_size=len(batch["transform"]))

    def configure_optimizers(self):
        return torch.optim.Adam(self.parameters(), lr=1e-2)


def test_trainer_logger_callbacks_and_datamodule_configs_run(tmp_path):
    world = np.random.default_rng(0).uniform([-40, -40, -2], [60, 60, 8], size=(20000, 3))
    for sequence in range(11):
        write_sequence(tmp_path / "kitti", sequence, world, straight_drive(12, step=1.0))
    cfg = compose_config(
        "pairs",
        [
            "data=kitti",
            f"data.root={tmp_path / 'kitti'}",
            "protocol=mdgat",
            f"paths.pairs_dir={tmp_path / 'pairs'}",
            "+trainer=cpu",
            "+logger=many",
            "+callbacks=default",
            "+datamodule=pairs",
            "+monitor=val/score",
            "datamodule.num_workers=0",
            "datamodule.batch_size=2",
            "trainer.max_epochs=2",
        ],
    )
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(tmp_path / "run")  # what a real Hydra run sets
    HydraConfig.instance().set_config(cfg)
    build_pair_lists(
        cfg.data.root,
        PairProtocol.from_config(OmegaConf.to_container(cfg.protocol, resolve=True)),
        cfg.paths.pairs_dir,
        num_workers=1,
        progress=False,
    )
    datamodule = instantiate(cfg.datamodule)
    loggers = [instantiate(c) for c in cfg.logger.values()]
    callbacks = [instantiate(c) for c in cfg.callbacks.values()]
    trainer = instantiate(cfg.trainer, logger=loggers, callbacks=callbacks)
    trainer.fit(_TinyRegressor(), datamodule=datamodule)
    run = Path(cfg.paths.output_dir)
    assert (run / "checkpoints" / "last.ckpt").is_file()
    metrics = next((run / "csv").rglob("metrics.csv")).read_text()
    assert "train/loss" in metrics and "val/score" in metrics
    assert list((run / "wandb").glob("offline-run-*")), "wandb wrote no offline run"
    assert list((run / "tensorboard").rglob("events.out.tfevents.*"))
    batch = next(iter(datamodule.train_dataloader()))
    assert batch["src_points"].shape == (int(batch["src_lengths"].sum()), 3)
    assert batch["transform"].shape == (2, 4, 4)
