"""The drift EKF's parameter trajectories, one style per log."""

from __future__ import annotations

from calib.report import plots
from calib.report.model import TITLES, Figure, Section, Table, fmt
from calib.report.sections.view import View


def ekf_section(v: View) -> Section:
    e = v.data("ekf", "ekf", "No EKF trajectories: no dual-worm motion log given (--logs).")
    if isinstance(e, Section):
        return e
    traj, source = e["trajectories"], e["source"]
    s = Section("ekf", TITLES["ekf"])
    s.numbers = {
        "source": source,
        "trajectories": {
            n: {
                "t": d["t"],
                "value": d["value"],
                "std": d.get("std"),
                "identified": d["identified"],
                "final": d["value"][-1],
            }
            for n, d in traj.items()
        },
    }
    s.tables.append(
        Table(
            ["parameter", "EKF final", "new file", "previous file", "offered as estimate"],
            [
                [n, fmt(d["value"][-1]), fmt(d["new"]), fmt(d["previous"]), fmt(d["identified"])]
                for n, d in traj.items()
            ],
        )
    )
    cap = (
        f"Parameters tracked through the logs by the drift EKF ({source}), ±1 std; one line "
        "style per log (legend); dotted: the new file, dashed: the previous one. A trend "
        "within a log is drift (temperature, wear); the damping states absorb model error "
        "and are not offered as estimates."
    )
    s.figures.append(Figure("ekf", cap, plots.ekf(traj, e.get("log_names") or [])))
    return s
