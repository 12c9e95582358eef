"""The report's sections after the summary and the parameter table, one builder each.

Every builder returns a :class:`~calib.report.model.Section`; without its data
the section is :func:`~calib.report.model.absent` (a one-line note, no plot).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from calib.estimators.diagnostics import autocorrelation, band_99, cross_correlation, fit_percent
from calib.estimators.equation import contact_ok, terms
from calib.estimators.least_squares import (
    ACF_LAGS,
    LeastSquaresEstimator,
    integrated_autocorrelation,
)
from calib.estimators.parameters import ESTIMATED
from calib.io.run import Run
from calib.model import mechanics as m
from calib.model.params import ParameterFile, PlantParams
from calib.report import plots
from calib.report.inputs import TABLE3, Inputs, Record, read_history, verdict
from calib.report.model import TITLES, Figure, Section, Table, absent, fmt

MAX_REPLAY_LOGS = 3


# ---------------------------------------------------------------------- eq (7) fit
@dataclass
class EquationFit:
    x: np.ndarray  # plot abscissa: t (one log) or sample number
    xlabel: str
    rhs: np.ndarray
    model: np.ndarray
    fit: float
    old_fit: float | None
    r: np.ndarray  # weighted residual
    sigma: np.ndarray
    samples: Any  # Samples (case I, used)
    lag_s: float
    n_logs: int


def equation_fit(
    runs: Sequence[Run], new: PlantParams, old: PlantParams | None
) -> EquationFit | str:
    """Eq (7) under the new file on the logs' case-I samples (the LS estimator's selection)."""
    est = LeastSquaresEstimator()
    try:
        prep = est._prepare(runs, new)
    except ValueError as exc:
        return f"the logs cannot be evaluated together: {exc}"
    x = prep.samples
    if len(x) < 30:
        return f"only {len(x)} usable moving samples in the logs (at least 30 needed)"
    tt = terms(new, x)
    sigma = est._sigma(new, prep, tt)
    r = tt["residual"] / sigma
    mask = contact_ok(new, x)
    if mask.sum() >= 30:  # no stick-slip outliers (4 robust sigma), as the estimator
        spread = 1.4826 * float(np.median(np.abs(r[mask])))
        mask &= np.abs(r) < 4.0 * spread
    if mask.sum() < 30:
        return f"only {int(mask.sum())} samples in case I under the new file (at least 30 needed)"
    xs = x.take(mask)
    model = tt["J_T"][mask] * xs.theta_ddot + tt["C_T"][mask] * xs.theta_dot
    rhs = tt["rhs"][mask]
    old_fit = None
    if old is not None:
        to = terms(old, xs)
        old_fit = fit_percent(to["rhs"], to["J_T"] * xs.theta_ddot + to["C_T"] * xs.theta_dot)
    if len(runs) == 1:
        ab, label = prep.t[mask] - float(runs[0].data["t"].iloc[0]), "t (s), case-I samples"
    else:
        ab, label = np.arange(int(mask.sum())), f"case-I sample ({len(runs)} logs in order)"
    return EquationFit(
        ab,
        label,
        rhs,
        model,
        fit_percent(rhs, model),
        old_fit,
        r[mask],
        sigma[mask],
        xs,
        est.decimate * runs[0].period,
        len(runs),
    )


def model_fit_section(inp: Inputs, fit: EquationFit | str | None) -> Section:
    from calib.validation.replay import replay_traces

    if fit is None:
        return absent("model-fit", "No motion log given (--logs): measured vs model not drawn.")
    s = Section("model-fit", TITLES["model-fit"])
    if isinstance(fit, str):
        s.text.append(f"Torque: {fit}.")
    else:
        cap = (
            f"Link torque, measured (eq 7's right-hand side from the logged torques) against "
            f"the model J_T θ̈ + C_T θ̇ of the new file, on {fit.rhs.size} case-I samples: "
            f"fit {fit.fit:.1f} %"
        )
        if fit.old_fit is not None:
            cap += f" (previous file {fit.old_fit:.1f} %)"
        s.figures.append(
            Figure(
                "torque-fit",
                cap + ".",
                plots.torque_fit(fit.x, fit.rhs, fit.model, fit.xlabel, fit.fit, fit.old_fit),
            )
        )
        s.numbers["torque"] = {
            "fit_percent": fit.fit,
            "old_fit_percent": fit.old_fit,
            "samples": int(fit.rhs.size),
        }
    rows = []
    for run in inp.runs[:MAX_REPLAY_LOGS]:
        new = replay_traces(run, inp.new)
        if new is None:
            continue
        old = replay_traces(run, inp.previous) if inp.previous is not None else None
        rows.append((new, old))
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
            {"log": n.log, "theta_rms_rad": n.theta_rms, "tau_rms_Nm": n.tau_rms,
             **({"old_theta_rms_rad": o.theta_rms, "old_tau_rms_Nm": o.tau_rms} if o else {})}
            for n, o in rows
        ]  # fmt: skip
    else:
        s.text.append("Replay: no log with a user's torque and both worms, nothing replayed.")
    if len(inp.runs) > MAX_REPLAY_LOGS:
        s.text.append(f"Replay drawn for the first {MAX_REPLAY_LOGS} logs.")
    if not s.figures:  # neither torque nor position could be drawn
        return absent("model-fit", " ".join(s.text))
    return s


def residual_section(inp: Inputs, fit: EquationFit | str | None) -> Section:
    if fit is None:
        return absent("residuals", "No motion log given (--logs): no residuals.")
    if isinstance(fit, str):
        return absent("residuals", f"No residuals: {fit}.")
    acf = autocorrelation(fit.r, ACF_LAGS)
    ccf = {
        "tau_u": cross_correlation(fit.r, fit.samples.tau_u, ACF_LAGS),
        "theta_dot": cross_correlation(fit.r, fit.samples.theta_dot, ACF_LAGS),
    }
    band = band_99(fit.r.size)
    outside = float(np.mean(np.abs(acf[1:]) > band))
    s = Section("residuals", TITLES["residuals"])
    s.numbers = {
        "samples": int(fit.r.size),
        "band_99": band,
        "residual_acf": acf.tolist(),
        "input_ccf": {k: v.tolist() for k, v in ccf.items()},
        "acf_fraction_outside_band": outside,
        "residual_rms_Nm": float(np.sqrt(np.mean((fit.rhs - fit.model) ** 2))),
    }
    r = inp.calibration
    if r is not None and "ls" in (r.estimates.get("diagnostics") or {}):
        d = r.estimates["diagnostics"]["ls"]
        cv = d.get("cross_validation") or {}
        s.numbers["estimator"] = {
            "fit_percent": d.get("fit_percent"),
            "cross_validation_fit_percent": cv.get("fit_percent"),
            "band_99": d.get("band_99"),
        }
        s.text.append(
            f"The estimator reported fit {fmt(d.get('fit_percent'), 3)} % on its "
            f"samples, {fmt(cv.get('fit_percent'), 3)} % on the 30 % it held out."
        )
    cap = (
        f"Weighted residuals (residual over its predicted std), their autocorrelation and "
        f"their cross-correlation with τ_u and θ̇, with the 99 % band ±{band:.3f} of a white "
        f"sequence of {fit.r.size} samples; {100 * outside:.0f} % of the autocorrelation lags "
        "fall outside it."
    )
    s.figures.append(
        Figure(
            "residuals", cap, plots.residuals(fit.x, fit.r, fit.xlabel, acf, ccf, band, fit.lag_s)
        )
    )
    return s


# ---------------------------------------------------------------------- Stribeck
def data_gate_section(inp: Inputs) -> Section:
    """The data gate's figures of the new and the previous file on the held-out part."""
    from calib.validation.data_gate import HOLDOUT, compare

    if not inp.runs:
        return absent("data-gate", "No motion log given (--logs): the data gate not drawn.")
    files = [("new file", inp.new.plant)]
    if inp.previous is not None:
        files.append(("previous file", inp.previous.plant))
    result = compare(inp.runs, files, holdout=HOLDOUT)
    if not result[0].logs:
        return absent("data-gate", "No log with a user's torque: the data gate not drawn.")
    s = Section("data-gate", TITLES["data-gate"])
    s.text.append(
        f"Eq (7) residual of each file on the held-out last {100 * HOLDOUT:.0f} % of each "
        "segment (never fitted), per regime: the mean residual (bias) must stay within its "
        "bound, max(4 standard errors, floor) (docs/validation.md)."
    )
    for fc in result:
        for lf in fc.logs:
            s.text.append(
                f"{fc.params}, {lf.log}: {'PASSED' if lf.passed else 'FAILED'}; rms residual "
                f"{fmt(lf.rms_residual, 3)} N m against {fmt(lf.noise_rms, 3)} N m of noise "
                f"(weighted rms {fmt(lf.weighted_rms, 3)}), "
                f"{sum(not r.passed for r in lf.regimes)} regime(s) out of bound."
            )
    cap = (
        "Mean eq (7) residual per regime (N m, symmetric log scale) with its standard "
        "error, and each file's bound as a pale bar, on the held-out part of each log: "
        + ", ".join(f"{fc.params} {'PASSED' if fc.passed else 'FAILED'}" for fc in result)
        + "."
    )
    s.figures.append(
        Figure("data-gate", cap, plots.gate_regimes([(fc.params, fc.logs) for fc in result]))
    )
    s.numbers["files"] = [
        {"params": fc.params, "passed": fc.passed,
         "logs": [{"log": lf.log, "passed": lf.passed, "rms_residual_Nm": lf.rms_residual,
                   "noise_rms_Nm": lf.noise_rms, "weighted_rms": lf.weighted_rms,
                   "regimes": [{"name": r.name, "bias_Nm": r.bias, "std_error_Nm": r.std_error,
                                "bound_Nm": r.bound, "n": r.n, "tested": r.tested,
                                "passed": r.passed} for r in lf.regimes]}
                  for lf in fc.logs]}
        for fc in result
    ]  # fmt: skip
    return s


def apparent_friction(
    new: PlantParams, fit: EquationFit, worm: str, bins: int = 10, min_count: int = 30
) -> list[dict[str, Any]]:
    """Friction coefficient of one worm fitted per speed bin, the rest at the new file.

    Per bin (equal counts of case-I samples by speed), the constant ``mu`` of that
    worm that best balances eq (7) there. Std: the 1-D least-squares std,
    inflated by the residuals' integrated autocorrelation.
    """
    x = fit.samples
    v = np.abs(m.worm_speed(np.abs(x.theta_dot), new.r_theta, new.gamma))
    nb = max(1, min(bins, v.size // min_count))
    edges = np.quantile(v, np.linspace(0.0, 1.0, nb + 1))
    out = []
    for k in range(nb):
        sel = (v >= edges[k]) & ((v < edges[k + 1]) if k < nb - 1 else (v <= edges[k + 1]))
        if sel.sum() < min_count:
            continue
        xb, sb = x.take(sel), fit.sigma[sel]
        vc = float(np.median(v[sel]))
        mu0 = float(
            m.mu_stribeck(
                vc,
                getattr(new, f"mu_s_{worm}"),
                getattr(new, f"mu_d_{worm}"),
                new.epsilon,
                new.gamma,
            )
        )

        def fun(p, xb=xb, sb=sb):
            q = new.with_values(**{f"mu_s_{worm}": float(p[0]), f"mu_d_{worm}": float(p[0])})
            return terms(q, xb)["residual"] / sb

        sol = least_squares(fun, [mu0], bounds=([0.0], [0.6]))
        jtj = float(sol.jac[:, 0] @ sol.jac[:, 0])
        s2 = float(sol.fun @ sol.fun) / max(sol.fun.size - 1, 1)
        sd = float(np.sqrt(s2 / jtj * integrated_autocorrelation(sol.fun))) if jtj > 0 else None
        out.append(
            {
                "v_mm_s": 1e3 * vc,
                "mu": float(sol.x[0]),
                "mu_std": sd,
                "samples": int(sel.sum()),
                "mu_new_curve": mu0,
            }
        )
    return out


def stribeck_section(inp: Inputs, fit: EquationFit | str | None) -> Section:
    new, old = inp.new.plant, inp.previous.plant if inp.previous is not None else None
    single = isinstance(fit, EquationFit) and fit.samples.single
    worms = ("alpha",) if single else ("alpha", "beta")
    v_mm = np.logspace(-2, np.log10(60.0), 300)
    curves: dict[str, dict[str, Any]] = {}
    s = Section("stribeck", TITLES["stribeck"])
    for w in worms:

        def mu(p: PlantParams, w=w):
            return m.mu_stribeck(
                v_mm * 1e-3, getattr(p, f"mu_s_{w}"), getattr(p, f"mu_d_{w}"), p.epsilon, p.gamma
            )

        c: dict[str, Any] = {"new": mu(new), "old": None if old is None else mu(old)}
        if isinstance(fit, EquationFit):
            c["points"] = apparent_friction(new, fit, w)
            vs = np.abs(m.worm_speed(np.abs(fit.samples.theta_dot), new.r_theta, new.gamma))
            c["v_min_mm_s"] = 1e3 * float(vs.min())
        curves[w] = c
        s.numbers[w] = {
            "new": {
                "mu_s": getattr(new, f"mu_s_{w}"),
                "mu_d": getattr(new, f"mu_d_{w}"),
                "epsilon": new.epsilon,
            },
            "previous": None
            if old is None
            else {
                "mu_s": getattr(old, f"mu_s_{w}"),
                "mu_d": getattr(old, f"mu_d_{w}"),
                "epsilon": old.epsilon,
            },
            "points": c.get("points", []),
        }
    cap = (
        "μ(v) = μ_d + (μ_s − μ_d) exp(−|v|/(ε cos γ)) per worm, new file (solid) and "
        "previous (dashed)"
    )
    if isinstance(fit, EquationFit):
        cap += (
            "; points: the apparent μ of that worm fitted to eq (7) in each speed bin of "
            "the logs' case-I samples (the other parameters at the new file), ±1 std; "
            "grey: speeds below the slowest sample used"
        )
        s.tables.append(
            Table(
                ["worm", "v (mm/s)", "apparent μ", "std", "new curve", "samples"],
                [
                    [
                        w,
                        fmt(p["v_mm_s"], 3),
                        fmt(p["mu"], 4),
                        fmt(p["mu_std"], 2),
                        fmt(p["mu_new_curve"], 4),
                        str(p["samples"]),
                    ]
                    for w in worms
                    for p in curves[w].get("points", [])
                ],
                "Apparent friction per speed bin",
            )
        )
    else:
        s.text.append(
            "No motion log given (--logs): curves only, no measured points."
            if fit is None
            else f"No measured points: {fit}."
        )
    s.figures.append(Figure("stribeck", cap + ".", plots.stribeck(curves, v_mm)))
    return s


# ---------------------------------------------------------------------- EKF
def _db_trajectories(db: Path) -> tuple[dict[str, dict[str, Any]], int | None]:
    rows = read_history(db)["trajectories"]
    if not rows:
        return {}, None
    job = max(r["job_id"] for r in rows)
    out: dict[str, dict[str, Any]] = {}
    for r in rows:
        if r["job_id"] != job:
            continue
        d = out.setdefault(r["param"], {"t": [], "value": [], "std": [], "identified": True})
        d["t"].append(r["t"])
        d["value"].append(r["value"])
        d["std"].append(np.nan if r["std"] is None else r["std"])
    return out, job


def ekf_section(inp: Inputs) -> Section:
    from calib.estimators.ekf import TRACKED, DriftEKF

    traj: dict[str, dict[str, Any]] = {}
    source = ""
    r = inp.calibration
    ekf = (r.estimates.get("diagnostics") or {}).get("ekf") if r is not None else None
    if ekf and len(ekf.get("trajectory", {}).get("t", [])):
        tr = ekf["trajectory"]
        ident = ekf.get("identified", {})
        traj = {
            n: {
                "t": tr["t"],
                "value": tr[n],
                "std": tr.get(f"{n}_std"),
                "identified": bool(ident.get(n, True)),
            }
            for n in TRACKED
            if n in tr
        }
        source = "the calibration's EKF (estimator 'ekf' or 'both')"
    dual = [run for run in inp.runs if "tau_m_beta" in run.data]
    if not traj and dual:
        prior = inp.previous.plant if inp.previous is not None else inp.new.plant
        try:
            e = DriftEKF().fit(dual, prior)
        except ValueError as exc:
            inp.warnings.append(f"EKF not run: {exc}")
        else:
            if e.trajectory_["t"].size:
                traj = {
                    n: {
                        "t": e.trajectory_["t"],
                        "value": e.trajectory_[n],
                        "std": e.trajectory_[f"{n}_std"],
                        "identified": bool(e.identified_[n]),
                    }
                    for n in TRACKED
                }
                which = "previous" if inp.previous is not None else "new"
                source = (
                    f"DriftEKF run by the report on the {len(dual)} dual-worm log(s), "
                    f"starting at the {which} file"
                )
    if not traj and inp.db is not None:
        traj, job = _db_trajectories(inp.db)
        if traj:
            source = f"the history database, job {job}"
    if not traj:
        why = (
            "no dual-worm motion log given (--logs)"
            if not inp.runs
            else "the logs are single-worm (the EKF needs both worms)"
            if not dual
            else "the EKF saw no motion"
        )
        if inp.db is not None:
            why += " and no trajectories in the history database"
        return absent("ekf", f"No EKF trajectories: {why}.")
    for n, d in traj.items():
        d["new"] = float(getattr(inp.new.plant, n))
        d["previous"] = None if inp.previous is None else float(getattr(inp.previous.plant, n))
    s = Section("ekf", TITLES["ekf"])
    s.numbers = {
        "source": source,
        "trajectories": {
            n: {
                "t": list(map(float, d["t"])),
                "value": list(map(float, d["value"])),
                "std": None if d.get("std") is None else [float(x) for x in d["std"]],
                "identified": d["identified"],
                "final": float(d["value"][-1]),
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
        f"Parameters tracked through the logs by the drift EKF ({source}), ±1 std; dotted: "
        "the new file, dashed: the previous one. A trend within a log is drift (temperature, "
        "wear); the damping states absorb model error and are not offered as estimates."
    )
    s.figures.append(Figure("ekf", cap, plots.ekf(traj)))
    return s


# ---------------------------------------------------------------------- backlash, static
def backlash_section(inp: Inputs) -> Section:
    meas = inp.backlash
    if meas is None:
        return absent("backlash", "No backlash test log given (--backlash): lost motion not shown.")
    res = meas.result
    s = Section("backlash", TITLES["backlash"])
    s.numbers = {k: v for k, v in res.items() if k != "per_target"}
    s.numbers["log"] = meas.log
    rows = []
    for w, d in (res.get("per_worm") or {}).items():
        rows.append(
            [
                w,
                fmt(d.get("backlash")),
                fmt(d.get("backlash_std"), 2),
                str(d.get("drive")),
                str(d.get("n_reversals")),
                fmt(d.get("reversal_value")),
                fmt(d.get("repeatability")),
            ]
        )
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
            f"Lost motion at the link from {meas.log} ({res.get('rig')})",
        )
    )
    s.text += [str(x) for x in res.get("notes") or []]
    if meas.run is None:
        s.text.append(meas.why_no_run + "; no plot.")
        return s
    d = meas.run.data
    th = d["theta"].to_numpy(dtype=float)
    ratios = {"alpha": inp.new.plant.N, "beta": inp.new.plant.N_beta}
    loops = {}
    for w, wd in (res.get("per_worm") or {}).items():
        if f"phi_{w}" not in d:
            continue
        x = d[f"phi_{w}"].to_numpy(dtype=float) / float(wd.get("ratio") or ratios[w])
        loops[w] = {
            "x": x,
            "theta": th,
            "e": th - x,
            "b": wd.get("backlash"),
            "c": wd.get("offset") or 0.0,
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


def static_section(inp: Inputs) -> Section:
    meas = inp.static
    if meas is None:
        return absent(
            "static",
            "No static deflection test log given (--static): end-float and flexibility not shown.",
        )
    res = meas.result
    s = Section("static", TITLES["static"])
    s.numbers = dict(res)
    s.numbers["log"] = meas.log
    s.numbers["table3"] = [
        {"force_N": f, "total_mm": 1e3 * t, "end_float_mm": 1e3 * e, "link_mm": 1e3 * k}
        for f, t, e, k in TABLE3
    ]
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
    s.tables.append(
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
        )
    )
    s.tables.append(
        Table(
            ["quantity", "value", "std"],
            [
                [
                    "end_float_compliance (rad/(N m))",
                    fmt(res.get("end_float_compliance")),
                    fmt(res.get("end_float_compliance_std"), 2),
                ],
                [
                    "link_compliance (m/N)",
                    fmt(res.get("link_compliance")),
                    fmt(res.get("link_compliance_std"), 2),
                ],
                [
                    "end-float play (m, axial)",
                    fmt(res.get("end_float_play")),
                    fmt(res.get("end_float_play_std"), 2),
                ],
                [
                    "link/shaft hysteresis (m at the tip)",
                    fmt(res.get("link_hysteresis")),
                    fmt(res.get("link_hysteresis_std"), 2),
                ],
            ],
        )
    )
    s.text += [str(x) for x in res.get("notes") or []]
    if meas.run is None:
        s.text.append(meas.why_no_run + "; no plot.")
        return s
    d = meas.run.data
    L, r_th = float(res["lever_m"]), float(res["r_theta"])
    src = str(res.get("end_float_source", "d_axial"))
    if not {"f_tip", "d_tip", src} <= set(d.columns):
        s.text.append("The log lacks the channels to draw the deflection; no plot.")
        return s
    f = d["f_tip"].to_numpy(dtype=float)
    d_ef = d[src].to_numpy(dtype=float) * (L / r_th if src == "d_axial" else L)
    raw = {"total": d["d_tip"].to_numpy(dtype=float), "end_float": d_ef}
    raw["link"] = raw["total"] - d_ef
    slopes = {
        "total": float(res["total_mm_per_N"]),
        "end_float": float(res["end_float_mm_per_N"]),
        "link": float(res["link_mm_per_N"]),
    }
    # each share from its fitted zero (the intercept of the fit), in m
    shares = {k: y - float(np.median(y - 1e-3 * slopes[k] * f)) for k, y in raw.items()}
    cap = (
        f"Tool-tip deflection against the tip force (end-float share L Δθ from "
        f"{src}, link/shaft share the rest), the fitted compliances, and the paper's Table 3 "
        f"(diamonds): 10 N → 0.16 + 0.20 mm, 20 N → 0.32 + 0.42 mm."
    )
    s.figures.append(Figure("static", cap, plots.static(f, shares, slopes, TABLE3)))
    return s


# ---------------------------------------------------------------------- validation
def _simulate_eq21(plant: PlantParams, pf: ParameterFile, single: bool, seed: int) -> dict:
    from calib.sim.config import SimConfig
    from calib.sim.simulate import simulate
    from calib.validation.closed_loop import EQ21_S, HOLD_S, eq21_then_release
    from calib.validation.criteria import MOVING, check_run

    res = simulate(
        plant, pf, eq21_then_release, EQ21_S + HOLD_S, SimConfig(single_worm=single), seed=seed
    )
    tr = res.truth
    c = check_run(res, pf.controller.torque_limit)
    moving = np.abs(tr["theta_dot_true"].to_numpy()) > MOVING
    fa, fb = tr["F_Na"].to_numpy(), tr["F_Nb"].to_numpy()
    return {
        "t": tr["t"].to_numpy(),
        "tau_u": tr["tau_u_true"].to_numpy(),
        "error": res.tracking_error,
        "tau_a": tr["tau_m_alpha_true"].to_numpy(),
        "tau_b": tr["tau_m_beta_true"].to_numpy(),
        "F_Na": fa,
        "F_Nb": fb,
        "max_error": c.max_tracking_error_rad,
        "rms_error": c.rms_tracking_error_rad,
        "max_motor_torque": c.max_motor_torque_Nm,
        "min_F_Na_moving": float(fa[moving].min()) if moving.any() else None,
        "min_F_Nb_moving": float(fb[moving].min()) if moving.any() and not single else None,
        "violations": c.violations,
    }


def validation_section(inp: Inputs, rec: Record) -> Section:
    from calib.validation.criteria import PAPER_ERROR

    s = Section("validation", TITLES["validation"])
    v = rec.validation
    s.numbers["recorded"] = verdict(v, rec.validation_source)
    if v is None:
        s.text.append(
            "No closed-loop validation is recorded for this file; the simulations "
            "below are the report's own."
        )
    else:
        s.text.append(s.numbers["recorded"]["text"] + ".")
        per = v.get("per_input") or {}
        if per:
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
            s.tables.append(
                Table(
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
            )
        if v.get("violations"):
            s.text.append("Violations: " + "; ".join(map(str, v["violations"][:5])))
    single = bool(inp.runs) and all("tau_m_beta" not in r.data for r in inp.runs)
    sims = {"new": _simulate_eq21(inp.new.plant, inp.new, single, inp.seed + 1)}
    if inp.previous is not None:
        sims["old"] = _simulate_eq21(inp.new.plant, inp.previous, single, inp.seed + 1)
    names = {"new": "new file", "old": "previous file"}
    s.numbers["eq21"] = {
        k: {q: x for q, x in d.items() if not isinstance(x, np.ndarray)} for k, d in sims.items()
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
                    fmt(d["max_error"], 3),
                    fmt(d["rms_error"], 3),
                    fmt(d["max_motor_torque"], 3),
                    fmt(d["min_F_Na_moving"], 3),
                    fmt(d["min_F_Nb_moving"], 3),
                    "; ".join(d["violations"]) or "none",
                ]
                for k, d in sims.items()
            ],
            "Eq (21) then release, simulated by the report on the new plant",
        )
    )
    crit = float(v.get("criterion_rad", PAPER_ERROR)) if v else PAPER_ERROR
    cap = (
        "One closed-loop simulation per file on the plant of the new file (with its "
        "backlash and end-float, the rig's sensors): eq (21) for two periods, then the user "
        "lets go for 3 s. Tracking error θ_d − θ, motor torques and contact forces; "
        "solid: new file, dashed: previous file."
    )
    s.figures.append(Figure("closed-loop", cap, plots.closed_loop(sims, crit)))
    return s


# ---------------------------------------------------------------------- history
def history_section(inp: Inputs) -> Section:
    if inp.db is None:
        return absent("history", "No history database given (--db): no trend over past jobs.")
    h = read_history(inp.db)
    jobs, est = h["jobs"], h["estimates"]
    if not est:
        return absent(
            "history", f"The history database {inp.db} has no estimates yet ({len(jobs)} job(s))."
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
    s.numbers = {"db": str(inp.db), "jobs": jobs, "series": series, "never_identified": never}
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
            f"Jobs in {inp.db}",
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


def _short(text: str, n: int = 140) -> str:
    return text if len(text) <= n else text[: n - 1] + "…"
