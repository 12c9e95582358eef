"""Each parameter's history over the jobs of the database, as the record keeps it."""

from __future__ import annotations

from typing import Any

from calib import ESTIMATED
from calib.report import plots
from calib.report.model import TITLES, Figure, Section, Table, absent
from calib.report.sections.view import View


def _short(text: str, n: int = 140) -> str:
    return text if len(text) <= n else text[: n - 1] + "…"


def history_section(v: View) -> Section:
    h = v.data("history", "history", "No history database given (--db): no trend over past jobs.")
    if isinstance(h, Section):
        return h
    db, jobs, est = h["db"], h["jobs"], h["estimates"]
    if not est:
        return absent(
            "history", f"The history database {db} has no estimates yet ({len(jobs)} job(s))."
        )
    updated = sorted(j["id"] for j in jobs if j["decision"] == "updated")
    series: dict[str, dict[str, Any]] = {}
    for n in ESTIMATED:
        rows = [e for e in est if e["param"] == n]
        if not any(e["identified"] for e in rows):
            continue
        series[n] = {
            "job": [e["job_id"] for e in rows],
            "value": [e["value"] for e in rows],
            "std": [e["std"] for e in rows],
            "identified": [bool(e["identified"]) for e in rows],
            "current": [e["current"] for e in rows],
            "updated_jobs": updated,
        }
    never = [n for n in ESTIMATED if n not in series]
    s = Section("history", TITLES["history"])
    s.numbers = {"db": db, "jobs": jobs, "series": series, "never_identified": never}
    s.tables.append(
        Table(
            ["job", "started (UTC)", "decision", "reason"],
            [
                [
                    str(j["id"]),
                    str(j["started_utc"]),
                    str(j["decision"]),
                    _short(str(j["reason"] or "")),
                ]
                for j in jobs
            ],
            f"Jobs in {db}",
        )
    )
    if never:
        s.text.append("Never identified in these jobs: " + ", ".join(never) + ".")
    if not series:
        s.text.append("No parameter was identified in any job: no trend to draw.")
        return s
    cap = (
        "Batch estimate of each parameter per job (±1 std; hollow: not identified), the "
        "value in use when the job ran (dashed), and the jobs that updated the file "
        f"(shaded: {', '.join(map(str, updated)) or 'none'})."
    )
    s.figures.append(Figure("history", cap, plots.history(series)))
    return s
