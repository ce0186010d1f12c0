"""Shared by the synthetic-data tests: how far ICP moves from a written ground-truth pose, and a
shipped data config's drive generated as `dfgat-synth` would."""

from __future__ import annotations

import numpy as np

from dfgat.geometry.registration import icp
from dfgat.metrics.registration import transform_errors
from helpers.configs import compose_config


def icp_movement(drive, i: int, j: int, init: np.ndarray, max_correspondence_distance: float) -> np.ndarray:
    """Point-to-plane ICP of scan j onto scan i of a KittiOdometry drive, started at `init` (4, 4):
    -> (translation m, rotation deg) between where it ends and where it started."""
    result = icp(
        drive.read_scan(j).xyz,
        drive.read_scan(i).xyz,
        init=init,
        max_correspondence_distance=max_correspondence_distance,
        max_iteration=50,
        voxel_size=0.1,
        method="point_to_plane",
    )
    return np.asarray(transform_errors(result.transformation, init))


def median_icp_movement(drive, frames: int, max_correspondence_distance: float) -> tuple[float, float]:
    """Median ICP movement from the ground truth over consecutive pairs (i, i+1), i < frames."""
    movements = [
        icp_movement(drive, i, i + 1, drive.relative_transform(i, i + 1), max_correspondence_distance)
        for i in range(frames)
    ]
    translation, rotation = np.median(np.array(movements), axis=0)
    return float(translation), float(rotation)


def generate_config_drive(root, data: str, sensor: str) -> dict:
    """`dfgat-synth data=<data> sensor=<sensor>` into `root`, without a progress bar -> the config's
    generator settings (plain values)."""
    from omegaconf import OmegaConf

    from dfgat.data.synthetic.generate import generate_dataset

    cfg = compose_config("synth", [f"data={data}", f"sensor={sensor}"])
    generator = OmegaConf.to_container(cfg.data.generator, resolve=True)
    generate_dataset(
        root,
        list(cfg.data.sequences),
        generator["frames_per_sequence"],
        seed=generator["seed"],
        sensor_cfg=OmegaConf.to_container(cfg.sensor, resolve=True),
        scene_cfg=generator["scene"],
        indoor_sequences=generator["indoor_sequences"],
        indoor_scene_cfg=generator["indoor_scene"],
        progress=False,
    )
    return {"splits": OmegaConf.to_container(cfg.data.splits), **generator}
