"""``calibration.covariance`` in the parameter file (issue 17 item 2): the packed form
and the one-line errors of a malformed entry."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli.main import app
from calib.model.covariance import file_covariance, pack, unpack
from calib.model.params import ParameterFile

runner = CliRunner()


def test_lower_triangle_row_major():
    cov = np.array([[4.0, 1.0, 0.5], [1.0, 9.0, -2.0], [0.5, -2.0, 16.0]])
    packed = pack(cov, ["J_alpha", "J_beta", "C_alpha"])
    assert packed == {"names": ["J_alpha", "J_beta", "C_alpha"],
                      "values": [4.0, 1.0, 9.0, 0.5, -2.0, 16.0]}  # fmt: skip
    back, names = unpack(packed)
    np.testing.assert_array_equal(back, cov)
    assert names == ["J_alpha", "J_beta", "C_alpha"]


def test_a_std_without_covariance_enters_with_its_variance():
    pf = ParameterFile(calibration={
        "covariance": {"names": ["J_alpha", "J_beta"], "values": [4.0, 1.0, 9.0]},
        "std": {"J_alpha": 2.0, "J_beta": 3.0, "backlash": 0.5},
    })  # fmt: skip
    cov, names = file_covariance(pf)
    assert names == ["J_alpha", "J_beta", "backlash"]
    np.testing.assert_array_equal(cov, [[4.0, 1.0, 0.0], [1.0, 9.0, 0.0], [0.0, 0.0, 0.25]])
    assert file_covariance(ParameterFile()) == (None, [])


@pytest.mark.parametrize(("raw", "text"), [
    ({"names": ["J_alpha"]}, "exactly 'names' and 'values'"),
    ({"names": ["J_alpha", "nope"], "values": [1, 0, 1]}, "unknown parameter 'nope'"),
    ({"names": ["J_alpha", "J_alpha"], "values": [1, 0, 1]}, "appears twice"),
    ({"names": ["J_alpha", "J_beta"], "values": [1, 0]}, "must be 3 numbers"),
    ({"names": ["J_alpha"], "values": ["x"]}, "must be numbers"),
    ({"names": ["J_alpha"], "values": [float("nan")]}, "must be finite"),
    ({"names": ["J_alpha"], "values": [0.0]}, "a variance is not > 0"),
])  # fmt: skip
def test_malformed_entries_are_one_line(raw, text):
    with pytest.raises(ValueError) as err:
        unpack(raw)
    assert text in str(err.value) and "\n" not in str(err.value)


def test_validate_refuses_a_malformed_covariance_with_one_line(tmp_path):
    from tests.conftest import DATASETS

    bad = tmp_path / "bad.yaml"
    text = (DATASETS / "params" / "worn-truth.yaml").read_text()
    assert text.rstrip().endswith("    calibration:\n      note: truth of the simulated worn "
                                  "joint (calib.sim.examples)")  # fmt: skip
    bad.write_text(text.rstrip() + "\n      covariance:\n"
                   "        names: [J_alpha]\n        values: [-1.0]\n")  # fmt: skip
    res = runner.invoke(app, ["validate", str(bad), "--draws", "1"])
    assert res.exit_code == 2, res.output
    assert "bad.yaml: calibration.covariance.values: a variance is not > 0" in res.output
