"""build_report: collect the jobs under a folder, build the tables and plots, write report.md, one
CSV per table and report.html."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dfgat.files.atomic import atomic_write_text
from dfgat.report.collect import collect
from dfgat.report.html import report_html
from dfgat.report.plots import build_plots
from dfgat.report.tables import build_tables, to_markdown, write_csv


def build_report(
    directory: str | Path, out: str | Path | None = None, title: str | None = None
) -> dict[str, Any]:
    """Write the report of the runs under `directory` into `out` (default `directory`/report).

    Returns {"out": folder, "paths": {"markdown", "html", <table name>: csv path}, "tables": {<table
    name>: Table (its .rows hold the numbers)}, "plots": [Plot], "layout": "run" | "multirun" | "runs",
    "jobs": [Job], "skipped": [reason per job folder left out]}.
    Raises FileNotFoundError for a missing folder and ReportError when it holds no readable run.
    """
    directory = Path(directory).expanduser()
    out = Path(out).expanduser() if out is not None else directory / "report"
    collection = collect(directory, exclude=out)
    title = title or f"DFGAT report: {directory.resolve().name}"
    tables = build_tables(collection.jobs)
    plots = build_plots(collection.jobs)

    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    markdown = [
        f"# {title}",
        "",
        f"Runs read from `{directory}` ({collection.layout}, {len(collection.jobs)} job(s)).",
        "",
    ]
    if collection.skipped:
        markdown += ["Left out:", "", *(f"- {line}" for line in collection.skipped), ""]
    markdown += [part for table in tables for part in (to_markdown(table), "")]
    paths["markdown"] = out / "report.md"
    # each file whole or not at all: a full disk leaves the earlier report's file, not a 0-byte one
    atomic_write_text(paths["markdown"], "\n".join(markdown))
    for table in tables:
        paths[table.name] = write_csv(table, out / f"{table.name}.csv")
    paths["html"] = out / "report.html"
    atomic_write_text(paths["html"], report_html(title, str(directory), tables, plots, collection.skipped))
    return {
        "out": out,
        "paths": paths,
        "tables": {table.name: table for table in tables},
        "plots": plots,
        "layout": collection.layout,
        "jobs": collection.jobs,
        "skipped": collection.skipped,
    }
