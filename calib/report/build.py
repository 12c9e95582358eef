"""Make a report: :func:`report_of_record` draws a calibration record, nothing else.

The record (calib/record.py) holds every number and series a section shows; it is
made where the calibration is (calib.evidence, called by ``calibrate`` and
``recalibrate``) and kept in the history database with the job, so a report
made later from the history is the same report. Entry points:

- :func:`report_of_record`: the report of a record (pure: the same record, the same
  report, but for the generation time);
- :func:`build_report`: a parameter file on its own (``calib report``), with,
  optionally, the file it replaces, motion logs, the history database and the
  test logs: its record is made from those first (nothing is re-estimated: the
  file's ``calibration`` section supplies the std, what was updated, the reasons
  and the recorded validation; the logs are evaluated under the file);
- :func:`report_of_calibration` / :func:`write_calibration_report`: what
  ``calib calibrate`` / ``recalibrate`` decided: its record, as the job made it.

Bad input raises :class:`~calib.report.model.ReportInputError` (one line, file
first). A section whose data is absent is kept as a one-line note; a section
that fails to draw is kept as a note too, and the failure is a warning.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

from calib import __version__
from calib.record import CalibrationRecord
from calib.report.inputs import parameter_rows, summary
from calib.report.model import TITLES, Report, ReportInputError, absent
from calib.report.sections import BUILDERS, View

if TYPE_CHECKING:
    from calib import ParameterFile


def report_of_record(record: CalibrationRecord, now: datetime | None = None) -> Report:
    """The report of ``record`` (see the module docstring)."""
    v = View(record)
    rows = parameter_rows(v)
    sections = []
    for sid, build in BUILDERS:
        try:
            sections.append(build(v))
        except ReportInputError:
            raise
        except Exception as exc:  # a report must not die on one plot: say so, in the open
            why = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            v.warnings.append(f"section {TITLES[sid]!r} could not be built ({why})")
            sections.append(absent(sid, f"This section could not be built ({why})."))
    summ = summary(v, rows)
    stamp = (now or datetime.now(UTC)).strftime("%Y-%m-%dT%H:%M:%SZ")
    name = Path(record.new_path).name if record.new_path else "candidate parameter file"
    return Report(f"Calibration report: {name}", stamp, __version__, dict(record.inputs), summ,
                  rows, sections)  # fmt: skip


def build_report(params: str | Path | ParameterFile, *args, now: datetime | None = None,
                 **kw) -> Report:  # fmt: skip
    """The report of the parameter file ``params`` (see the module docstring).

    The arguments are :func:`calib.evidence.record_from_files`': ``previous`` (the file
    it replaces), ``logs`` (files, rosbag2 folders, or folders searched recursively;
    bad ones skipped with a warning), ``db`` (the history database, read only),
    ``backlash``, ``static`` (test logs), ``mapping``, and by keyword ``runs`` (already
    loaded logs) and ``seed`` (of the closed-loop simulations).

    Raises:
        ReportInputError: a bad parameter file, mapping, database or test log, or
            logs of which none could be read.
    """
    from calib import record_from_files

    return report_of_record(record_from_files(params, *args, **kw), now)


def report_of_history(db: str | Path, job_id: int | None = None,
                      now: datetime | None = None) -> Report:  # fmt: skip
    """The report of job ``job_id`` (default: the latest with a record) from ``db`` alone."""
    from calib import record_from_history

    return report_of_record(record_from_history(db, job_id), now)


def report_of_calibration(result, db: str | Path | None = None, now: datetime | None = None,
                          **kw) -> Report:  # fmt: skip
    """The report of what calibrate / recalibrate decided: the record the job made
    (``result.record``); a result without one gets it made now (its logs read again)."""
    rec = getattr(result, "record", None)
    if rec is None:
        from calib import read_history, record_of_calibration

        hist = None if db is None else read_history(Path(db))
        rec = record_of_calibration(result, history=hist, **kw)
    return report_of_record(rec, now)


def write_calibration_report(result, path: str | Path, db: str | Path | None = None) -> Path:
    """Write the report of ``result`` to ``path`` (format from the extension; html by default)."""
    from calib.report.render import write_report

    return write_report(report_of_calibration(result, db), path)
