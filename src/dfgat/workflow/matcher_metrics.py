"""dfgat-test-matcher's job: a trained matcher checkpoint tested on the keypoint cache, with Table 1's
matching metrics printed (the registration benchmark on scans is dfgat-eval)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from omegaconf import DictConfig

from dfgat.workflow.job import log
from dfgat.workflow.training import instantiate_list, read_ckpt_path, start_lightning_job

# DFGAT paper, Table 1 (KITTI), in percent
PAPER_MATCHING = {"precision": 80.4, "accuracy": 90.2, "recall": 76.1, "f1": 78.2}
METRICS = ("precision", "accuracy", "recall", "f1")


def config_differences(
    recorded: Mapping[str, Any], configured: Mapping[str, Any], prefix: str = ""
) -> list[str]:
    """Two nested matcher configs -> 'key: checkpoint X vs config Y' for every value that differs."""
    differences = []
    for key in sorted(set(recorded) | set(configured)):
        a, b = recorded.get(key), configured.get(key)
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            differences += config_differences(a, b, f"{prefix}{key}.")
        elif a != b:
            differences.append(f"{prefix}{key}: checkpoint {a!r} vs config {b!r}")
    return differences


def print_matching_table(metrics: Mapping[str, float], stage: str, threshold: float, title: str) -> None:
    """Precision, accuracy, recall and F1 in percent, with the paper's row for comparison."""
    from rich import print as rich_print
    from rich.table import Table

    table = Table(title=title)
    table.add_column("matches")
    for name in ("P (%)", "A (%)", "R (%)", "F1 (%)", "matchable (%)"):
        table.add_column(name, justify="right")
    share = metrics.get(f"{stage}/matchable_share", float("nan"))
    table.add_row(
        f"threshold {threshold:g}",
        *(f"{100 * metrics[f'{stage}/{name}']:.1f}" for name in METRICS),
        f"{100 * share:.1f}",
    )
    if f"{stage}/best_threshold" in metrics:
        table.add_row(
            f"best threshold {metrics[f'{stage}/best_threshold']:g}",
            "",
            "",
            "",
            f"{100 * metrics[f'{stage}/f1_at_best_threshold']:.1f}",
            "",
        )
    table.add_row(
        "DFGAT paper (KITTI, MDGAT's pairs and rule)",
        *(f"{PAPER_MATCHING[name]:.1f}" for name in METRICS),
        "",
        style="dim",
    )
    rich_print(table)


def test_matcher(cfg: DictConfig) -> dict[str, float]:
    """Build the datamodule and the model from the config, load ckpt_path, test; returns the metrics."""
    from hydra.utils import instantiate

    checkpoint = read_ckpt_path(cfg.ckpt_path)  # first: a missing ckpt_path fails before any output
    output_dir, datamodule, model = start_lightning_job(
        cfg, ("data", "protocol", "datamodule", "model", "ckpt_path")
    )
    recorded = checkpoint.get("matcher_config")
    if recorded is not None:
        differences = config_differences(recorded, model.matcher.config)
        if differences:
            raise ValueError(
                f"ckpt_path={cfg.ckpt_path} holds another matcher than the configured one: "
                + "; ".join(differences)
                + ". Pass the experiment and model overrides it was trained with."
            )
    trainer = instantiate(
        cfg.trainer,
        logger=instantiate_list(cfg.get("logger")) or False,
        callbacks=instantiate_list(cfg.get("callbacks")),
    )
    trainer.test(model=model, datamodule=datamodule, ckpt_path=str(cfg.ckpt_path), weights_only=True)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    split = datamodule.splits["test"]
    heading = datamodule.eval_src_heading
    print_matching_table(
        metrics,
        "test",
        float(model.hparams.match_threshold),
        f"matching on {cfg.data.name} / {cfg.protocol.name} / {split}"
        + (f", sources at heading {heading}" if heading else "")
        + f"; ground truth: rule {cfg.ground_truth.rule}, {cfg.ground_truth.radius:g} m"
        + (
            f", pairs under {100 * cfg.ground_truth.min_positive_share:g} % matchable left out "
            f"({int(metrics.get('test/pairs_left_out', 0))})"
            if cfg.ground_truth.min_positive_share
            else ""
        ),
    )
    log.info("outputs in %s", output_dir)
    return metrics
