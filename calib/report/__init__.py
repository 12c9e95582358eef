"""The parameter report: what a calibration changed, why, and how well it fits.

Library API (``calib report`` and ``calibrate/recalibrate --report`` are thin
layers over it):

- :func:`report_of_record` -> :class:`Report`: the report of a calibration record
  (calib/record.py), which holds everything the report draws: it computes nothing;
- :func:`report_of_history` (db, job_id): the report of a job, from its kept record;
- :func:`build_report` -> :class:`Report`: a parameter file, optionally with the
  file it replaces, motion logs, the history database and test logs (its record
  made first, by calib.evidence);
- :func:`write_report` (report, path, fmt): HTML (self-contained), Markdown (PNGs
  beside it) or JSON, chosen from the extension unless ``fmt`` is given;
- :func:`write_calibration_report` (result, path, db): the report of a
  calibration result (its ``record``, as calibrate / recalibrate made it).

What each section shows: docs/report.md.
"""

from calib.report.build import (
    build_report,
    report_of_calibration,
    report_of_history,
    report_of_record,
    write_calibration_report,
)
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
    "report_of_history",
    "report_of_record",
    "to_html",
    "to_json",
    "to_markdown",
    "write_calibration_report",
    "write_report",
]
