"""Simulator settings that are not controller parameters: rig, mesh and sensors."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SimConfig:
    """Rig, mesh and sensor model of the simulator (SI units).

    Attributes:
        substeps: plant steps per control period (20 at 600 Hz = 12 kHz).
        k_tooth: mesh tooth stiffness, N m/rad at the link; its compliance and
            the plant file's ``end_float_compliance`` deflect the link
            quasi-statically under the user's torque.
        t_current: time constant of the motors' current loop, s.
        link_counts, worm_counts: encoder counts per revolution (link, worm shaft).
        tau_u_range, tau_m_range: full scale (+-) of the 12-bit torque channels, N m.
        tau_u_sigma, tau_m_sigma: white noise on those channels, N m (1 sigma).
        adc_bits: resolution of the analogue channels and the DAC.
        single_worm: alpha worm only (no beta worm, no follower).
        quantize: apply encoder/ADC/DAC quantization and noise (off for
            model-checking tests only).
        theta0: initial link angle, rad.
    """

    substeps: int = 20
    k_tooth: float = 1.0e5
    t_current: float = 1.0e-3
    link_counts: int = 20000
    worm_counts: int = 2000
    tau_u_range: float = 10.0
    tau_u_sigma: float = 0.01
    tau_m_range: float = 0.5
    tau_m_sigma: float = 3.0e-4
    adc_bits: int = 12
    single_worm: bool = False
    quantize: bool = True
    theta0: float = 0.0

    @property
    def res_link(self) -> float:
        """Link encoder resolution, rad/count."""
        return 2.0 * math.pi / self.link_counts

    @property
    def res_worm(self) -> float:
        """Worm encoder resolution at the worm shaft, rad/count."""
        return 2.0 * math.pi / self.worm_counts


@dataclass(frozen=True)
class ControlExtras:
    """Controller settings beyond docs/data.md's required keys (optional file keys).

    Read from ``controller.<name>`` when present in the parameter file.
    """

    #: N m of measured tau_u below which the joint holds: 5 sigma of the channel's
    #: noise, so that noise alone never unwinds a worm
    deadband: float = 0.05
    velocity_source: str = "worm"  # "worm" (encoders / N) or "link"
    #: the PID's position error from the "link" encoder (the paper's) or the "worm"
    #: encoders / N; the link encoder's count makes slow sliding stick-slip
    position_source: str = "link"
    velocity_cutoff_hz: float = 40.0  # first-order low-pass on the backward difference
    accel_cutoff_hz: float = 10.0  # low-pass on the demand acceleration
    integral_limit: float = 0.01  # rad s, clamp on each direction's integral of e
    #: link acceleration demand limit, rad/s^2; 0 = half of what the follower can
    #: carry, follower_torque / (J_follower N) (docs/model.md, "Follower torque")
    accel_limit: float = 0.0
    #: slew rate at which a worm's torque rises to the follower torque, N m/s
    follower_slew: float = 3.0

    @classmethod
    def from_extra(cls, extra: dict) -> ControlExtras:
        names = {f for f in cls.__dataclass_fields__}
        return cls(**{k: v for k, v in extra.items() if k in names})
