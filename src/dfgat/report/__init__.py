"""The results report: the paper's tables (Markdown, CSV) and an HTML page with plots, from the run
folders the entry points write."""

from dfgat.report.build import build_report
from dfgat.report.collect import ReportError

__all__ = ["ReportError", "build_report"]
