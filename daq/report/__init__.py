"""daq.report: the channel characterisation report (self-contained HTML with figures) and JSON."""

from daq.report.html import render_figures, render_html, write_report

__all__ = ["render_figures", "render_html", "write_report"]
