"""The estimated parameters' records (issue 17 item 6): one ``Parameter`` per plant
key, the estimators' tables views of it."""

from __future__ import annotations

import dataclasses
import math

import pytest

from calib.estimators.parameters import (
    BOUNDS,
    ESTIMATED,
    EXCESS_OVER,
    MAX_REL_STD,
    METHOD_BIAS,
    PARAMETERS,
    PRIOR_REL,
    Parameter,
    parameters,
    prior_std,
)
from calib.model.params import PLANT_KEYS, PLANT_UNITS, ParameterFile, PlantParams


def test_the_tables_are_views_of_the_records():
    assert ESTIMATED == tuple(PARAMETERS)
    assert set(ESTIMATED) <= {f.name for f in dataclasses.fields(PlantParams)}
    for n, p in PARAMETERS.items():
        assert p.name == n and p.lower < p.upper and p.unit
        assert BOUNDS[n] == (p.lower, p.upper) and METHOD_BIAS[n] == p.method_bias
        assert PRIOR_REL[n] == p.prior_rel and MAX_REL_STD.get(n) == p.max_rel_std
        assert math.isnan(p.value) and not p.frozen  # the table holds no file's values
        assert p.unit == PLANT_UNITS[n]  # one unit table, the file's
        assert EXCESS_OVER.get(n) == p.fitted_as_excess_over
    with pytest.raises(dataclasses.FrozenInstanceError):
        PARAMETERS["epsilon"].lower = 0.0  # type: ignore[misc]


def test_a_file_gives_each_record_its_value_and_prior_std():
    pf = ParameterFile()
    got = parameters(pf, frozen=["J_theta"])
    std = prior_std(pf)
    for n, p in got.items():
        assert isinstance(p, Parameter) and p.value == getattr(pf.plant, n)
        assert p.prior_std == std[n] and p.frozen == (n == "J_theta")
    assert got["epsilon"].prior_std == pytest.approx(0.5 * pf.plant.epsilon)


def test_every_plant_key_has_one_unit():
    assert tuple(PLANT_UNITS) == PLANT_KEYS


def test_mu_s_is_fitted_as_its_excess_over_mu_d():
    """The least-squares reparametrisation (mu_s = mu_d + excess >= 0) is the records' data."""
    assert EXCESS_OVER == {"mu_s_alpha": "mu_d_alpha", "mu_s_beta": "mu_d_beta"}
    assert set(EXCESS_OVER.values()) <= set(ESTIMATED)
