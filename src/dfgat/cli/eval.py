"""dfgat-eval: the registration benchmark (every method on the same pairs; Tables 1-3). A thin shell
over `dfgat.eval.runner.run_benchmark`: the config composed, the folder locked, the tables printed."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig

from dfgat.cli.common import (
    config_dir,
    log,
    optional_count,
    print_config,
    reports_user_errors,
    save_run_info,
)


def print_tables(report: dict[str, Any]) -> None:
    """Tables 1-3 of a run's report (dfgat-report's layouts) and where its files are."""
    from rich.console import Console

    from dfgat.report.tables import to_rich

    console = Console() if sys.stdout.isatty() else Console(width=160)
    for table in report["tables"].values():
        console.print(to_rich(table))
    console.print(f"report: {report['paths']['markdown']}, {report['paths']['html']}", highlight=False)


def print_set_summary(sets: dict[str, dict[str, Any]]) -> None:
    """Success, and the median RTE / RRE of the successful pairs, per set and method."""
    from rich.console import Console
    from rich.table import Table

    methods = list(dict.fromkeys(m for entry in sets.values() for m in entry))
    table = Table(title="per set: success % (pairs), median RTE cm / RRE deg of the successful pairs")
    table.add_column("set")
    for method in methods:
        table.add_column(method, justify="right")
    for name, entry in sets.items():
        cells = [
            f"{entry[m]['success']:.1f} ({entry[m]['pairs']}) "
            f"{entry[m]['rte_cm_median']:.1f} / {entry[m]['rre_deg_median']:.2f}"
            if m in entry
            else ""
            for m in methods
        ]
        table.add_row(name, *cells)
    Console(width=160).print(table)


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """The benchmark into the Hydra run folder, which no other run may write meanwhile (folder_lock)
    -> the summary (summary.json's content)."""
    from hydra.core.hydra_config import HydraConfig

    from dfgat.data.folder_lock import folder_lock
    from dfgat.eval.runner import run_benchmark

    print_config(
        cfg, ("data", "protocol", "weights", "matcher_ckpt", "mdgat_ckpt", "methods", "split", "robustness")
    )
    num_pairs = optional_count(cfg, "num_pairs")
    torch_threads = optional_count(cfg, "torch_threads")
    output_dir = Path(HydraConfig.get().runtime.output_dir)
    with folder_lock(output_dir, "dfgat-eval"):
        run = run_benchmark(cfg, output_dir, num_pairs, torch_threads, save_run_info=save_run_info)
    print_tables(run.report)
    if "sets" in run.summary:
        print_set_summary(run.summary["sets"])
    log.info("outputs in %s", output_dir)
    return run.summary


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="eval")
@reports_user_errors("dfgat-eval")
def main(cfg: DictConfig) -> dict[str, Any]:
    return evaluate(cfg)


if __name__ == "__main__":
    main()
