"""dfgat-eval: the registration benchmark (every method on the same pairs; Tables 1-3). A thin shell
over `dfgat.workflow.evaluation.evaluate_registration` (the folder locked, `dfgat.eval.runner.open_benchmark`, the
tables printed), which the recipes run too."""

from __future__ import annotations

from typing import Any

import hydra
from omegaconf import DictConfig

from dfgat.cli.common import config_dir, reports_hydra_errors, reports_user_errors
from dfgat.workflow.evaluation import evaluate_registration


@reports_hydra_errors("dfgat-eval", "eval")
@hydra.main(version_base="1.3", config_path=config_dir(), config_name="eval")
@reports_user_errors("dfgat-eval")
def main(cfg: DictConfig) -> dict[str, Any]:
    return evaluate_registration(cfg)


if __name__ == "__main__":
    main()
