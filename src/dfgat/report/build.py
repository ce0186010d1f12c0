"""build_report: collect the jobs under a folder, build the tables and plots, write report.md, one
CSV per table and report.html."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dfgat.files.atomic import atomic_write_text, folder_written_whole
from dfgat.report.collect import collect
from dfgat.report.formats import to_markdown, write_csv
from dfgat.report.html import report_html
from dfgat.report.plots import build_plots
from dfgat.report.tables import build_tables


def build_report(
    directory: str | Path,
    out: str | Path | None = None,
    title: str | None = None,
    notes: list[str] | None = None,
) -> dict[str, Any]:
    """Write the report of the runs under `directory` into `out` (default `directory`/report), with
    `notes` (lines such as a fine-tune's choice of networks) under the title.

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

    paths: dict[str, Path] = {}
    markdown = [
        f"# {title}",
        "",
        f"Runs read from `{directory}` ({collection.layout}, {len(collection.jobs)} job(s)).",
        "",
        *(part for note in notes or [] for part in (note, "")),
    ]
    if collection.skipped:
        markdown += ["Left out:", "", *(f"- {line}" for line in collection.skipped), ""]
    markdown += [part for table in tables for part in (to_markdown(table), "")]
    # the report's files appear together: a full disk or a kill leaves the earlier report whole
    with folder_written_whole(out) as folder:
        atomic_write_text(folder / "report.md", "\n".join(markdown))
        paths["markdown"] = out / "report.md"
        for table in tables:
            written = write_csv(table, folder / f"{table.name}.csv")
            paths[table.name] = out / written.name
        atomic_write_text(
            folder / "report.html",
            report_html(title, str(directory), tables, plots, collection.skipped, notes),
        )
        paths["html"] = out / "report.html"
    return {
        "out": out,
        "paths": paths,
        "tables": {table.name: table for table in tables},
        "plots": plots,
        "layout": collection.layout,
        "jobs": collection.jobs,
        "skipped": collection.skipped,
    }
