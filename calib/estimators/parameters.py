"""Estimated parameters: their names, physical bounds and prior uncertainty."""

from __future__ import annotations

from calib.model.params import ParameterFile

#: the plant keys the estimators may change; geometry (r_*, gamma) is known and fixed
ESTIMATED: tuple[str, ...] = (
    "mu_s_alpha", "mu_s_beta", "mu_d_alpha", "mu_d_beta", "epsilon",
    "J_theta", "J_alpha", "J_beta", "C_theta", "C_alpha", "C_beta",
)  # fmt: skip


BOUNDS: dict[str, tuple[float, float]] = {
    "mu_s_alpha": (0.01, 0.6),
    "mu_s_beta": (0.01, 0.6),
    "mu_d_alpha": (0.01, 0.6),
    "mu_d_beta": (0.01, 0.6),
    "epsilon": (1e-5, 0.02),
    "J_theta": (0.0, 1.0),
    "J_alpha": (0.0, 0.05),
    "J_beta": (0.0, 0.05),
    "C_theta": (0.0, 1.0),
    "C_alpha": (0.0, 0.05),
    "C_beta": (0.0, 0.05),
}

#: systematic floor of the LS estimate, relative to the value: the method's own bias
#: where the estimator's checks (quantization, timing) do not see it (mean error over
#: 50 seeds of the quantized calibration set, rounded up; benchmarks/RESULTS.md,
#: "Estimators"): the worm inertias -0.1 %. mu_d and the dampings have none left
#: over: the timing check covers them. epsilon from the breakaway run-ups
#: (calib/estimators/runup.py): +3.7 %, so 4 %. The other Stribeck and link terms keep
#: coarse floors for when they are identified.
#: Added in quadrature to the std, so that a bias the noise model cannot see is not
#: reported as a significant change.
METHOD_BIAS: dict[str, float] = {
    "mu_s_alpha": 0.05,
    "mu_s_beta": 0.05,
    "mu_d_alpha": 0.0,
    "mu_d_beta": 0.0,
    "epsilon": 0.04,
    "J_theta": 0.10,
    "J_alpha": 0.001,
    "J_beta": 0.001,
    "C_theta": 0.15,
    "C_alpha": 0.0,
    "C_beta": 0.0,
}

#: relative std above which these parameters count as not identified (the others use
#: the estimator's ``max_rel_std``, 0.25). A damping enters the controller only as
#: ``C_T theta_dot``, a few % of the balance: a value known to 25 % would replace the
#: file's with noise. At 5 % an identified damping is within 10 % at 2 std, the
#: accuracy the mismatch matrix asks of it (benchmarks/RESULTS.md, "Mismatch matrix").
MAX_REL_STD: dict[str, float] = {"C_alpha": 0.05, "C_beta": 0.05}


#: relative prior std of a parameter the input file gives no ``calibration.std`` for:
#: a value never calibrated (Table 1, a datasheet) is known to about 20 %; epsilon,
#: the Stribeck speed, only to its order of magnitude (issue 13, deliverable 3)
PRIOR_REL: dict[str, float] = {n: 0.20 for n in ESTIMATED} | {"epsilon": 0.50}


def prior_std(param_file: ParameterFile) -> dict[str, float]:
    """Std of each ``ESTIMATED`` plant parameter before the data (SI units of each).

    The file's ``calibration.std`` where it has a positive finite number, else
    ``PRIOR_REL`` of the value (20 %, 50 % for epsilon).
    """
    given = (param_file.calibration or {}).get("std") or {}
    out = {}
    for n in ESTIMATED:
        s = given.get(n) if isinstance(given, dict) else None
        ok = isinstance(s, int | float) and not isinstance(s, bool) and 0 < s < float("inf")
        out[n] = float(s) if ok else PRIOR_REL[n] * abs(float(getattr(param_file.plant, n)))
    return out
