"""Shared fixtures: runs are cached per session, the kernel compiles once."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.model.params import ParameterFile, PlantParams
from calib.sim.config import SimConfig
from calib.sim.profiles import eq21
from calib.sim.simulate import SimResult, simulate

#: the shipped example logs and parameter files
DATASETS = Path(__file__).resolve().parents[1] / "datasets"


@pytest.fixture(scope="session")
def table1() -> ParameterFile:
    return ParameterFile()


@pytest.fixture(scope="session")
def fig7(table1: ParameterFile) -> SimResult:
    """The paper's Fig 7 run: eq (21), Table 1 plant = controller, real sensors."""
    return simulate(PlantParams(), table1, eq21, duration=30.0, config=SimConfig(), seed=1)


def moving(result: SimResult, speed: float = 1e-3) -> np.ndarray:
    """Samples where the link moves faster than ``speed`` (rad/s)."""
    return np.abs(result.truth["theta_dot_true"].to_numpy()) > speed
