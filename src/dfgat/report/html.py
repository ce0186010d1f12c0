"""One self-contained HTML page: the tables and the plots embedded as base64 PNG, with inline CSS
only, so the file can be mailed or archived without the run folders (no links, no scripts)."""

from __future__ import annotations

import base64
from html import escape

from dfgat.report.plots import Plot
from dfgat.report.tables import Table

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 75em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }
th, td { border-bottom: 1px solid #ccc; padding: 0.25em 0.7em; }
th { border-bottom: 2px solid #444; }
td.number { text-align: right; font-variant-numeric: tabular-nums; }
caption { caption-side: top; text-align: left; color: #555; padding-bottom: 0.4em; }
figure { display: inline-block; margin: 0.5em 1em 1.5em 0; vertical-align: top; max-width: 100%; }
figure img { max-width: 100%; }
figcaption { color: #555; font-size: 0.85em; max-width: 40em; }
.skipped { color: #a40; }
"""


def table_html(table: Table) -> str:
    header = "".join(f"<th>{escape(column.header)}</th>" for column in table.columns)
    body = []
    for row in table.formatted():
        cells = []
        for column, (text, best) in zip(table.columns, row):
            shown = f"<b>{escape(text)}</b>" if best else escape(text)
            kind = "" if column.digits is None else ' class="number"'
            cells.append(f"<td{kind}>{shown}</td>")
        body.append(f"<tr>{''.join(cells)}</tr>")
    return (
        f"<h2>{escape(table.title)}</h2>\n<table>\n<caption>{escape(table.caption)}</caption>\n"
        f"<thead><tr>{header}</tr></thead>\n<tbody>\n" + "\n".join(body) + "\n</tbody>\n</table>"
    )


def figure_html(plot: Plot) -> str:
    data = base64.b64encode(plot.png).decode("ascii")
    return (
        f'<figure>\n<img src="data:image/png;base64,{data}" alt="{escape(plot.alt)}">\n'
        f"<figcaption><b>{escape(plot.title)}.</b> {escape(plot.caption)}</figcaption>\n</figure>"
    )


def report_html(
    title: str,
    source: str,
    tables: list[Table],
    plots: list[Plot],
    skipped: list[str],
    notes: list[str] | None = None,
) -> str:
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        f"<title>{escape(title)}</title>",
        f"<style>{_STYLE}</style>",
        "</head>",
        "<body>",
        f"<h1>{escape(title)}</h1>",
        f"<p>Runs read from <code>{escape(source)}</code>.</p>",
        *(f'<p class="note">{escape(note)}</p>' for note in notes or []),
    ]
    if skipped:
        items = "".join(f"<li>{escape(line)}</li>" for line in skipped)
        parts.append(
            f'<details class="skipped"><summary>{len(skipped)} job folder(s) left out</summary><ul>{items}</ul></details>'
        )
    parts += [table_html(table) for table in tables]
    if plots:
        parts.append("<h2>Plots</h2>")
        parts += [figure_html(plot) for plot in plots]
    parts += ["</body>", "</html>", ""]
    return "\n".join(parts)
