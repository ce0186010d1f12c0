"""A report's tables written out: Markdown (the best value per column in bold), CSV (and plain rows of
dicts, as the evaluation's pairs.csv), and rich tables for the terminal."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from dfgat.files.atomic import atomic_output
from dfgat.report.tables import Column, Table, is_finite


def to_markdown(table: Table) -> str:
    def line(cells: list[str]) -> str:
        return "| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |"

    align = ["---" if column.digits is None else "---:" for column in table.columns]
    body = [line([f"**{text}**" if best else text for text, best in row]) for row in table.formatted()]
    return "\n".join(
        [
            f"## {table.title}",
            "",
            table.caption,
            "",
            line([c.header for c in table.columns]),
            line(align),
            *body,
        ]
    )


# Floats in CSV files keep 9 significant digits (nanometres on a 1 km error): far below any figure's
# meaning, and above the last-bit noise of Open3D's parallel ICP (1e-16 to 1e-11 relative), so the
# same run gives the same file.
CSV_SIGNIFICANT_DIGITS = 9


def _csv_cell(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else float(f"{value:.{CSV_SIGNIFICANT_DIGITS}g}")
    return value


def write_rows(path: Path, rows: list[dict[str, Any]], columns: list[str] | None = None) -> Path:
    """Dict rows -> a CSV file, NaN cells empty, floats to CSV_SIGNIFICANT_DIGITS; columns: the header
    (default: every key of the rows, in the order they first appear)."""
    if columns is None:
        columns = list(dict.fromkeys(key for row in rows for key in row))
    with atomic_output(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_cell(v) for k, v in row.items()})
    return Path(path)


def write_csv(table: Table, path: Path) -> Path:
    """The table's numbers at full precision (rounded to 4 decimals against float noise), empty
    where not applicable."""

    def value(row: dict[str, Any], column: Column) -> Any:
        cell = row.get(column.header)
        if column.digits is None:
            return cell
        return round(cell, 4) if is_finite(cell) else ""

    headers = [column.header for column in table.columns]
    rows = [{column.header: value(row, column) for column in table.columns} for row in table.rows]
    return write_rows(path, rows, headers)


def to_rich(table: Table):
    """A rich Table with the best cells in bold."""
    from rich.table import Table as RichTable
    from rich.text import Text

    rich_table = RichTable(title=table.title, caption=table.caption, caption_justify="left")
    for column in table.columns:
        if column.digits is None:
            rich_table.add_column(
                column.header, overflow="fold", min_width=24
            )  # labels wrap, never cut to "…"
        else:
            rich_table.add_column(column.header, justify="right")
    for row in table.formatted():
        rich_table.add_row(*(Text(text, style="bold" if best else "") for text, best in row))
    return rich_table
