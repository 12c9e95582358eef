"""The fleet page: ``index.html`` with one row per joint, linking to each joint's report.

Self-contained like the reports (inline CSS, no script, no address); the only links
are relative ones to the joints' report files beside it.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Protocol

from calib.atomic import atomic_write_text
from calib.report.render import CSS


class JointOutcome(Protocol):
    """What the page shows of a joint's job (the fleet job's JointOutcome has it)."""

    id: str
    decision: str
    exit_code: int
    max_change_std: float | None
    updated: Sequence[str]
    wall_s: float
    report: str | None
    reason: str
    attention: bool


#: decisions that need someone's attention, marked in red (exit code != 0)
_OK = {"nothing_to_do", "no_change", "updated"}


def _row(j: JointOutcome) -> str:
    ok = not j.attention and j.decision in _OK
    change = "" if j.max_change_std is None else f"{j.max_change_std:.1f}"
    link = (f'<a href="{html.escape(j.report)}">report</a>' if j.report
            else '<span class="muted">none</span>')  # fmt: skip
    cells = [
        html.escape(j.id),
        f'<span class="{"ok" if ok else "bad"}">{html.escape(j.decision)}</span>',
        str(j.exit_code),
        change,
        html.escape(", ".join(j.updated)),
        f"{j.wall_s:.1f}",
        link,
        html.escape(j.reason),
    ]
    return "<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>"


def fleet_index_html(joints: Sequence[JointOutcome], wall_s: float, workers: int,
                     now: datetime | None = None) -> str:  # fmt: skip
    """The fleet page's HTML."""
    stamp = (now or datetime.now(UTC)).strftime("%Y-%m-%d %H:%M UTC")
    attention = sum(j.attention for j in joints)
    head = ["joint", "decision", "exit code", "largest change (std)", "updated", "wall (s)",
            "report", "reason"]  # fmt: skip
    rows = "\n".join(_row(j) for j in joints)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Fleet recalibration</title>
<style>{CSS}
.ok {{ color: var(--ok); font-weight: bold; }} .bad {{ color: var(--bad); font-weight: bold; }}
.muted {{ color: var(--muted); }}</style></head>
<body><header><h1>Fleet recalibration</h1>
<p class="meta">{stamp} &middot; {len(joints)} joints, {attention} need attention &middot;
{workers} workers, {wall_s:.0f} s</p></header>
<table><caption>One recalibration job per joint; the largest change is that of an
identified parameter from the file's value, in its std.</caption>
<thead><tr>{"".join(f"<th>{h}</th>" for h in head)}</tr></thead>
<tbody>
{rows}
</tbody></table></body></html>
"""


def write_fleet_index(joints: Sequence[JointOutcome], folder: str | Path, wall_s: float,
                      workers: int) -> Path:  # fmt: skip
    """Write ``folder/index.html`` atomically; returns its path."""
    path = Path(folder) / "index.html"
    atomic_write_text(path, fleet_index_html(joints, wall_s, workers))
    return path
