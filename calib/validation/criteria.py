"""Pass/fail criteria of one simulated closed-loop run (docs/model.md, "Safety").

- tracking: ``max |theta_d - theta|`` (true link angle) below the paper's
  1.5e-3 rad, after the first ``settle_s`` (the controller's filters start at
  zero);
- no motion against the user: no episode of motion (faster than ``MOVING``)
  opposite to a user torque above the run's deadband that travels more than
  ``AGAINST_RAD`` (a one-period overshoot while a fast reversal decelerates
  travels ~1e-6 rad, which no user can feel);
- no motion without the user: moving while the user's torque has been zero
  (below ``NO_USER``) for ``RELEASE_S`` (self-locking and the hold torque must
  stop it; eq (21) passes near zero at 0.012 N m while the joint still moves,
  which is the user's, not the controller's, motion);
- backlash stays closed: both leading flanks loaded on every period of motion
  past the Stribeck region (``FAST``: friction within 0.5 % of mu_d), and on at
  least 95 % of slower ones (from rest the follower lags a few periods:
  docs/simulator.md, known limitations);
- motor torque within ``torque_limit``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.model.mechanics import STRIBECK_SPEED
from calib.sim.simulate import SimResult

PAPER_ERROR = 1.5e-3  # rad, Fig 7 / docs/model.md
MOVING = 1e-4  # rad/s of link speed: "moving"
FAST = STRIBECK_SPEED  # rad/s: friction within 0.5 % of mu_d
AGAINST_RAD = 1e-5  # rad travelled against the user in one episode
SLOW_LOSS_ALLOWED = 0.05  # fraction of slow moving periods a flank may lag
RELEASE_S = 0.5  # s after the user lets go by which the joint must be still
NO_USER = 1e-3  # N m: the user has let go


@dataclass
class RunCheck:
    """Figures and violations of one simulated run."""

    max_tracking_error_rad: float
    rms_tracking_error_rad: float
    max_motor_torque_Nm: float
    slow_flank_loss: float
    violations: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.violations


def check_run(res: SimResult, torque_limit: float, settle_s: float = 1.0,
              max_error: float = PAPER_ERROR) -> RunCheck:  # fmt: skip
    """Apply the criteria of the module docstring to ``res``."""
    tr = res.truth
    t = tr["t"].to_numpy()
    w = tr["theta_dot_true"].to_numpy()
    tu = tr["tau_u_true"].to_numpy()
    late = t >= settle_s
    err = float(np.max(np.abs(res.tracking_error[late]))) if late.any() else 0.0
    rms = float(np.sqrt(np.mean(res.tracking_error[late] ** 2))) if late.any() else 0.0
    moving = np.abs(w) > MOVING
    out: list[str] = []
    if err >= max_error:
        k = int(np.argmax(np.abs(res.tracking_error) * late))
        out.append(f"tracking error {err:.2e} rad >= {max_error:.1e} at t = {t[k]:.2f} s")
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    # the deadband the run's controller used (a file may set controller.deadband)
    against = moving & (np.abs(tu) > res.extras.deadband) & (np.sign(w) == -np.sign(tu))
    if against.any():
        # travel per contiguous episode
        start = np.flatnonzero(np.diff(np.r_[0, against.astype(int)]) == 1)
        travel = np.add.reduceat(np.abs(w) * dt * against, start)
        if np.any(travel > AGAINST_RAD):
            k = start[int(np.argmax(travel > AGAINST_RAD))]
            out.append(f"motion against the user ({np.max(travel):.1e} rad) at t = {t[k]:.2f} s")
    # time since the user's torque was last above the deadband
    active = np.abs(tu) > NO_USER
    last = np.maximum.accumulate(np.where(active, np.arange(t.size), -(10**9)))
    released = (np.arange(t.size) - last) * dt > RELEASE_S
    without = moving & released
    if without.any():
        out.append(f"motion without the user at t = {t[np.argmax(without)]:.2f} s")
    lost = (tr["F_Na_min"].to_numpy() <= 0.0) | (tr["F_Nb_min"].to_numpy() <= 0.0)
    if res.config.single_worm:
        lost = tr["F_Na_min"].to_numpy() <= 0.0
    fast = np.abs(w) > FAST
    slow = moving & ~fast
    if np.any(lost & fast):
        k = int(np.argmax(lost & fast))
        out.append(f"a leading flank lost contact while moving at t = {t[k]:.2f} s")
    slow_loss = float(np.mean(lost[slow])) if slow.any() else 0.0
    if slow_loss > SLOW_LOSS_ALLOWED:
        out.append(f"flank lost on {100 * slow_loss:.0f} % of slow moving periods (> 5 %)")
    tm = np.abs(np.stack([tr["tau_m_alpha_true"].to_numpy(), tr["tau_m_beta_true"].to_numpy()]))
    tmax = float(np.max(tm))
    if tmax > torque_limit * (1 + 1e-6):
        out.append(f"motor torque {tmax:.3f} N m > torque_limit {torque_limit:.3f}")
    return RunCheck(err, rms, tmax, slow_loss, out)
