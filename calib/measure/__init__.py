"""Backlash and static deflection (end-float, link/shaft flexibility) from test logs.

- :func:`measure_backlash`: lost motion ``b`` (rad at the link) from a play-operator
  fit of ``theta`` against ``phi/N``, per worm, with the ISO 230-2 style reversal
  value and repeatability (:mod:`calib.measure.backlash`).
- :func:`measure_static`: end-float compliance (rad/(N m)) and play, link/shaft
  flexibility (m/N at the tip), loading and unloading branches, from a step test
  or a force ramp (:mod:`calib.measure.static`).
- :func:`static_test`, :func:`ramp_test`: a static step test, or a continuous
  force ramp, with known truth built from the paper's Table 3
  (:mod:`calib.measure.static_sim`).

Derivations and the rig procedures: ``docs/measurement.md``.
"""

from __future__ import annotations

from calib.measure.backlash import (
    BacklashResult,
    TargetDeviation,
    WormBacklash,
    measure_backlash,
    reversal_profile,
)
from calib.measure.static import StaticResult, measure_static
from calib.measure.static_sim import ramp_test, static_test

__all__ = [
    "BacklashResult",
    "StaticResult",
    "TargetDeviation",
    "WormBacklash",
    "measure_backlash",
    "measure_static",
    "ramp_test",
    "reversal_profile",
    "static_test",
]
