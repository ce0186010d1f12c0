"""dfgat-pairs: build a protocol's pair lists with ICP-refined ground truth (resumable)."""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from dfgat.cli.common import config_dir, reports_hydra_errors, reports_user_errors
from dfgat.workflow.stages import build_pairs


@reports_hydra_errors("dfgat-pairs", "pairs")
@hydra.main(version_base="1.3", config_path=config_dir(), config_name="pairs")
@reports_user_errors("dfgat-pairs")
def main(cfg: DictConfig) -> None:
    build_pairs(cfg)


if __name__ == "__main__":
    main()
