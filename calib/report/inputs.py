"""The parameter table and the summary, from what a record says was decided.

:func:`parameter_rows` and :func:`summary` turn a record's
:class:`~calib.record.Decision` into the table and the summary.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from calib import PLANT_KEYS, PLANT_UNITS
from calib.record import MEASURED, Decision
from calib.report.model import fmt, fmt_interval

if TYPE_CHECKING:
    from calib.report.sections.view import View

Z95 = 1.959963984540054  # two-sided 95 % point of the standard normal
GEOMETRY = ("r_theta", "r_alpha", "r_beta", "gamma")
#: the table's units: the file's (PLANT_UNITS), typeset
UNITS = {n: u.replace("^2", "²") for n, u in PLANT_UNITS.items()}
#: docs/model.md / the paper's Table 3: force (N), tip deflection total, end-float, link (m)
TABLE3 = ((10.0, 0.36e-3, 0.16e-3, 0.20e-3), (20.0, 0.74e-3, 0.32e-3, 0.42e-3))


def _status(n: str, rec: Decision) -> tuple[str, str | None]:
    if n in GEOMETRY:
        return "fixed", "geometry, not estimated"
    if n in MEASURED:
        if n in rec.identified:
            return "measured", None
        return "not measured", "no test log in this calibration"
    if n in rec.updated and n in rec.reasons:
        return "derived", rec.reasons[n]
    if n in rec.reasons:
        return "no", rec.reasons[n]
    if n in rec.identified:
        return "yes", None
    return "no record", "not in the file's calibration record"


def parameter_rows(inp: View) -> list[dict[str, Any]]:
    """The parameter table, one dict per plant key (raw numbers: the JSON)."""
    rec = inp.decision
    rows = []
    for n in PLANT_KEYS:
        v = float(getattr(inp.new.plant, n))
        sd = rec.std.get(n)
        prev = float(getattr(inp.previous.plant, n)) if inp.previous is not None else None
        change = None if prev is None else v - prev
        z = None if change is None or not sd else change / sd
        status, reason = _status(n, rec)
        rows.append(
            {
                "name": n,
                "unit": UNITS.get(n, ""),
                "value": v,
                "std": sd,
                "ci95": None if sd is None else [v - Z95 * sd, v + Z95 * sd],
                "previous": prev,
                "change": change,
                "change_in_std": z,
                "identified": status in ("yes", "measured"),
                "updated": n in rec.updated,
                "status": status,
                "reason": reason,
            }
        )
    return rows


def parameter_cells(row: dict[str, Any]) -> list[str]:
    """The formatted cells of one parameter row, in PARAMETER_COLUMNS order."""
    ci = row["ci95"]
    status = row["status"] + (f": {row['reason']}" if row["reason"] else "")
    return [
        row["name"],
        row["unit"],
        fmt(row["value"]),
        fmt(row["std"]),
        fmt_interval(*(ci if ci else (None, None))),
        fmt(row["previous"]),
        fmt(row["change_in_std"], 3),
        status,
    ]


# ---------------------------------------------------------------------- summary
def whiteness(res: dict) -> str:
    """One sentence: are the residuals white (their autocorrelation inside the 99 % band)?"""
    outside = res["acf_fraction_outside_band"]
    verdict = "white" if outside <= 0.05 else "not white"
    return (
        f"residuals {verdict}: {100 * outside:.0f} % of the autocorrelation lags (1 to "
        f"{len(res['residual_acf']) - 1}) fall outside the 99 % band ±{res['band_99']:.3f} "
        f"({res['samples']} samples)"
    )


def verdict(v: dict[str, Any] | None, source: str) -> dict[str, Any]:
    if v is None:
        return {"recorded": False, "text": "no closed-loop validation recorded"}
    passed = bool(v.get("passed"))
    crit = v.get("criterion_rad", 1.5e-3)
    text = (
        f"{'PASSED' if passed else 'FAILED'} ({source}): max tracking error "
        f"{fmt(v.get('max_tracking_error_rad'), 3)} rad with the new file, "
        f"{fmt(v.get('old_max_tracking_error_rad'), 3)} rad with the previous one "
        f"(criterion {fmt(crit, 3)} rad)"
    )
    g = v.get("data_gate") or {}
    if g:
        text += (
            f"; data gate {'PASSED' if g.get('passed') else 'FAILED'} on the held-out data: "
            f"weighted rms residual {fmt(g.get('weighted_rms'), 3)} "
            f"(previous file {fmt(g.get('old_weighted_rms'), 3)}), worst regime "
            f"{g.get('worst_regime', '-')}: bias {fmt(g.get('worst_bias_Nm'), 3)} N m "
            f"within bound {fmt(g.get('worst_bound_Nm'), 3)}"
        )
    return {
        "recorded": True,
        "passed": passed,
        "source": source,
        "text": text,
        "max_tracking_error_rad": v.get("max_tracking_error_rad"),
        "old_max_tracking_error_rad": v.get("old_max_tracking_error_rad"),
        "rms_tracking_error_rad": v.get("rms_tracking_error_rad"),
        "old_rms_tracking_error_rad": v.get("old_rms_tracking_error_rad"),
        "criterion_rad": crit,
        "data_gate": g or None,
        "draws": v.get("draws"),
        "inputs": v.get("inputs"),
        "violations": list(v.get("violations") or [])[:10],
    }


def summary(inp: View, rows: list[dict[str, Any]]) -> dict[str, Any]:
    rec = inp.decision
    by = {r["name"]: r for r in rows}
    changed = []
    for n in rec.updated:
        r = by.get(n)
        if r is None:
            continue
        pct = None
        if r["previous"] not in (None, 0.0):
            pct = 100.0 * r["change"] / abs(r["previous"])
        changed.append(
            {
                "name": n,
                "previous": r["previous"],
                "value": r["value"],
                "change_percent": pct,
                "change_in_std": r["change_in_std"],
            }
        )
    warnings: list[str] = []
    for n, why in rec.reasons.items():
        warnings.append(f"{n} not identified: {why}")
    for s in inp.rec.inputs.get("skipped") or []:
        warnings.append(f"log skipped: {s}")
    for kind, meas in (("backlash", inp.rec.backlash), ("static", inp.rec.static)):
        if isinstance(meas, dict):
            warnings += [f"{kind} test: {x}" for x in meas["result"].get("notes") or []]
            if meas.get("why_no_run"):
                warnings.append(meas["why_no_run"])
    if not (inp.new.calibration or rec.updated or rec.std):
        warnings.append("the parameter file has no calibration record")
    if inp.previous is None:
        warnings.append("no previous parameter file given: no previous values to compare")
    warnings += inp.warnings
    if rec.status in ("nothing_identified", "validation_failed", "forced") and rec.message:
        warnings.insert(0, rec.message)
    vd = verdict(rec.validation, rec.validation_source)
    if vd.get("recorded") and not vd["passed"]:
        warnings.insert(0, "closed-loop validation FAILED: " + "; ".join(vd["violations"][:3]))
    out = {
        "status": rec.status,
        "message": rec.message,
        "changed": changed,
        "verdict": vd,
        "warnings": warnings,
    }
    res = inp.rec.residuals
    if isinstance(res, dict):
        out["whiteness"] = {
            "text": whiteness(res),
            "acf_fraction_outside_band": res["acf_fraction_outside_band"],
            "band_99": res["band_99"],
        }
    return out
