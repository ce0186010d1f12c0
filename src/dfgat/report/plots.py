"""The report's pictures as PNG bytes (matplotlib, Agg canvas): training curves per job, CDFs of the
registration errors per method, and precision / recall / F1 against the match threshold."""

from __future__ import annotations

import io
import math
import textwrap
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from dfgat.report.collect import Evaluation, Job, threshold_columns
from dfgat.report.tables import best_val_epoch


@dataclass
class Plot:
    title: str
    alt: str
    caption: str
    png: bytes


def _figure(columns: int = 1):
    # a bare Figure on an Agg canvas: no pyplot state, no display backend needed
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(4.8 * columns, 3.6), dpi=100, layout="constrained")
    FigureCanvasAgg(figure)
    return figure, [figure.add_subplot(1, columns, i + 1) for i in range(columns)]


def _png(figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", bbox_inches="tight", metadata={"Software": None})
    return buffer.getvalue()


def _legend_below(figure, axes) -> None:
    """The legend under the plot, long labels wrapped, the figure grown to fit: run labels can be
    long, and a legend inside the axes would hide the curves or squeeze the plot to nothing."""
    handles, labels = axes.get_legend_handles_labels()
    if not handles:
        return
    width, height = figure.get_size_inches()
    wrapped = [textwrap.fill(label, int(12 * width)) for label in labels]  # ~12 characters an inch at 8 pt
    lines = sum(label.count("\n") + 1 for label in wrapped)
    figure.set_size_inches(width, height + 0.18 * lines + 0.2)
    figure.legend(handles, wrapped, loc="outside lower center", fontsize=8, frameon=False)


def _train_loss_per_epoch(job: Job) -> dict[int, float]:
    """The epoch's training loss: train/loss_epoch as logged, else the mean of the step losses."""
    history = job.history
    for name in ("train/loss_epoch", "train/loss"):
        per_epoch = history.per_epoch(name)
        if per_epoch:
            return per_epoch
    steps = defaultdict(list)
    for row in history.rows:
        if "train/loss_step" in row and "epoch" in row:
            steps[int(row["epoch"])].append(row["train/loss_step"])
    return {epoch: float(np.mean(values)) for epoch, values in steps.items()}


def _validation_curve(job: Job) -> tuple[str, dict[int, float]]:
    for name in ([job.monitor] if job.monitor else []) + ["val/f1", "val/success"]:
        per_epoch = job.history.per_epoch(name)
        if per_epoch:
            return name, per_epoch
    return "", {}


def training_curves(job: Job) -> Plot | None:
    """train/loss and the validation monitor (val/f1 for the matcher) against the epoch."""
    if job.history is None:
        return None
    losses = _train_loss_per_epoch(job)
    val_name, val_values = _validation_curve(job)
    if not losses and not val_values:
        return None
    figure, (loss_axes, val_axes) = _figure(2)
    if losses:
        epochs = sorted(losses)
        loss_axes.plot(epochs, [losses[e] for e in epochs], marker="o", markersize=3)
    loss_axes.set(xlabel="epoch", ylabel="train/loss", title="training loss")
    if val_values:
        epochs = sorted(val_values)
        val_axes.plot(epochs, [100.0 * val_values[e] for e in epochs], marker="o", markersize=3, color="C1")
        best = best_val_epoch(job)
        if best in val_values:
            val_axes.plot(
                [best], [100.0 * val_values[best]], marker="*", markersize=12, color="C3", label="best"
            )
            val_axes.legend(loc="lower right")
    val_axes.set(xlabel="epoch", ylabel=f"{val_name or 'val'} (%)", title="validation")
    figure.suptitle(textwrap.fill(job.label, 110), fontsize=9)
    return Plot(
        title=f"Training curves: {job.label}",
        alt=f"train/loss and {val_name or 'validation metric'} against the epoch for {job.label}",
        caption=f"{job.label}: training loss (left) and {val_name or 'validation metric'} in percent (right) per epoch, the kept (best) epoch starred; from {job.history.path}.",
        png=_png(figure),
    )


def _finite_values(rows: list[dict], method: str, column: str) -> np.ndarray:
    values = np.array([row[column] for row in rows if row.get("method") == method], dtype=float)
    return values[np.isfinite(values)]


def _evaluation_methods(jobs: list[Job]) -> list[tuple[str, Evaluation, str]]:
    """(line label, evaluation, method key) for every method with rows in a pairs.csv."""
    evaluated = [job for job in jobs if job.evaluation is not None and job.evaluation.pairs]
    lines = []
    for job in evaluated:
        evaluation = job.evaluation
        for method in dict.fromkeys(row["method"] for row in evaluation.pairs):
            label = evaluation.method_label(method)
            lines.append((f"{job.label}: {label}" if len(evaluated) > 1 else label, evaluation, method))
    return lines


def error_cdfs(jobs: list[Job]) -> list[Plot]:
    """The CDF of RRE and of RTE over all pairs, one line per method."""
    lines = _evaluation_methods(jobs)
    if not lines:
        return []
    plots = []
    for column, unit, name in (("rre_deg", "deg", "RRE"), ("rte_cm", "cm", "RTE")):
        figure, (axes,) = _figure()
        for label, evaluation, method in lines:
            values = np.sort(_finite_values(evaluation.pairs, method, column))
            if len(values):
                # a log axis keeps both the sub-degree bulk and the failed pairs visible
                shown = np.maximum(np.concatenate([values[:1], values]), 1e-3)
                fraction = np.arange(len(values) + 1) / len(values)  # 0 just before the smallest error
                axes.step(shown, fraction, where="post", label=label)
        axes.set(
            xscale="log", xlabel=f"{name} ({unit}, log scale)", ylabel="fraction of pairs", ylim=(0, 1.02)
        )
        axes.set_title(f"CDF of {name}")
        axes.grid(True, alpha=0.3)
        _legend_below(figure, axes)
        plots.append(
            Plot(
                title=f"CDF of {name}",
                alt=f"cumulative distribution of the {name} in {unit} per method",
                caption=f"Fraction of pairs whose {name} is at most x, per method, over all pairs of pairs.csv (failed pairs included).",
                png=_png(figure),
            )
        )
    return plots


def threshold_curves(jobs: list[Job]) -> Plot | None:
    """Precision, recall and F1 against the match threshold from thresholds.csv; without one, the F1
    the training jobs logged per threshold (test/f1@t, else val/f1@t of the best epoch)."""
    evaluated = [job for job in jobs if job.evaluation is not None and job.evaluation.thresholds]
    if evaluated:
        figure, axes = _figure(3)
        for job in evaluated:
            evaluation = job.evaluation
            for method in dict.fromkeys(row["method"] for row in evaluation.thresholds):
                rows = sorted(
                    (row for row in evaluation.thresholds if row["method"] == method),
                    key=lambda r: r["threshold"],
                )
                label = evaluation.method_label(method)
                label = f"{job.label}: {label}" if len(evaluated) > 1 else label
                for panel, column in zip(axes, ("precision", "recall", "f1")):
                    panel.plot(
                        [r["threshold"] for r in rows],
                        [r[column] for r in rows],
                        marker="o",
                        markersize=3,
                        label=label,
                    )
        for panel, name in zip(axes, ("precision", "recall", "F1")):
            panel.set(xlabel="match threshold", ylabel=f"{name} (%)", title=name)
            panel.grid(True, alpha=0.3)
        _legend_below(figure, axes[0])
        return Plot(
            title="Precision and recall against the match threshold",
            alt="precision, recall and F1 in percent against the match confidence threshold per method",
            caption="Precision (left), recall (middle) and F1 (right) of the matches kept at each confidence threshold, from thresholds.csv.",
            png=_png(figure),
        )
    curves = []
    for job in jobs:
        points = threshold_columns(job.final_metrics, "test")
        stage = "test"
        if not points:
            epoch = best_val_epoch(job)
            values = job.history.epoch_values(epoch, "val/") if epoch is not None else job.final_metrics
            points, stage = threshold_columns(values, "val"), "val"
        points = [(t, v) for t, v in points if math.isfinite(v)]
        if points:
            curves.append((f"{job.label} ({stage})", points))
    if not curves:
        return None
    figure, (axes,) = _figure()
    for label, points in curves:
        axes.plot(
            [t for t, _ in points], [100.0 * v for _, v in points], marker="o", markersize=3, label=label
        )
    axes.set(xlabel="match threshold", ylabel="F1 (%)", title="F1 against the match threshold")
    axes.grid(True, alpha=0.3)
    _legend_below(figure, axes)
    return Plot(
        title="F1 against the match threshold",
        alt="F1 in percent against the match confidence threshold per run",
        caption="F1 of the matches kept at each confidence threshold, from the f1@t columns of metrics.csv: the test values where logged, else the best validation epoch's.",
        png=_png(figure),
    )


def build_plots(jobs: list[Job]) -> list[Plot]:
    plots = [plot for plot in (training_curves(job) for job in jobs) if plot is not None]
    plots += error_cdfs(jobs)
    threshold = threshold_curves(jobs)
    return plots + ([threshold] if threshold else [])
