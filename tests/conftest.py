"""Shared fixtures: the configs, and a small synthetic KITTI-format dataset generated once per session."""

import os
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from helpers.configs import compose_config

# keep the two cores for the test processes themselves
os.environ.setdefault("OMP_NUM_THREADS", "2")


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
