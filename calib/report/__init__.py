"""The parameter report: what a calibration changed, why, and how well it fits.

Library API (``calib report`` and ``calibrate/recalibrate --report`` are thin
layers over it):

- :func:`build_report` -> :class:`Report`: a parameter file, optionally with the
  file it replaces, motion logs, the history database and test logs;
- :func:`write_report` (report, path, fmt): HTML (self-contained), Markdown (PNGs
  beside it) or JSON, chosen from the extension unless ``fmt`` is given;
- :func:`write_calibration_report` (result, path, db): the report of a
  :class:`~calib.jobs.calibrate.CalibrationResult`.

What each section shows: docs/report.md.
"""

from calib.report.build import build_report, report_of_calibration, write_calibration_report
from calib.report.model import SECTIONS, Report, ReportInputError, Section, fmt
from calib.report.render import format_of, to_html, to_json, to_markdown, write_report

__all__ = [
    "SECTIONS",
    "Report",
    "ReportInputError",
    "Section",
    "build_report",
    "fmt",
    "format_of",
    "report_of_calibration",
    "to_html",
    "to_json",
    "to_markdown",
    "write_calibration_report",
    "write_report",
]
