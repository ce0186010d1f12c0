"""The paper's table layouts built from the collected jobs: the training / matching table (Tables 4,
5, 6 and 1) and, from dfgat-eval's summary.json, Tables 1 (matching), 2 (failure) and 3
(registration), the best value per column marked; dfgat.report.formats writes them (Markdown, CSV,
rich)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from dfgat.report.collect import Job

MISSING = "–"


def is_finite(value: Any) -> bool:
    return isinstance(value, float | int) and math.isfinite(value)


@dataclass(frozen=True)
class Column:
    header: str
    digits: int | None = None  # None: a text column
    better: str | None = None  # "max" or "min": which value is bold
    optional: bool = False  # dropped when no row has a value


@dataclass
class Table:
    name: str  # the CSV's file stem
    title: str
    caption: str
    columns: list[Column]
    rows: list[dict[str, Any]]  # header -> label text or number (NaN where not applicable)

    def cell(self, row: dict[str, Any], column: Column) -> str:
        value = row.get(column.header)
        if column.digits is None:
            return MISSING if value is None else str(value)
        if value is None or not math.isfinite(value):
            return MISSING
        return f"{value:.{column.digits}f}"

    def best_rows(self, column: Column) -> set[int]:
        """The rows holding the column's best value as printed (printed ties are all bold)."""
        if column.better is None or column.digits is None:
            return set()
        shown = {
            i: round(row[column.header], column.digits)
            for i, row in enumerate(self.rows)
            if is_finite(row.get(column.header))
        }
        if len(shown) < 2:
            return set()  # one number is not a comparison
        best = max(shown.values()) if column.better == "max" else min(shown.values())
        return {i for i, value in shown.items() if value == best}

    def formatted(self) -> list[list[tuple[str, bool]]]:
        """Each row's cells as (text, is_best)."""
        best = {column.header: self.best_rows(column) for column in self.columns}
        return [
            [(self.cell(row, column), i in best[column.header]) for column in self.columns]
            for i, row in enumerate(self.rows)
        ]


def _finalise(table: Table) -> Table:
    """Drop the optional columns no row fills."""
    table.columns = [
        column
        for column in table.columns
        if not column.optional or any(is_finite(row.get(column.header)) for row in table.rows)
    ]
    return table


# (header, logged name, factor to the printed unit); logged fractions print as percent
MATCHING_METRICS = (
    ("P (%)", "precision", 100.0),
    ("A (%)", "accuracy", 100.0),
    ("R (%)", "recall", 100.0),
    ("F1 (%)", "f1", 100.0),
)
# what dfgat-train-backbone logs instead of matching metrics
BACKBONE_METRICS = (
    ("FMR (%)", "feature_match_recall", 100.0),
    ("IR (%)", "inlier_ratio", 100.0),
    ("success (%)", "success", 100.0),
    ("RTE (cm)", "rte_cm", 1.0),
    ("RRE (deg)", "rre_deg", 1.0),
)
_LOWER_IS_BETTER = {"rte_cm", "rre_deg"}
_BEST_MONITORS = ("val/f1", "val/success")


def best_val_epoch(job: Job) -> int | None:
    """The epoch the checkpoint callback kept: the first maximum of the job's monitor (mode max)."""
    if job.history is None:
        return None
    candidates = ([job.monitor] if job.monitor else []) + list(_BEST_MONITORS)
    for monitor in candidates:
        per_epoch = {e: v for e, v in job.history.per_epoch(monitor).items() if math.isfinite(v)}
        if per_epoch:
            return max(sorted(per_epoch), key=lambda epoch: per_epoch[epoch])
    return None


def reported_metrics(job: Job) -> tuple[str, dict[str, float]]:
    """(where from, logged name -> value): the test metrics when logged, else the best validation
    epoch's, else the last validation values of metrics.json."""
    names = [name for _, name, _ in MATCHING_METRICS + BACKBONE_METRICS]
    final = job.final_metrics
    test = {name: final[f"test/{name}"] for name in names if f"test/{name}" in final}
    if test:
        return "test", test
    epoch = best_val_epoch(job)
    if epoch is not None:
        values = job.history.epoch_values(epoch, "val/")
        return f"val, epoch {epoch}", {
            name: values[f"val/{name}"] for name in names if f"val/{name}" in values
        }
    val = {name: final[f"val/{name}"] for name in names if f"val/{name}" in final}
    return ("val, last", val) if val else (MISSING, {})


def _best_val(job: Job, name: str) -> float:
    """val/<name>_best as logged (a MaxMetric), else the maximum over the epochs."""
    logged = job.final_metrics.get(f"val/{name}_best")
    if logged is not None:
        return logged
    if job.history is None:
        return math.nan
    values = [v for v in job.history.per_epoch(f"val/{name}").values() if math.isfinite(v)]
    return max(values) if values else math.nan


def training_table(jobs: list[Job]) -> Table:
    rows = []
    for job in jobs:
        source, metrics = reported_metrics(job)
        row: dict[str, Any] = {"run": job.label, "metrics": source}
        for header, name, factor in MATCHING_METRICS + BACKBONE_METRICS:
            row[header] = factor * metrics[name] if name in metrics else math.nan
        row["best val F1 (%)"] = 100.0 * _best_val(job, "f1")
        row["best val success (%)"] = 100.0 * _best_val(job, "success")
        epochs = job.history.epochs_trained if job.history else None
        row["epochs"] = math.nan if epochs is None else float(epochs)
        rows.append(row)
    sources = {row["metrics"] for row in rows}
    if sources == {"test"}:
        caption = "Test metrics of each run."
    elif "test" not in sources:
        caption = "No test metrics logged: the validation metrics of each run's best epoch (by its monitor)."
    else:
        caption = (
            "Test metrics where logged, else the best validation epoch's; the metrics column says which."
        )
    columns = [Column("run"), Column("metrics")]
    columns += [Column(header, 1, "max") for header, _, _ in MATCHING_METRICS]
    columns += [
        Column(header, 2 if factor == 1.0 else 1, "min" if name in _LOWER_IS_BETTER else "max", optional=True)
        for header, name, factor in BACKBONE_METRICS
    ]
    columns += [
        Column("best val F1 (%)", 1, "max"),
        Column("best val success (%)", 1, "max", optional=True),
        Column("epochs", 0),
    ]
    caption += " Values in percent except RTE and RRE; the best per column in bold."
    return _finalise(Table("training", "Training and matching", caption, columns, rows))


SEED_OVERRIDE = "seed="
SIGNIFICANCE_STDS = 2.0  # a difference counts only beyond this many standard deviations


def _without_seed(label: str) -> str:
    parts = [part for part in label.split(", ") if not part.startswith(SEED_OVERRIDE)]
    return ", ".join(parts) or "all"


def seed_groups(jobs: list[Job]) -> list[tuple[str, list[Job]]]:
    """Jobs whose overrides differ only by `seed=`, grouped in first-seen order -> (label, jobs)."""
    groups: dict[tuple[str, ...], list[Job]] = {}
    for job in jobs:
        key = (job.task, *sorted(o for o in job.overrides if not o.startswith(SEED_OVERRIDE)))
        groups.setdefault(key, []).append(job)
    return [(_without_seed(group[0].label), group) for group in groups.values()]


def _mean_std(values: list[float]) -> tuple[float, float]:
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return math.nan, math.nan
    mean = sum(finite) / len(finite)
    if len(finite) < 2:
        return mean, math.nan
    return mean, math.sqrt(sum((v - mean) ** 2 for v in finite) / (len(finite) - 1))


def seeds_table(jobs: list[Job]) -> Table | None:
    """Tables 4-6 over seeds: per group of jobs that differ only by their seed, the mean and sample
    standard deviation of P, A, R and F1 (each job's reported metrics, as in the training table), and
    whether its F1 differs from the best group's beyond SIGNIFICANCE_STDS times the larger of the two
    standard deviations. None when no group has two seeds."""
    groups = [(label, group) for label, group in seed_groups(jobs) if len(group) >= 2]
    if not groups:
        return None
    rows = []
    for label, group in groups:
        reported = [reported_metrics(job) for job in group]
        metrics = [values for _, values in reported]
        # "test" for finished sweeps; a job still running reports its best validation epoch instead
        sources = sorted({source.split(",")[0] for source, _ in reported})
        # seeds = the jobs that have an F1 to average (a job just started has none yet)
        finite_f1 = sum(is_finite(m.get("f1", math.nan)) for m in metrics)
        row: dict[str, Any] = {"run": label, "metrics": ", ".join(sources), "seeds": float(finite_f1)}
        for header, name, factor in MATCHING_METRICS:
            mean, std = _mean_std([factor * m.get(name, math.nan) for m in metrics])
            row[header], row[header.replace(" (%)", " std")] = mean, std
        rows.append(row)
    finite = [row for row in rows if is_finite(row["F1 (%)"])]
    best = max(finite, key=lambda row: row["F1 (%)"]) if finite else None
    for row in rows:
        if best is None or not is_finite(row["F1 (%)"]):
            row["F1 vs best"] = MISSING
        elif row is best:
            row["F1 vs best"] = "best"
        else:
            spread = max(best["F1 std"], row["F1 std"])
            gap = best["F1 (%)"] - row["F1 (%)"]
            significant = is_finite(spread) and gap > SIGNIFICANCE_STDS * spread
            row["F1 vs best"] = f"-{gap:.1f}: " + ("significant" if significant else "within noise")
    columns = [Column("run"), Column("metrics")]
    for header, _, _ in MATCHING_METRICS:
        columns += [Column(header, 1, "max"), Column(header.replace(" (%)", " std"), 1)]
    columns += [Column("seeds", 0), Column("F1 vs best")]
    caption = (
        "Mean and sample standard deviation over the seeds of each setting (jobs that differ only by "
        f"seed=); a setting's F1 differs significantly from the best only beyond {SIGNIFICANCE_STDS:g} "
        "times the larger of the two standard deviations. Values in percent; the best mean in bold."
    )
    return Table("seeds", "Over seeds: mean and standard deviation", caption, columns, rows)


def _evaluation_rows(jobs: list[Job]) -> list[tuple[str, dict[str, Any]]]:
    """(row label, method summary) over every evaluation job's methods."""
    evaluated = [job for job in jobs if job.evaluation is not None]
    rows = []
    for job in evaluated:
        for key, method in job.evaluation.summary["methods"].items():
            label = (method or {}).get("label") or key
            rows.append((f"{job.label}: {label}" if len(evaluated) > 1 else label, method or {}))
    return rows


def evaluation_caption(jobs: list[Job]) -> str:
    parts = []
    for job in jobs:
        if job.evaluation is None:
            continue
        summary = job.evaluation.summary
        where = " / ".join(str(summary.get(key, "?")) for key in ("dataset", "protocol", "split"))
        extra = ", robustness" if summary.get("robustness") else ""
        parts.append(f"{where} ({summary.get('num_pairs', '?')} pairs{extra})")
    return "; ".join(dict.fromkeys(parts))


def ground_truth_caption(jobs: list[Job]) -> str:
    """How the evaluations labelled keypoint matches: 'ground truth: mutual nearest keypoints within
    0.5 m' (runs from before the rule was recorded used the mutual rule)."""
    parts = []
    for job in jobs:
        if job.evaluation is None:
            continue
        truth = job.evaluation.summary.get("ground_truth") or {"rule": "mutual", "radius_m": 0.5}
        radius = truth.get("radius_m", 0.5)
        if truth.get("rule") == "mdgat":
            text = f"ground truth: rule mdgat (each keypoint's nearest within {radius:g} m, one-way)"
        else:
            text = f"ground truth: rule mutual (mutual nearest keypoints within {radius:g} m)"
        if truth.get("min_positive_share"):
            text += f", pairs with under {100 * truth['min_positive_share']:g} % matchable left out"
        parts.append(text)
    return "; ".join(dict.fromkeys(parts))


def _value(mapping: dict[str, Any] | None, key: str) -> float:
    value = (mapping or {}).get(key)
    return math.nan if value is None else float(value)


def matching_table(jobs: list[Job]) -> Table:
    rows = [
        {
            "method": label,
            **{header: _value(method["matching"], name) for header, name, _ in MATCHING_METRICS},
            "matchable (%)": _value(method["matching"], "matchable_share"),
        }
        for label, method in _evaluation_rows(jobs)
        if method.get("matching")
    ]
    columns = [Column("method")] + [Column(header, 1, "max") for header, _, _ in MATCHING_METRICS]
    columns.append(Column("matchable (%)", 1, optional=True))
    caption = (
        f"Matching, {evaluation_caption(jobs)}; {ground_truth_caption(jobs)}. Matchable: the share of "
        "keypoints with a ground-truth partner (at most this share can be matched correctly; recall is "
        "counted over those keypoints). The best per column in bold."
    )
    return Table("table1_matching", "Table 1: matching", caption, columns, rows)


def failure_table(jobs: list[Job]) -> Table:
    rows = [
        {
            "method": label,
            "failure rate (%)": _value(method, "failure_rate"),
            "inlier ratio (%)": _value(method, "inlier_ratio"),
            "FMR (%)": _value(method, "feature_match_recall"),
            "repeatability (%)": _value(method, "repeatability"),
            "mutual rep. (%)": _value(method, "repeatability_mutual"),
        }
        for label, method in _evaluation_rows(jobs)
    ]
    columns = [
        Column("method"),
        Column("failure rate (%)", 1, "min"),
        Column("inlier ratio (%)", 1, "max"),
        Column("FMR (%)", 1, "max"),
        Column("repeatability (%)", 1, "max"),
        Column("mutual rep. (%)", 1, "max"),
    ]
    caption = (
        f"Failure rate, inlier ratio, feature-match recall and keypoint repeatability (one-way and mutual, "
        f"0.5 m), {evaluation_caption(jobs)}; the best per column in bold."
    )
    return Table("table2_failure", "Table 2: failure", caption, columns, rows)


def registration_table(jobs: list[Job]) -> Table:
    rows = [
        {
            "method": label,
            "RTE (cm)": _value(method, "rte_cm_mean"),
            "RTE std (cm)": _value(method, "rte_cm_std"),
            "RRE (deg)": _value(method, "rre_deg_mean"),
            "RRE std (deg)": _value(method, "rre_deg_std"),
            "success (%)": _value(method, "success"),
        }
        for label, method in _evaluation_rows(jobs)
    ]
    columns = [
        Column("method"),
        Column("RTE (cm)", 2, "min"),
        Column("RTE std (cm)", 2),
        Column("RRE (deg)", 2, "min"),
        Column("RRE std (deg)", 2),
        Column("success (%)", 1, "max"),
    ]
    caption = (
        f"Registration, {evaluation_caption(jobs)}: RTE and RRE mean and standard deviation over the "
        "successful pairs; the best mean and success in bold."
    )
    return Table("table3_registration", "Table 3: registration", caption, columns, rows)


def build_tables(jobs: list[Job]) -> list[Table]:
    """Every table the jobs can fill, in the report's order."""
    tables = []
    if any(job.history is not None or job.final_metrics for job in jobs):
        trained = [job for job in jobs if job.history is not None or job.final_metrics]
        tables.append(training_table(trained))
        seeds = seeds_table(trained)
        if seeds is not None:
            tables.append(seeds)
    if any(job.evaluation is not None for job in jobs):
        matching = matching_table(jobs)
        if matching.rows:
            tables.append(matching)
        tables += [failure_table(jobs), registration_table(jobs)]
    return tables
