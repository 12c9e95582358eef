"""Closed-loop simulation of the rig: builds the kernel's inputs, returns a logged run."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from calib import __version__
from calib.io.run import Run
from calib.model.params import PLANT_KEYS, ControllerParams, ParameterFile, PlantParams
from calib.sim import kernel as kn
from calib.sim.config import ControlExtras, SimConfig
from calib.sim.profiles import Profile, eq21

#: truth columns returned beside the log (true state, not what a rig logs)
TRUTH_COLUMNS = {
    "theta_true": kn.O_THETA,
    "theta_dot_true": kn.O_THETA_DOT,
    "phi_alpha_true": kn.O_PHI_A,
    "phi_beta_true": kn.O_PHI_B,
    "phi_alpha_dot_true": kn.O_PHI_A_DOT,
    "phi_beta_dot_true": kn.O_PHI_B_DOT,
    "tau_u_true": kn.O_TAU_U,
    "tau_m_alpha_true": kn.O_TAU_A,  # actual torque at t_k (current loop state)
    "tau_m_beta_true": kn.O_TAU_B,
    "tau_m_alpha_cmd": kn.O_TAU_A_CMD,  # the controller's command
    "tau_m_beta_cmd": kn.O_TAU_B_CMD,
    "F_Na": kn.O_NA,
    "F_Nb": kn.O_NB,
    "F_Na_min": kn.O_NA_MIN,
    "F_Nb_min": kn.O_NB_MIN,
    "lost_alpha": kn.O_LOST_A,  # 1 if alpha left its leading flank in the period
    "lost_beta": kn.O_LOST_B,
    "mode": kn.O_MODE,
}


@dataclass
class SimResult:
    """A simulated run: what a rig would log, and the truth beside it."""

    run: Run
    truth: pd.DataFrame
    plant: PlantParams
    controller: ParameterFile
    config: SimConfig
    extras: ControlExtras = field(default_factory=ControlExtras)

    @property
    def tracking_error(self) -> NDArray[np.float64]:
        """theta_d - theta with the true link angle (rad)."""
        return self.run.data["theta_d"].to_numpy() - self.truth["theta_true"].to_numpy()

    def max_tracking_error(self, t_min: float = 0.0) -> float:
        """max |theta_d - theta| (rad) over t >= t_min."""
        t = self.run.data["t"].to_numpy()
        return float(np.max(np.abs(self.tracking_error[t >= t_min])))


def plant_vector(p: PlantParams) -> NDArray[np.float64]:
    return np.array([getattr(p, k) for k in PLANT_KEYS], dtype=np.float64)


def controller_vector(
    estimates: PlantParams, c: ControllerParams, extras: ControlExtras
) -> NDArray[np.float64]:
    ctrl = np.zeros(kn.N_CTRL)
    ctrl[kn.K_RATE] = c.rate_hz
    ctrl[kn.K_KU] = c.K_u
    ctrl[kn.K_KP_A : kn.K_KD_A + 1] = (
        c.alpha_unwinding.Kp,
        c.alpha_unwinding.Ki,
        c.alpha_unwinding.Kd,
    )
    ctrl[kn.K_KP_B : kn.K_KD_B + 1] = (
        c.beta_unwinding.Kp,
        c.beta_unwinding.Ki,
        c.beta_unwinding.Kd,
    )
    ctrl[kn.K_TF] = c.follower_torque
    ctrl[kn.K_TH] = c.hold_torque
    ctrl[kn.K_TLIM] = c.torque_limit
    ctrl[kn.K_DEAD] = extras.deadband
    if extras.velocity_source not in ("worm", "link"):
        raise ValueError(
            f"velocity_source must be 'worm' or 'link', not {extras.velocity_source!r}"
        )
    ctrl[kn.K_VEL_SRC] = kn.VEL_LINK if extras.velocity_source == "link" else kn.VEL_WORM
    if extras.position_source not in ("worm", "link"):
        raise ValueError(
            f"position_source must be 'worm' or 'link', not {extras.position_source!r}"
        )
    ctrl[kn.K_POS_SRC] = kn.VEL_LINK if extras.position_source == "link" else kn.VEL_WORM
    ctrl[kn.K_VEL_FC] = extras.velocity_cutoff_hz
    ctrl[kn.K_ACC_FC] = extras.accel_cutoff_hz
    ctrl[kn.K_ILIM] = extras.integral_limit
    a_follow = c.follower_torque / (max(estimates.J_alpha, estimates.J_beta) * estimates.N)
    ctrl[kn.K_SLEW] = extras.follower_slew
    ctrl[kn.K_AMAX] = extras.accel_limit if extras.accel_limit > 0 else 0.5 * a_follow
    return np.concatenate([plant_vector(estimates), ctrl])


def config_vector(cfg: SimConfig) -> NDArray[np.float64]:
    s = np.zeros(kn.N_SIM)
    s[kn.S_SUBSTEPS] = cfg.substeps
    s[kn.S_K_TOOTH] = cfg.k_tooth
    s[kn.S_T_CURRENT] = cfg.t_current
    s[kn.S_RES_LINK] = cfg.res_link
    s[kn.S_RES_WORM] = cfg.res_worm
    s[kn.S_TU_RANGE] = cfg.tau_u_range
    s[kn.S_TU_SIGMA] = cfg.tau_u_sigma
    s[kn.S_TM_RANGE] = cfg.tau_m_range
    s[kn.S_TM_SIGMA] = cfg.tau_m_sigma
    s[kn.S_SINGLE] = 1.0 if cfg.single_worm else 0.0
    s[kn.S_ADC_BITS] = cfg.adc_bits
    s[kn.S_TH0] = cfg.theta0
    s[kn.S_QUANTIZE] = 1.0 if cfg.quantize else 0.0
    return s


def simulate(
    plant: PlantParams,
    controller: ParameterFile,
    profile: Profile = eq21,
    duration: float = 30.0,
    config: SimConfig | None = None,
    seed: int = 0,
    open_loop_torques: NDArray[np.float64] | None = None,
    metadata: dict[str, str] | None = None,
    drift: dict[str, float] | None = None,
) -> SimResult:
    """Run the rig in closed loop (or open loop with given motor torques).

    Args:
        plant: the true plant.
        controller: the controller's parameter file: its ``plant`` section is
            the controller's estimate, its ``controller`` section the gains.
        profile: user torque tau_u(t), N m, t in s from 0.
        duration: simulated time, s.
        config: rig, mesh and sensor model.
        seed: seeds the sensor noise (numpy Generator).
        open_loop_torques: (n, 2) motor torques (N m) per control sample,
            replacing the controller (tests of the plant alone).
        metadata: extra metadata for the log.
        drift: plant keys -> rate of change per second (e.g. a 20 % rise of
            ``mu_d_alpha`` over the run); the log's ``truth.*`` is the plant at
            t = 0 and ``truth_rate.*`` the rates.

    Returns:
        The logged run (docs/data.md channels, metadata with the plant as
        ``truth.*``) and the true state at every control sample.
    """
    cfg = config or SimConfig()
    c = controller.controller
    extras = ControlExtras.from_extra(c.extra)
    n = round(duration * c.rate_hz)
    t = np.arange(n) / c.rate_hz
    t_fine = np.arange(n * cfg.substeps) / (c.rate_hz * cfg.substeps)
    tau_u_fine = np.ascontiguousarray(profile(t_fine), dtype=np.float64)
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((n, 5))
    S = config_vector(cfg)
    cmd = np.zeros((n, 2))
    if open_loop_torques is not None:
        cmd = np.ascontiguousarray(open_loop_torques, dtype=np.float64)
        S[kn.S_OPEN_LOOP] = 1.0
    out = np.zeros((n, kn.N_OUT))
    rate = np.zeros(kn.N_PLANT)
    for key, value in (drift or {}).items():
        if key not in PLANT_KEYS:
            raise ValueError(f"drift of an unknown plant key {key!r}")
        rate[PLANT_KEYS.index(key)] = value
    kn.run_kernel(
        plant_vector(plant),
        rate,
        controller_vector(controller.plant, c, extras),
        S,
        tau_u_fine,
        noise,
        cmd,
        out,
    )
    logged = {
        "t": t,
        "theta": out[:, kn.O_THETA_M],
        "tau_u": out[:, kn.O_TAU_U_M],
        "tau_m_alpha": out[:, kn.O_TAU_A_LOG],
    }
    if not cfg.single_worm:
        logged["tau_m_beta"] = out[:, kn.O_TAU_B_LOG]
    logged["phi_alpha"] = out[:, kn.O_PHI_A_M]
    if not cfg.single_worm:
        logged["phi_beta"] = out[:, kn.O_PHI_B_M]
    logged["theta_d"] = out[:, kn.O_THETA_D]
    meta = {
        "source": "calib simulate",
        "tool_version": __version__,
        "rig": "single-worm" if cfg.single_worm else "dual-worm",
        "rate_hz": repr(float(c.rate_hz)),
        "seed": str(seed),
        "torque_timing": "held",  # the logged torque is the mean over its period
        "link_counts": str(cfg.link_counts),
        "worm_counts": str(cfg.worm_counts),
        "k_tooth": repr(cfg.k_tooth),
    }
    meta.update({f"truth.{k}": repr(v) for k, v in plant.as_dict().items()})
    meta.update({f"truth_rate.{k}": repr(float(v)) for k, v in (drift or {}).items()})
    meta.update(metadata or {})
    truth = pd.DataFrame({name: out[:, col] for name, col in TRUTH_COLUMNS.items()})
    truth.insert(0, "t", t)
    return SimResult(Run(pd.DataFrame(logged), meta), truth, plant, controller, cfg, extras)
