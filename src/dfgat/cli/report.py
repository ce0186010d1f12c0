"""dfgat-report: the tables and plots of a run, a multirun or a folder of runs."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

DESCRIPTION = """\
Read the run folders that dfgat-train, dfgat-train-backbone and dfgat-eval write and report them.

DIR is one run (logs/<task>/runs/<time>), a multirun (logs/<task>/multirun/<time>, with numbered
job folders) or any folder holding such runs (logs/train/runs, logs/). Jobs are labelled by the
overrides that differ between them (e.g. model/loss=gap).

Written into OUT (default DIR/report):
  report.md                 every table (Markdown, best value per column in bold)
  training.csv              P, A, R, F1 (%) per job: test metrics, else the best validation epoch's
  table1_matching.csv       from summary.json: matching P, A, R, F1 per method
  table2_failure.csv        failure rate, inlier ratio, feature-match recall per method
  table3_registration.csv   RTE (cm), RRE (deg) with standard deviations, success per method
  report.html               the tables and the plots (training curves, RRE / RTE CDFs, metrics
                            against the match threshold), self-contained
"""


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="dfgat-report", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("directory", metavar="DIR", help="a run, a multirun, or a folder holding runs")
    parser.add_argument("--out", metavar="OUT", help="where to write the report (default: DIR/report)")
    parser.add_argument("--title", metavar="TITLE", help="the report's heading (default: from DIR's name)")
    parser.add_argument("--force", action="store_true", help="replace a report already in OUT")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    from rich.console import Console

    from dfgat.cli.common import one_line
    from dfgat.report import ReportError, build_report
    from dfgat.report.formats import to_rich

    args = parse_args(argv)
    # piped or captured output has no terminal width: rich's 80 columns would cut the run labels
    console = Console() if sys.stdout.isatty() else Console(width=200)
    if not logging.getLogger().handlers:
        # the skipped-job warnings of dfgat.report.collect, on stderr
        logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s")
    out = Path(args.out) if args.out else Path(args.directory) / "report"
    if (out / "report.md").exists() and not args.force:
        print(
            f"dfgat-report: error: {out} holds a report already; pass --force to replace it", file=sys.stderr
        )
        return 2
    try:
        result = build_report(args.directory, out=args.out, title=args.title)
    except (OSError, ReportError) as error:
        print(f"dfgat-report: error: {one_line(error)}", file=sys.stderr)
        return 2
    for table in result["tables"].values():
        console.print(to_rich(table))
    console.print(f"{len(result['jobs'])} job(s) ({result['layout']}); written:")
    for path in result["paths"].values():
        console.print(f"  {path}", highlight=False, soft_wrap=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
