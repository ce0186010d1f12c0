"""dfgat-train: train the DFGAT matcher on the keypoint cache (resumable with ckpt_path)."""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from dfgat.cli.common import config_dir, reports_hydra_errors, reports_user_errors
from dfgat.workflow.training import optimized_metric, train


@reports_hydra_errors("dfgat-train", "train")
@hydra.main(version_base="1.3", config_path=config_dir(), config_name="train")
@reports_user_errors("dfgat-train")
def main(cfg: DictConfig) -> float | None:
    return optimized_metric(cfg, train(cfg))


if __name__ == "__main__":
    main()
