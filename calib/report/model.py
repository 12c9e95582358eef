"""What a report holds, independent of its format (HTML, Markdown, JSON).

A :class:`Report` is the summary, the parameter table and a fixed list of
:class:`Section` objects. A section whose data is absent keeps its place with a
one-line ``note`` and no figures or tables (it is never drawn empty). Numbers
are kept raw in ``numbers`` (the JSON) and formatted once, by :func:`fmt`, for
the HTML and Markdown tables, so the three formats carry the same figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from calib.record import RecordInputError
from calib.record import plain as jsonable

#: section ids and headings, in report order (Summary and Parameters come first)
SECTIONS: tuple[tuple[str, str], ...] = (
    ("summary", "Summary"),
    ("parameters", "Parameters"),
    ("model-fit", "Measured vs model"),
    ("residuals", "Residuals"),
    ("data-gate", "Data gate: residual per regime"),
    ("stribeck", "Stribeck friction"),
    ("ekf", "EKF parameter trajectories"),
    ("backlash", "Backlash"),
    ("static", "Static deflection"),
    ("validation", "Closed-loop validation"),
    ("history", "History"),
)
TITLES = dict(SECTIONS)

#: parameter table: JSON key -> column heading
PARAMETER_COLUMNS: tuple[tuple[str, str], ...] = (
    ("name", "parameter"),
    ("unit", "unit"),
    ("value", "value"),
    ("std", "std"),
    ("ci95", "95 % interval"),
    ("previous", "previous"),
    ("change_in_std", "change (in std)"),
    ("status", "identified"),
)


#: input a report cannot be made from. One line: ``<file>: <problem>`` (calib.record's)
ReportInputError = RecordInputError


def fmt(x: Any, digits: int = 5) -> str:
    """A number as the HTML and Markdown show it: ``digits`` significant figures, '-' for none."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int | np.integer):
        return str(int(x))
    if isinstance(x, float | np.floating):
        if not math.isfinite(float(x)):
            return "-"
        return f"{float(x):.{digits}g}"
    return str(x)


def fmt_interval(lo: float | None, hi: float | None) -> str:
    """The 95 % interval cell: ``[lo, hi]`` or '-'."""
    if lo is None or hi is None:
        return "-"
    return f"[{fmt(lo)}, {fmt(hi)}]"


@dataclass
class Figure:
    """One plot: ``name`` is the PNG's file stem (Markdown), ``png`` its bytes."""

    name: str
    caption: str
    png: bytes


@dataclass
class Table:
    """A small table of already formatted cells."""

    columns: list[str]
    rows: list[list[str]]
    caption: str = ""


@dataclass
class Section:
    """One section of the report; ``note`` set means its data is absent."""

    id: str
    title: str
    note: str | None = None
    text: list[str] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    numbers: dict[str, Any] = field(default_factory=dict)

    @property
    def present(self) -> bool:
        return self.note is None

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "title": self.title,
            "present": self.present,
            "note": self.note,
            "text": list(self.text),
            "figures": [{"name": f.name, "caption": f.caption} for f in self.figures],
            "numbers": jsonable(self.numbers),
        }


def absent(sid: str, note: str) -> Section:
    """A section left out, with its one-line note."""
    return Section(sid, TITLES[sid], note=" ".join(note.split()))


@dataclass
class Report:
    """The whole report (see module docstring); ``as_dict`` is the JSON format."""

    title: str
    created: str
    tool_version: str
    inputs: dict[str, Any]
    summary: dict[str, Any]
    parameters: list[dict[str, Any]]
    sections: list[Section]

    def section(self, sid: str) -> Section:
        return next(s for s in self.sections if s.id == sid)

    @property
    def figures(self) -> list[Figure]:
        return [f for s in self.sections for f in s.figures]

    def as_dict(self) -> dict[str, Any]:
        return jsonable(
            {
                "report_version": 1,
                "title": self.title,
                "created": self.created,
                "tool_version": self.tool_version,
                "inputs": self.inputs,
                "summary": self.summary,
                "parameters": self.parameters,
                "sections": [s.as_dict() for s in self.sections],
            }
        )
