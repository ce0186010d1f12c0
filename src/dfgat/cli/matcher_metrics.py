"""dfgat-test-matcher: test a trained matcher checkpoint on the keypoint cache and print Table 1's
matching metrics (a thin shell over dfgat.workflow.matcher_metrics.test_matcher)."""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from dfgat.cli.common import config_dir, reports_hydra_errors, reports_user_errors
from dfgat.workflow.matcher_metrics import test_matcher


@reports_hydra_errors("dfgat-test-matcher", "test_matcher")
@hydra.main(version_base="1.3", config_path=config_dir(), config_name="test_matcher")
@reports_user_errors("dfgat-test-matcher")
def main(cfg: DictConfig) -> dict[str, float]:
    return test_matcher(cfg)


if __name__ == "__main__":
    main()
