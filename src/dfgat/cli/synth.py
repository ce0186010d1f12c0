"""dfgat-synth: write the embedded synthetic dataset in the KITTI odometry layout."""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from dfgat.cli.common import config_dir, reports_hydra_errors, reports_user_errors
from dfgat.workflow.stages import synthesise


@reports_hydra_errors("dfgat-synth", "synth")
@hydra.main(version_base="1.3", config_path=config_dir(), config_name="synth")
@reports_user_errors("dfgat-synth")
def main(cfg: DictConfig) -> None:
    synthesise(cfg)


if __name__ == "__main__":
    main()
