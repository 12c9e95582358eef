"""The documented library API (issue 17 item 6): every name in ``calib.__all__``
resolves to the object of the module that defines it, and ``import calib`` alone
does not import the numerical stack."""

from __future__ import annotations

import subprocess
import sys

import calib


def test_every_public_name_resolves():
    from calib.jobs.calibrate import calibrate
    from calib.model.params import ParameterFile
    from calib.sim.simulate import simulate

    for name in calib.__all__:
        assert getattr(calib, name) is not None, name
    assert calib.calibrate is calibrate and calib.simulate is simulate
    assert calib.ParameterFile is ParameterFile
    assert set(dir(calib)) == set(calib.__all__)


def test_the_result_types_are_public():
    """The types that pass between packages (docs/architecture.md) are in the API."""
    from calib.estimators.api import estimate
    from calib.estimators.fitted import NotFittedError
    from calib.estimators.parameters import Parameter
    from calib.estimators.result import Estimate

    assert estimate.__annotations__["return"] in ("Estimate", Estimate)
    assert calib.Estimate is Estimate and calib.NotFittedError is NotFittedError
    assert issubclass(calib.NotFittedError, AttributeError)
    assert calib.Parameter is Parameter


def test_an_unknown_name_is_an_attribute_error():
    try:
        calib.nope  # noqa: B018
    except AttributeError as exc:
        assert "nope" in str(exc)
    else:
        raise AssertionError("calib.nope resolved")


def test_import_calib_is_cheap():
    code = (
        "import sys, calib; "
        "print(sorted(m for m in ('numba', 'scipy', 'pandas') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
