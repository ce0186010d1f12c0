"""dfgat-extract: run a trained backbone over the frames of a pair list and write the keypoint cache."""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from dfgat.cli.common import config_dir, reports_hydra_errors, reports_user_errors
from dfgat.workflow.stages import extract_keypoints


@reports_hydra_errors("dfgat-extract", "extract")
@hydra.main(version_base="1.3", config_path=config_dir(), config_name="extract")
@reports_user_errors("dfgat-extract")
def main(cfg: DictConfig) -> None:
    extract_keypoints(cfg)


if __name__ == "__main__":
    main()
