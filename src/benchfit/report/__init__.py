"""The campaign report: figures (report.figures) and the HTML/Markdown views (report.build)."""

from benchfit.report.build import build_report

__all__ = ["build_report"]
