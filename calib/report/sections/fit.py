"""Measured vs model (eq 7's torque fit, the closed-loop replay) and the residuals."""

from __future__ import annotations

from types import SimpleNamespace

from calib.report import plots
from calib.report.inputs import whiteness
from calib.report.model import TITLES, Figure, Section, absent, fmt
from calib.report.sections.view import View, arr


def _arrays(d: dict) -> SimpleNamespace:
    return SimpleNamespace(**{k: arr(v) if isinstance(v, list) else v for k, v in d.items()})


def model_fit_section(v: View) -> Section:
    tq, rp = v.rec.torque, v.rec.replay
    if tq is None:
        return absent("model-fit", "No motion log given (--logs): measured vs model not drawn.")
    s = Section("model-fit", TITLES["model-fit"])
    if isinstance(tq, str):
        s.text.append(f"Torque: {tq}.")
    else:
        fit, old_fit = tq["fit_percent"], tq["old_fit_percent"]
        cap = (
            f"Link torque, measured (eq 7's right-hand side from the logged torques) against "
            f"the model J_T θ̈ + C_T θ̇ of the new file, on {tq['samples']} case-I samples: "
            f"fit {fit:.1f} %"
        )
        if old_fit is not None:
            cap += (
                f"; the previous file's model on the same samples (red crosses, in the 1:1 "
                f"panel too) fits {old_fit:.1f} %. Eq (7)'s right-hand side holds each "
                "file's friction: the fit % and the 1:1 panel compare each model with its own"
            )
        old = None if tq["old_model"] is None else arr(tq["old_model"])
        old_rhs = None if tq.get("old_measured") is None else arr(tq["old_measured"])
        png = plots.torque_fit(
            arr(tq["x"]),
            arr(tq["measured"]),
            arr(tq["model"]),
            tq["xlabel"],
            fit,
            old_fit,
            old,
            old_rhs,
        )
        s.figures.append(Figure("torque-fit", cap + ".", png))
        s.numbers["torque"] = {
            "fit_percent": fit,
            "old_fit_percent": old_fit,
            "samples": tq["samples"],
        }
    rows = [] if not isinstance(rp, dict) else rp["rows"]
    rows = [(_arrays(r["new"]), None if r["old"] is None else _arrays(r["old"])) for r in rows]
    if rows:
        cap = (
            "Closed-loop replay (an illustration, not part of the verdict): each file's plant "
            "under this project's model of the controller, driven by the logged user torque, "
            "against the log (first segment, up to 30 s). A rig's controller differs from the "
            "model in its details, so the difference tests the controller model as much as "
            "the plant (docs/validation.md). "
            + "; ".join(
                f"{n.log}: rms θ {n.theta_rms:.2e} rad, leader torque {n.tau_rms:.3f} N m"
                + (f" (previous file {o.theta_rms:.2e} rad, {o.tau_rms:.3f} N m)" if o else "")
                for n, o in rows
            )
        )
        s.figures.append(Figure("replay", cap, plots.replay(rows)))
        s.numbers["replay"] = [
            {
                "log": n.log,
                "theta_rms_rad": n.theta_rms,
                "tau_rms_Nm": n.tau_rms,
                **({"old_theta_rms_rad": o.theta_rms, "old_tau_rms_Nm": o.tau_rms} if o else {}),
            }
            for n, o in rows
        ]
    elif isinstance(rp, str):
        s.text.append(f"Replay: {rp}")
    else:
        s.text.append("Replay: no log with a user's torque and both worms, nothing replayed.")
    if isinstance(rp, dict) and rp["logs"] > rp["max_logs"]:
        s.text.append(f"Replay drawn for the first {rp['max_logs']} logs.")
    if not s.figures:  # neither torque nor position could be drawn
        return absent("model-fit", " ".join(s.text))
    return s


def residual_section(v: View) -> Section:
    res = v.rec.residuals
    if isinstance(res, str):
        return absent("residuals", f"No residuals: {res}.")
    res = v.data("residuals", "residuals", "No motion log given (--logs): no residuals.")
    if isinstance(res, Section):
        return res
    acf = arr(res["residual_acf"])
    ccf = {k: arr(x) for k, x in res["input_ccf"].items()}
    band = res["band_99"]
    s = Section("residuals", TITLES["residuals"])
    s.numbers = {
        k: res[k]
        for k in (
            "samples",
            "band_99",
            "residual_acf",
            "input_ccf",
            "acf_fraction_outside_band",
            "residual_rms_Nm",
        )
    }
    s.numbers["whiteness"] = whiteness(res)
    est = v.decision.estimator_fit
    if est is not None:
        s.numbers["estimator"] = est
        s.text.append(
            f"The estimator reported fit {fmt(est.get('fit_percent'), 3)} % on its "
            f"samples, {fmt(est.get('cross_validation_fit_percent'), 3)} % on the 30 % it "
            "held out."
        )
    s.text.append(
        f"Whiteness: {s.numbers['whiteness']}. Correlated residuals mean dynamics the model "
        "lacks or the smoothing filter's correlation; the estimator's std accounts for the "
        "correlation (Newey-West), so a value is not wrong for it, but the fit % overstates "
        "how much is explained."
    )
    cap = (
        f"Weighted residuals (residual over its predicted std), their autocorrelation and "
        f"their cross-correlation with τ_u and θ̇, with the 99 % band ±{band:.3f} of a white "
        f"sequence of {res['samples']} samples; "
        f"{100 * res['acf_fraction_outside_band']:.0f} % of the autocorrelation lags "
        "fall outside it."
    )
    png = plots.residuals(arr(res["x"]), arr(res["r"]), res["xlabel"], acf, ccf, band, res["lag_s"])
    s.figures.append(Figure("residuals", cap, png))
    return s
