"""The evaluation stage (dfgat-eval, a recipe's `evaluate` step): a composed config in, the benchmark
run into the Hydra run folder (or resumed), its tables printed, the summary out."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from dfgat.workflow.job import log, optional_count, print_config, save_run_info


def print_tables(report: dict[str, Any]) -> None:
    """Tables 1-3 of a run's report (dfgat-report's layouts) and where its files are."""
    from rich.console import Console

    from dfgat.report.formats import to_rich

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


def evaluate_registration(cfg: DictConfig) -> dict[str, Any]:
    """The benchmark into the Hydra run folder, which no other run may write meanwhile (folder_lock)
    -> the summary (summary.json's content)."""
    from hydra.core.hydra_config import HydraConfig

    from dfgat.data.folder_lock import folder_lock
    from dfgat.eval.runner import open_benchmark
    from dfgat.eval.settings import eval_settings

    print_config(
        cfg, ("data", "protocol", "weights", "matcher_ckpt", "mdgat_ckpt", "methods", "split", "robustness")
    )
    num_pairs = optional_count(cfg, "num_pairs")
    torch_threads = optional_count(cfg, "torch_threads")
    output_dir = Path(HydraConfig.get().runtime.output_dir)
    settings = eval_settings(OmegaConf.to_container(cfg, resolve=True))
    with folder_lock(output_dir, "dfgat-eval"):
        opened = open_benchmark(settings, output_dir)  # every check first: nothing written yet
        save_run_info(cfg, output_dir)
        run = opened.run(num_pairs, torch_threads)
    print_tables(run.report)
    if "sets" in run.summary:
        print_set_summary(run.summary["sets"])
    log.info("outputs in %s", output_dir)
    return run.summary
