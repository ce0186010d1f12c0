"""dfgat-synth: write the embedded synthetic dataset in the KITTI odometry layout."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from dfgat.cli.common import config_dir, log, print_config, reports_user_errors


def synthesise(cfg: DictConfig) -> dict:
    from dfgat.data.synthetic.generate import generate_dataset
    from dfgat.viz.birdseye import render_birds_eye

    root = Path(cfg.data.root).resolve()
    generator = cfg.data.generator
    summary = generate_dataset(
        root=root,
        sequences=list(cfg.data.sequences),
        frames_per_sequence=int(generator.frames_per_sequence),
        seed=int(generator.seed),
        sensor_cfg=OmegaConf.to_container(cfg.sensor, resolve=True),
        scene_cfg=OmegaConf.to_container(generator.scene, resolve=True),
        motion_skew=bool(generator.motion_skew),
        overwrite=bool(cfg.overwrite),
        indoor_sequences=list(generator.indoor_sequences),
        indoor_scene_cfg=OmegaConf.to_container(generator.indoor_scene, resolve=True),
    )
    if cfg.birds_eye_png:
        sequence = int(cfg.data.sequences[0])
        png = root / f"birds_eye_{sequence:02d}.png"
        render_birds_eye(root, sequence, png)
        summary["birds_eye_png"] = str(png)
    log.info("synthetic dataset at %s: %s", root, summary)
    return summary


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="synth")
@reports_user_errors("dfgat-synth")
def main(cfg: DictConfig) -> None:
    print_config(cfg, ("data", "sensor"))
    synthesise(cfg)


if __name__ == "__main__":
    main()
