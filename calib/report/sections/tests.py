"""The test logs: backlash (hysteresis loop) and static deflection (against Table 3)."""

from __future__ import annotations

from calib.report import plots
from calib.report.inputs import TABLE3
from calib.report.model import TITLES, Figure, Section, Table, fmt
from calib.report.sections.view import View, arr


def backlash_section(v: View) -> Section:
    meas = v.data(
        "backlash", "backlash", "No backlash test log given (--backlash): lost motion not shown."
    )
    if isinstance(meas, Section):
        return meas
    res = meas["result"]
    s = Section("backlash", TITLES["backlash"])
    s.numbers = {k: x for k, x in res.items() if k != "per_target"}
    s.numbers["log"] = meas["log"]
    rows = [
        [
            w,
            fmt(d.get("backlash")),
            fmt(d.get("backlash_std"), 2),
            str(d.get("drive")),
            str(d.get("n_reversals")),
            fmt(d.get("reversal_value")),
            fmt(d.get("repeatability")),
        ]
        for w, d in (res.get("per_worm") or {}).items()
    ]
    rows.append(
        [
            "joint",
            fmt(res.get("backlash")),
            fmt(res.get("backlash_std"), 2),
            "",
            "",
            fmt(res.get("reversal_value")),
            fmt(res.get("repeatability")),
        ]
    )
    s.tables.append(
        Table(
            [
                "worm",
                "b (rad)",
                "std",
                "drive",
                "reversals",
                "ISO reversal value (rad)",
                "repeatability (rad)",
            ],
            rows,
            f"Lost motion at the link from {meas['log']} ({res.get('rig')})",
        )
    )
    s.text += [str(x) for x in res.get("notes") or []]
    if "plot" not in meas:
        s.text.append(meas["why_no_run"] + "; no plot.")
        return s
    loops = {
        w: {k: arr(x) if isinstance(x, list) else x for k, x in d.items()}
        for w, d in meas["plot"].items()
    }
    if not loops:
        s.text.append("The log has no worm encoder channel to draw the loop from.")
        return s
    cap = (
        f"Hysteresis loop of the test log: link angle θ against the worm angle over the "
        f"reduction ratio, and the lost motion θ − φ/N with the fitted flanks "
        f"(b = {fmt(res.get('backlash'), 3)} ± {fmt(res.get('backlash_std'), 2)} rad)."
    )
    s.figures.append(Figure("backlash", cap, plots.backlash(loops)))
    return s


def _static_tables(res: dict) -> list[Table]:
    t3 = {row[0]: row for row in TABLE3}
    rows = []
    for row in res.get("table") or []:
        ref = t3.get(float(row["force_N"]))
        rows.append(
            [
                fmt(row["force_N"], 3),
                fmt(row["total_mm"], 3),
                fmt(row["end_float_mm"], 3),
                fmt(row["link_mm"], 3),
            ]
            + (
                [fmt(1e3 * ref[1], 3), fmt(1e3 * ref[2], 3), fmt(1e3 * ref[3], 3)]
                if ref
                else ["-", "-", "-"]
            )
        )
    quantities = (
        ("end_float_compliance (rad/(N m))", "end_float_compliance"),
        ("link_compliance (m/N)", "link_compliance"),
        ("end-float play (m, axial)", "end_float_play"),
        ("link/shaft hysteresis (m at the tip)", "link_hysteresis"),
    )
    return [
        Table(
            [
                "force (N)",
                "total (mm)",
                "end-float (mm)",
                "link/shaft (mm)",
                "Table 3 total",
                "Table 3 end-float",
                "Table 3 link/shaft",
            ],
            rows,
            f"Tip deflection at L = {fmt(res.get('lever_m'), 3)} m, measured "
            "against the paper's Table 3 (L = 0.4 m)",
        ),
        Table(
            ["quantity", "value", "std"],
            [[label, fmt(res.get(k)), fmt(res.get(f"{k}_std"), 2)] for label, k in quantities],
        ),
    ]


def static_section(v: View) -> Section:
    meas = v.data(
        "static",
        "static",
        "No static deflection test log given (--static): end-float and flexibility not shown.",
    )
    if isinstance(meas, Section):
        return meas
    res = meas["result"]
    s = Section("static", TITLES["static"])
    s.numbers = dict(res)
    s.numbers["log"] = meas["log"]
    s.numbers["table3"] = [
        {"force_N": f, "total_mm": 1e3 * t, "end_float_mm": 1e3 * e, "link_mm": 1e3 * k}
        for f, t, e, k in TABLE3
    ]
    s.tables += _static_tables(res)
    s.text += [str(x) for x in res.get("notes") or []]
    if "plot" not in meas:
        s.text.append(meas["why_no_run"] + "; no plot.")
        return s
    p = meas["plot"]
    if p is None:
        s.text.append("The log lacks the channels to draw the deflection; no plot.")
        return s
    shares = {k: arr(y) for k, y in p["shares"].items()}
    cap = (
        f"Tool-tip deflection against the tip force (end-float share L Δθ from "
        f"{p['source']}, link/shaft share the rest), the fitted compliances, and the paper's "
        f"Table 3 (diamonds): 10 N → 0.16 + 0.20 mm, 20 N → 0.32 + 0.42 mm."
    )
    png = plots.static(arr(p["f"]), shares, p["slopes"], TABLE3)
    s.figures.append(Figure("static", cap, png))
    return s
