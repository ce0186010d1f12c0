"""Shared fixtures: the configs, and a small synthetic KITTI-format dataset generated once per session."""

import os
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "src" / "dfgat" / "conf")

# keep the two cores for the test processes themselves
os.environ.setdefault("OMP_NUM_THREADS", "2")


def compose_config(config_name: str, overrides: list[str] | None = None):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name=config_name, overrides=overrides or [], return_hydra_config=True)


@pytest.fixture(scope="session")
def synthetic_mini(tmp_path_factory) -> Path:
    """The `synthetic_mini` dataset (11 short sequences), generated with the shipped config."""
    from dfgat.data.synthetic.generate import generate_dataset

    cfg = compose_config("synth", ["data=synthetic_mini"])
    root = tmp_path_factory.mktemp("synthetic_mini")
    generate_dataset(
        root=root,
        sequences=list(cfg.data.sequences),
        frames_per_sequence=int(cfg.data.generator.frames_per_sequence),
        seed=int(cfg.data.generator.seed),
        sensor_cfg=OmegaConf.to_container(cfg.sensor, resolve=True),
        scene_cfg=OmegaConf.to_container(cfg.data.generator.scene, resolve=True),
        motion_skew=False,
        progress=False,
    )
    return root
