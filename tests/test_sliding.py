"""Stick-slip per window from the encoders (calib/estimators/sliding.py).

Checked against the simulator's true speed: a window whose true speed never stalls
and varies by less than 10 % (rms) is steady, one where it stalls is stick-slip.
"""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimators.sliding import RESID_MAX, stick_slip
from calib.model.params import load_params
from calib.sim.mismatch import Mismatch, operation_log
from tests.conftest import DATASETS


def _windows(case: Mismatch, seed: int):
    table1 = load_params(DATASETS / "params" / "paper-table1.yaml")
    res = operation_log(case, table1, seed)
    chk = stick_slip(res.run, table1.plant.N, table1.plant.N_beta)
    v = np.abs(res.truth["theta_dot_true"].to_numpy())
    n = v.size // chk.window
    vw = v[: n * chk.window].reshape(n, chk.window)
    mean = vw.mean(axis=1)
    slow = (mean > 0.001) & (mean < 0.006)
    stalled = (vw < 1e-6).any(axis=1)
    steady = ~stalled & (vw.std(axis=1) < 0.10 * np.maximum(mean, 1e-12))
    return chk.resid_rms[:n], slow & steady, slow & stalled


@pytest.mark.parametrize("seed", [1, 2])
def test_steady_windows_pass_and_stalls_are_caught(seed):
    rms, steady, stalled = _windows(Mismatch(), seed)
    assert steady.sum() >= 20 and stalled.sum() >= 5
    # no steady slow window is dropped; most stalling ones are (the rest are onsets
    # within the estimator's stop guard)
    assert np.all(rms[steady] <= RESID_MAX)
    assert np.mean(rms[stalled] > RESID_MAX) >= 0.7


def test_a_stick_slip_controller_is_caught():
    """Link encoder in the position loop: slow sliding chatters (docs/model.md)."""
    case = Mismatch("stick-slip", velocity_source="worm", position_source="link", link_counts=20000)
    rms, steady, stalled = _windows(case, 1)
    assert stalled.sum() > 5 * max(steady.sum(), 1)
    assert np.mean(rms[stalled] > RESID_MAX) >= 0.9
