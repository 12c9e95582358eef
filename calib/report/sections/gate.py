"""The data gate per regime: the new and the previous file on the held-out data."""

from __future__ import annotations

from types import SimpleNamespace

from calib.report import plots
from calib.report.model import TITLES, Figure, Section, fmt
from calib.report.sections.view import View


def _log_view(lf: dict) -> SimpleNamespace:
    regimes = [
        SimpleNamespace(
            name=r["name"],
            bias=r["bias_Nm"],
            std_error=r["std_error_Nm"],
            bound=r["bound_Nm"],
            tested=r["tested"],
            passed=r["passed"],
        )
        for r in lf["regimes"]
    ]
    return SimpleNamespace(log=lf["log"], passed=lf["passed"], regimes=regimes)


def data_gate_section(v: View) -> Section:
    g = v.data("data_gate", "data-gate", "No motion log given (--logs): the data gate not drawn.")
    if isinstance(g, Section):
        return g
    s = Section("data-gate", TITLES["data-gate"])
    s.text.append(
        f"Eq (7) residual of each file on the held-out last {100 * g['holdout']:.0f} % of each "
        "segment (never fitted), per regime: the mean residual (bias) must stay within its "
        "bound, max(4 standard errors, floor) (docs/validation.md)."
    )
    for fc in g["files"]:
        for lf in fc["logs"]:
            out = sum(not r["passed"] for r in lf["regimes"])
            s.text.append(
                f"{fc['params']}, {lf['log']}: {'PASSED' if lf['passed'] else 'FAILED'}; rms "
                f"residual {fmt(lf['rms_residual_Nm'], 3)} N m against "
                f"{fmt(lf['noise_rms_Nm'], 3)} N m of noise (weighted rms "
                f"{fmt(lf['weighted_rms'], 3)}), {out} regime(s) out of bound."
            )
    cap = (
        "Mean eq (7) residual per regime (N m, symmetric log scale) with its standard "
        "error, and each file's bound as a pale bar, on the held-out part of each log: "
        + ", ".join(f"{fc['params']} {'PASSED' if fc['passed'] else 'FAILED'}" for fc in g["files"])
        + "."
    )
    files = [(fc["params"], [_log_view(lf) for lf in fc["logs"]]) for fc in g["files"]]
    s.figures.append(Figure("data-gate", cap, plots.gate_regimes(files)))
    s.numbers["files"] = g["files"]
    return s
