"""Closed-loop validation: the recorded verdict and the eq (21) simulation of each file."""

from __future__ import annotations

from calib import PAPER_ERROR
from calib.report import plots
from calib.report.inputs import verdict
from calib.report.model import TITLES, Figure, Section, Table, fmt
from calib.report.sections.view import View, arr


def _recorded_table(v: dict) -> Table | None:
    per = v.get("per_input") or {}
    if not per:
        return None
    rows = []
    for name, d in per.items():
        nw, od = d.get("new", {}), d.get("old", {})
        rows.append(
            [
                name,
                fmt(nw.get("max_tracking_error_rad"), 3),
                fmt(od.get("max_tracking_error_rad"), 3),
                fmt(nw.get("rms_tracking_error_rad"), 3),
                fmt(od.get("rms_tracking_error_rad"), 3),
                fmt(nw.get("max_motor_torque_Nm"), 3),
                f"{fmt(nw.get('failed_draws'))} / {fmt(od.get('failed_draws'))}",
            ]
        )
    return Table(
        [
            "input",
            "max error new (rad)",
            "max error old (rad)",
            "rms new (rad)",
            "rms old (rad)",
            "max torque new (N m)",
            "failed draws new / old",
        ],
        rows,
        f"Recorded validation over {v.get('draws')} plant draws",
    )


def _forces_caption(sims: dict) -> str:
    figures = []
    for k, d in sims.items():
        lo = [x for x in (d.get("min_F_Na"), d.get("min_F_Nb")) if x is not None]
        figures.append(
            f"{'new' if k == 'new' else 'previous'} file, lowest {fmt(min(lo), 3)} N overall, "
            f"{fmt(d.get('min_F_N_fast'), 3)} N above {fmt(d.get('fast_speed_rad_s'), 2)} "
            f"rad/s, flank lost on {100 * (d.get('slow_lost_fraction') or 0.0):.1f} % of the "
            "slow moving periods"
        )
    return (
        " Contact forces are eqs (1)/(3) solved for F_N (docs/model.md). A negative one means "
        "that flank is unloaded: it lifts off and the backlash opens (case II or IV). The "
        "validation requires both leading flanks loaded above "
        f"{fmt(next(iter(sims.values())).get('fast_speed_rad_s'), 2)} rad/s (white "
        "background) and on 95 % of the slower moving periods (docs/validation.md, "
        "'backlash closed'). "
        + (
            "The negative values of this run lie in the grey stretches: "
            if all((d.get("min_F_N_fast") or 0.0) > 0.0 for d in sims.values())
            else "Negative values in the white stretches are lift-offs (see the violations); "
            "in the grey stretches they are expected: "
        )
        + "at rest, where the joint is statically indeterminate and the formulas (which need "
        "the sliding direction) give no contact force, and while starting from rest or "
        "reversing, where the follower lags a few periods behind (docs/simulator.md). "
        "Here: " + "; ".join(figures) + "."
    )


def validation_section(v: View) -> Section:
    s = Section("validation", TITLES["validation"])
    d = v.decision
    rv = d.validation
    s.numbers["recorded"] = verdict(rv, d.validation_source)
    if rv is None:
        s.text.append(
            "No closed-loop validation is recorded for this file; the simulations "
            "below are the report's own."
        )
    else:
        s.text.append(s.numbers["recorded"]["text"] + ".")
        t = _recorded_table(rv)
        if t is not None:
            s.tables.append(t)
        if rv.get("violations"):
            s.text.append("Violations: " + "; ".join(map(str, rv["violations"][:5])))
    cl = v.rec.closed_loop
    if not isinstance(cl, dict):
        if isinstance(cl, str):
            s.text.append(cl)
        return s
    sims = {
        k: {q: arr(x) if isinstance(x, list) and q != "violations" else x for q, x in sim.items()}
        for k, sim in cl["sims"].items()
    }
    names = {"new": "new file", "old": "previous file"}
    s.numbers["eq21"] = {
        k: {q: x for q, x in sim.items() if not isinstance(x, list)}
        for k, sim in cl["sims"].items()
    }
    s.tables.append(
        Table(
            [
                "controller",
                "max |θ_d − θ| (rad)",
                "rms (rad)",
                "max motor torque (N m)",
                "min F_Nα moving (N)",
                "min F_Nβ moving (N)",
                "violations",
            ],
            [
                [
                    names[k],
                    fmt(x["max_error"], 3),
                    fmt(x["rms_error"], 3),
                    fmt(x["max_motor_torque"], 3),
                    fmt(x["min_F_Na_moving"], 3),
                    fmt(x["min_F_Nb_moving"], 3),
                    "; ".join(x["violations"]) or "none",
                ]
                for k, x in sims.items()
            ],
            "Eq (21) then release, simulated on the new plant (draw 0 of the validation)",
        )
    )
    crit = float(rv.get("criterion_rad", PAPER_ERROR)) if rv else PAPER_ERROR
    cap = (
        "One closed-loop simulation per file on the plant of the new file (with its "
        "backlash and end-float, the rig's sensors): eq (21) for two periods, then the user "
        "lets go for 3 s. Tracking error θ_d − θ, motor torques and contact forces; "
        "solid: new file, dashed: previous file." + _forces_caption(sims)
    )
    s.figures.append(Figure("closed-loop", cap, plots.closed_loop(sims, crit)))
    return s
