"""The figures the user's pages (docs/ and the README) quote, against the code.

docs/model.md and docs/data.md are checked in ``test_docs.py``; this file holds the
constants and defaults that the pages moved out of the README (estimators, calibrate,
recalibrate, logs) quote: each number is parsed from the page and compared with the
constant or default the code uses, so that a change of either shows here.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.test_docs import code_constant as constant

ROOT = Path(__file__).resolve().parents[1]


def page(name: str) -> str:
    """A page of docs/ (or the README), with its line breaks as spaces."""
    path = ROOT / name if name == "README.md" else ROOT / "docs" / name
    return " ".join(path.read_text(encoding="utf-8").split())


def find(pattern: str, text: str) -> str:
    found = re.search(pattern.replace(" ", r"\s+"), text)
    assert found is not None, f"not in the docs: {pattern!r}"
    return found.group(1)


def option_default(command: str, option: str):
    import typer

    from calib.cli.main import app

    cmd = typer.main.get_command(app).commands[command]
    return next(p.default for p in cmd.params if option in p.opts)


# --------------------------------------------------------------------------- estimators


def test_estimator_thresholds_and_floors():
    from calib.estimators.breakaway import ONSET_LAW_FLOOR
    from calib.estimators.ekf import DriftEKF
    from calib.estimators.least_squares import LeastSquaresEstimator
    from calib.estimators.parameters import MAX_REL_STD, METHOD_BIAS, PRIOR_REL
    from calib.estimators.sliding import WINDOW_S
    from calib.model.mechanics import STRIBECK_SPEED

    est = page("estimators.md")
    found = re.search(r"relative std exceeds ([0-9.]+) \(([0-9.]+) for the dampings\)", est)
    rel, dampings = float(found.group(1)), float(found.group(2))
    assert rel == LeastSquaresEstimator().max_rel_std
    assert MAX_REL_STD == {"C_alpha": dampings, "C_beta": dampings}
    # frozen parameters' prior std: 20 % of the value, 50 % for epsilon
    found = re.search(r"else (\d+) % of the value \((\d+) % for `epsilon`\)", est)
    assert found is not None
    assert {PRIOR_REL[n] for n in PRIOR_REL if n != "epsilon"} == {float(found.group(1)) / 100}
    assert PRIOR_REL["epsilon"] == float(found.group(2)) / 100
    # the method-bias floor of the worm inertias, and the onset law's std floor
    floor = float(find(r"a floor: the worm inertias ([0-9.]+) %", est)) / 100
    assert METHOD_BIAS["J_alpha"] == METHOD_BIAS["J_beta"] == floor
    assert float(find(r"a ([0-9.]+) % std floor says so", est)) / 100 == ONSET_LAW_FLOOR
    # the stick-slip windows and the EKF's speed threshold
    assert float(find(r"except in the ([0-9.]+) s windows where the worm encoders", est)) == (
        WINDOW_S
    )
    ekf = float(find(r"the filter uses only motion above ([0-9.]+) rad/s", est))
    assert ekf == DriftEKF().min_speed == STRIBECK_SPEED
    # ls+oe's gate: the output error's Stribeck curve is refused beyond AGREE_Z on AGREE_ON
    from calib.estimators.output_error import AGREE_ON, AGREE_Z

    gate = float(find(r"`mu_d` or a worm inertia by more than ([0-9.]+) combined std", est))
    assert gate == AGREE_Z
    assert set(AGREE_ON) == {"mu_d_alpha", "mu_d_beta", "J_alpha", "J_beta"}
    # ls+oe intersects least squares' curve where its std is above these floors
    from calib.estimators.output_error import OE_FLOOR

    found = re.search(r"\(`OE_FLOOR`: ([0-9.]+) % and ([0-9.]+) %;", est)
    assert found is not None
    assert OE_FLOOR["mu_s_alpha"] == OE_FLOOR["mu_s_beta"] == float(found.group(1)) / 100
    assert OE_FLOOR["epsilon"] == float(found.group(2)) / 100
    # ... only where least squares slid slowly this long each way
    from calib.estimators.api import INTERSECT_MIN_SLOW_S
    from calib.estimators.matrix import MIN_SLOW_S_EACH_WAY

    each_way = find(r"\(`INTERSECT_MIN_SLOW_S`:\s+([0-9.]+) s of slow steady sliding each way", est)
    assert float(each_way) == INTERSECT_MIN_SLOW_S == MIN_SLOW_S_EACH_WAY


# --------------------------------------------------------------------------- calibrate


def test_validation_criteria_quoted_in_calibrate_md():
    cal = page("calibrate.md")
    crit = "calib/validation/criteria.py"
    error = find(r"below ([0-9.e-]+) rad \(the paper's figure\)", cal)
    assert float(error) == constant(crit, "PAPER_ERROR")
    assert float(find(r"travelling more than ([0-9.e-]+) rad against", cal)) == (
        constant(crit, "AGAINST_RAD")
    )
    assert float(find(r"([0-9.]+) s after the user lets go the joint is still", cal)) == (
        constant(crit, "RELEASE_S")
    )
    fast = float(find(r"loaded while moving above ([0-9.]+) rad/s", cal))
    from calib.model.mechanics import STRIBECK_SPEED

    assert fast == STRIBECK_SPEED
    slow = float(find(r"and on (\d+) % of slower periods", cal))
    assert 1 - slow / 100 == pytest.approx(constant(crit, "SLOW_LOSS_ALLOWED"))
    assert int(find(r"drawn `--draws` times \(default (\d+);", cal)) == (
        option_default("calibrate", "--draws")
    )
    # the jobs' estimator, as the page names it
    from calib.estimators.api import JOB_ESTIMATOR

    default = find(r"estimates \(default `([a-z+]+)`", cal)
    assert default == JOB_ESTIMATOR == option_default("calibrate", "--estimator")
    assert option_default("recalibrate", "--estimator") == JOB_ESTIMATOR
    band = float(find(r"speed band \(Stribeck below ([0-9.]+) rad/s", cal))
    from calib.validation.data_gate import STRIBECK_SPEED as GATE_STRIBECK

    assert band == GATE_STRIBECK


# --------------------------------------------------------------------------- recalibrate


def test_recalibrate_defaults_and_database_id():
    rec = page("recalibrate.md")
    assert float(find(r"`--min-change` std \(default ([0-9.]+)\)", rec)) == (
        option_default("recalibrate", "--min-change")
    )
    assert float(find(r"`--tracking-threshold` \(default ([0-9.e-]+) rad\)", rec)) == (
        option_default("recalibrate", "--tracking-threshold")
    )
    app_id = find(r"`PRAGMA application_id` (0x[0-9A-Fa-f]+)", rec)
    assert int(app_id, 16) == constant("calib/history.py", "APPLICATION_ID")


# --------------------------------------------------------------------------- logs


def test_input_limits_quoted_in_logs_md():
    from calib.io import limits
    from calib.safefile import MAX_YAML_BYTES

    logs = page("logs.md")
    assert find(r"logs up to (\d+) GiB", logs) == "1" and limits.MAX_LOG_BYTES == 1 << 30
    rows = float(find(r"and ([0-9.]+) M samples", logs)) * 1e6
    assert rows == limits.MAX_ROWS
    assert find(r"parameter, mapping and `metadata.yaml` files up to (\d+) MiB", logs) == "1"
    assert MAX_YAML_BYTES == 1 << 20
    line = int(find(r"a line over ([0-9 ]+) characters", logs).replace(" ", ""))
    assert line == limits.MAX_LINE
    lo, hi = re.search(r"sample rate outside (\d+) Hz-(\d+) kHz", logs).groups()
    assert (float(lo), float(hi) * 1e3) == (limits.MIN_RATE_HZ, limits.MAX_RATE_HZ)
