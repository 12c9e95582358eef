"""The shipped Table 1/2 parameter file, save/load round trips, atomic writes and
every ParameterFileError case of calib.model.params."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import yaml

from calib.model import params as params_mod
from calib.model.params import (
    DEFAULT_NODE,
    ParameterFile,
    ParameterFileError,
    PlantParams,
    load_params,
    save_params,
)
from calib.model.ros2 import ros2_problems

SHIPPED = Path(__file__).resolve().parents[1] / "datasets" / "params" / "paper-table1.yaml"

# docs/model.md, Table 1 (plus the rigid-mesh zeros of docs/data.md's layout), typed in here
# independently of the PlantParams defaults.
TABLE1_PLANT = {
    "J_theta": 0.062833,
    "J_alpha": 0.002855,
    "J_beta": 0.002855,
    "C_theta": 0.005,
    "C_alpha": 0.001,
    "C_beta": 0.001,
    "r_theta": 0.025,
    "r_alpha": 0.0065,
    "r_beta": 0.0065,
    "gamma": 0.05236,
    "mu_s_alpha": 0.12,
    "mu_s_beta": 0.16,
    "mu_d_alpha": 0.10,
    "mu_d_beta": 0.14,
    "epsilon": 0.001,
    "backlash": 0.0,
    "end_float_compliance": 0.0,
    "link_compliance": 0.0,
}
# docs/model.md Table 2 gains (both directions) and the controller values of the brief.
TABLE2_GAINS = {"Kp": 5000.0, "Ki": 1000.0, "Kd": 100.0}
CONTROLLER = {
    "rate_hz": 600.0,
    "K_u": 0.01,
    "follower_torque": 0.15,
    "hold_torque": 0.02,
    "torque_limit": 0.4,
}


def shipped_doc() -> dict[str, Any]:
    """The shipped file as a plain YAML dict (a fresh copy each call)."""
    return yaml.safe_load(SHIPPED.read_text(encoding="utf-8"))


def ros_params(doc: dict[str, Any], node: str = DEFAULT_NODE) -> dict[str, Any]:
    return doc[node]["ros__parameters"]


def write_doc(path: Path, doc: Any) -> Path:
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


def assert_one_line_error(exc: pytest.ExceptionInfo[ParameterFileError], path: Path, *parts: str):
    msg = str(exc.value)
    assert "\n" not in msg, msg
    assert str(path) in msg, msg
    for part in parts:
        assert part in msg, msg


# --------------------------------------------------------------------------- shipped file


def test_shipped_file_loads_with_table_values() -> None:
    pf = load_params(SHIPPED)
    assert pf.node == DEFAULT_NODE
    plant = pf.plant.as_dict()
    assert set(plant) == set(TABLE1_PLANT)
    for key, value in TABLE1_PLANT.items():
        # exact: the file holds the table's decimal literals, which parse to the same doubles
        assert plant[key] == value, key
    assert pf.plant_extra == {}
    c = pf.controller
    for key, value in CONTROLLER.items():
        # exact: same decimal literals as above
        assert getattr(c, key) == value, key
    for direction in (c.alpha_unwinding, c.beta_unwinding):
        for key, value in TABLE2_GAINS.items():
            # exact: small integers are exact doubles
            assert getattr(direction, key) == value, key
    assert c.extra == {}


def test_shipped_file_matches_plant_defaults() -> None:
    # the code's defaults are Table 1 too; exact for the same reason as above
    assert load_params(SHIPPED).plant == PlantParams()


def test_shipped_file_calibration_block_and_comment() -> None:
    pf = load_params(SHIPPED)
    cal = pf.calibration
    assert isinstance(cal["created"], str) and cal["created"]
    assert cal["tool_version"] == "0.1.0"
    # never calibrated: no logs, std or updates, and no empty sequence for rcl
    for key in ("logs", "logs_sha256", "std", "updated"):
        assert key not in cal
    assert ros2_problems(SHIPPED.read_text(encoding="utf-8")) == []
    first = SHIPPED.read_text(encoding="utf-8").splitlines()[0]
    assert first.startswith("#") and "Table 1" in first and "Table 2" in first


def test_shipped_reduction_ratio() -> None:
    # 4 significant figures as docs/model.md prints N = 73.39
    assert load_params(SHIPPED).plant.N == pytest.approx(73.39, abs=0.005)


# --------------------------------------------------------------------------- round trip


def calibrated_file() -> ParameterFile:
    """The shipped file with a full calibration block and extra keys everywhere."""
    pf = load_params(SHIPPED)
    pf.plant = pf.plant.with_values(mu_s_alpha=0.1234567890123, J_theta=0.07)
    pf.plant_extra = {"mu_s_alpha_temperature_coeff": -1.5e-4, "note": "rig j1"}
    pf.controller = replace(
        pf.controller, extra={"velocity_filter_hz": 40.0, "observer": {"kind": "kalman"}}
    )
    pf.calibration = {
        "created": "2026-12-13T10:00:00Z",
        "tool_version": "0.1.0",
        "logs": ["runs/2026-12-13/run1.mcap", "runs/2026-12-13/run2.csv.gz"],
        "logs_sha256": ["ab" * 32, "cd" * 32],
        "std": {"mu_s_alpha": 0.0012, "J_theta": 0.004},
        "updated": ["mu_s_alpha", "J_theta"],
        "validation": {"passed": True, "max_tracking_error_rad": 0.0009},
        "not_identified": {"epsilon": "no slow motion in the logs"},
    }
    return pf


def test_round_trip_equality(tmp_path: Path) -> None:
    pf = calibrated_file()
    out = tmp_path / "params.yaml"
    save_params(pf, out)
    back = load_params(out)
    # exact: YAML float repr round-trips doubles
    assert back == pf
    assert back.to_yaml_dict() == pf.to_yaml_dict()
    assert back.calibration == pf.calibration
    assert back.plant_extra == pf.plant_extra
    assert back.controller.extra == pf.controller.extra


def test_round_trip_other_node(tmp_path: Path) -> None:
    pf = calibrated_file()
    pf.node = "joint_j2"
    out = tmp_path / "j2.yaml"
    save_params(pf, out)
    assert load_params(out, node="joint_j2") == pf
    assert load_params(out, node=None) == pf


@pytest.mark.parametrize("layout", ["slashed", "nested"])
def test_node_under_namespaces_is_read_and_kept(tmp_path: Path, layout: str) -> None:
    """ROS 2 accepts ``/ns/node: ros__parameters:`` and ``ns: node: ros__parameters:``
    (docs/data.md, "ROS 2 loading rules"); both are the node ``/robot1/arm/dual_worm_joint``,
    found by its name, and written back as one slashed key that rcl reads the same."""
    body = shipped_doc()[DEFAULT_NODE]
    doc = ({"/robot1/arm/dual_worm_joint": body} if layout == "slashed"
           else {"robot1": {"arm": {"dual_worm_joint": body}}})  # fmt: skip
    path = write_doc(tmp_path / "ns.yaml", doc)
    pf = load_params(path)  # default node name, in any namespace
    assert pf.node == "/robot1/arm/dual_worm_joint"
    assert pf.plant == load_params(SHIPPED).plant
    assert load_params(path, node="/robot1/arm/dual_worm_joint") == pf
    out = tmp_path / "back.yaml"
    save_params(pf, out)
    assert load_params(out) == pf
    assert ros2_problems(out.read_text(encoding="utf-8")) == []
    # a namespace with no ros__parameters below it is refused, naming it
    bad = write_doc(tmp_path / "bad.yaml", {"robot1": {"arm": {"dual_worm_joint": {"x": 1}}}})
    with pytest.raises(ParameterFileError, match="ros__parameters"):
        load_params(bad)


def test_round_trip_is_stable_text(tmp_path: Path) -> None:
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    save_params(calibrated_file(), a)
    save_params(load_params(a), b)
    assert a.read_bytes() == b.read_bytes()


def test_round_trip_shipped(tmp_path: Path) -> None:
    out = tmp_path / "copy.yaml"
    save_params(load_params(SHIPPED), out)
    assert load_params(out) == load_params(SHIPPED)


# --------------------------------------------------------------------------- atomic save


def _fail_replace(monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(*args: object, **kwargs: object) -> None:
        raise OSError("rename failed")

    monkeypatch.setattr(params_mod.os, "replace", boom)


def _fail_fsync(monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(*args: object, **kwargs: object) -> None:
        raise OSError("fsync failed")

    monkeypatch.setattr(params_mod.os, "fsync", boom)


def _fail_half_write(monkeypatch: pytest.MonkeyPatch) -> None:
    real_write_text = Path.write_text

    def write_text(self: Path, text: str, *args: Any, **kwargs: Any) -> int:
        real_write_text(self, text[: len(text) // 2], *args, **kwargs)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_text", write_text)


@pytest.mark.parametrize(
    "inject",
    [_fail_replace, _fail_fsync, _fail_half_write],
    ids=["os.replace", "fsync", "half-write"],
)
def test_save_is_atomic(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, inject: Callable[[pytest.MonkeyPatch], None]
) -> None:
    folder = tmp_path / "params"
    folder.mkdir()
    target = folder / "current.yaml"
    save_params(load_params(SHIPPED), target)
    before = target.read_bytes()

    inject(monkeypatch)
    with pytest.raises(OSError):
        save_params(calibrated_file(), target)
    monkeypatch.undo()

    assert target.read_bytes() == before
    assert sorted(p.name for p in folder.iterdir()) == ["current.yaml"]
    assert load_params(target) == load_params(SHIPPED)


def test_save_replaces_existing(tmp_path: Path) -> None:
    target = tmp_path / "current.yaml"
    save_params(load_params(SHIPPED), target)
    save_params(calibrated_file(), target)
    assert load_params(target) == calibrated_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["current.yaml"]


# --------------------------------------------------------------------------- rejections


def _delete(section: str, *keys: str) -> Callable[[dict[str, Any]], None]:
    def edit(doc: dict[str, Any]) -> None:
        d = ros_params(doc)[section]
        for k in keys[:-1]:
            d = d[k]
        del d[keys[-1]]

    return edit


def _set(section: str, value: Any, *keys: str) -> Callable[[dict[str, Any]], None]:
    def edit(doc: dict[str, Any]) -> None:
        d = ros_params(doc)[section]
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value

    return edit


REJECTIONS = [
    ("missing-plant-key", _delete("plant", "mu_s_beta"), "plant.mu_s_beta", "missing"),
    (
        "missing-controller-key",
        _delete("controller", "follower_torque"),
        "controller.follower_torque",
        "missing",
    ),
    (
        "missing-gains-key",
        _delete("controller", "beta_unwinding", "Ki"),
        "controller.beta_unwinding.Ki",
        "missing",
    ),
    ("string-value", _set("plant", "heavy", "J_alpha"), "plant.J_alpha", "not a number"),
    ("numeric-string", _set("plant", "0.005", "C_theta"), "plant.C_theta", "not a number"),
    ("boolean-value", _set("plant", True, "C_beta"), "plant.C_beta", "not a number"),
    (
        "boolean-gain",
        _set("controller", False, "alpha_unwinding", "Kd"),
        "alpha_unwinding.Kd",
        "not a number",
    ),
    ("nan", _set("plant", math.nan, "epsilon"), "plant.epsilon", "not finite"),
    ("infinite", _set("controller", math.inf, "rate_hz"), "controller.rate_hz", "not finite"),
    ("negative-inertia", _set("plant", -0.062833, "J_theta"), "plant.J_theta", "> 0"),
    ("zero-radius", _set("plant", 0.0, "r_alpha"), "plant.r_alpha", "> 0"),
    ("mu_s-below-mu_d", _set("plant", 0.09, "mu_s_alpha"), "plant.mu_s_alpha", "below dynamic"),
    ("gamma-zero", _set("plant", 0.0, "gamma"), "plant.gamma", "lead angle"),
    ("gamma-too-large", _set("plant", 0.8, "gamma"), "plant.gamma", "lead angle"),
    ("gamma-negative", _set("plant", -0.05236, "gamma"), "plant.gamma", "lead angle"),
    (
        "negative-follower-torque",
        _set("controller", -0.15, "follower_torque"),
        "controller.follower_torque",
        "[0, torque_limit]",
    ),
    (
        "follower-above-limit",
        _set("controller", 0.5, "follower_torque"),
        "controller.follower_torque",
        "[0, torque_limit]",
    ),
]


@pytest.mark.parametrize(
    ("edit", "key", "reason"), [r[1:] for r in REJECTIONS], ids=[r[0] for r in REJECTIONS]
)
def test_rejects_bad_value(
    tmp_path: Path, edit: Callable[[dict[str, Any]], None], key: str, reason: str
) -> None:
    doc = shipped_doc()
    edit(doc)
    path = write_doc(tmp_path / "bad.yaml", doc)
    with pytest.raises(ParameterFileError) as exc:
        load_params(path)
    assert_one_line_error(exc, path, key, reason)


def test_rejects_unknown_node(tmp_path: Path) -> None:
    doc = shipped_doc()
    path = write_doc(tmp_path / "other.yaml", {"other_node": doc[DEFAULT_NODE]})
    with pytest.raises(ParameterFileError) as exc:
        load_params(path)  # default node: dual_worm_joint
    assert_one_line_error(exc, path, "other_node", "unknown node name", DEFAULT_NODE)
    # with node=None any single node is accepted
    assert load_params(path, node=None).node == "other_node"


def test_rejects_invalid_yaml(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text(
        "dual_worm_joint:\n  ros__parameters:\n    plant: {J_theta: [0.06\n", encoding="utf-8"
    )
    with pytest.raises(ParameterFileError) as exc:
        load_params(path)
    assert_one_line_error(exc, path, ": file:", "invalid YAML")


def test_rejects_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.yaml"
    with pytest.raises(ParameterFileError) as exc:
        load_params(path)
    assert_one_line_error(exc, path, ": file:", "not found")


def test_parameter_file_error_is_value_error() -> None:
    assert issubclass(ParameterFileError, ValueError)


def test_table1_ships_inside_the_package() -> None:
    """An installed wheel has no datasets/ folder: the default file is package data,
    byte for byte the shipped datasets/params/paper-table1.yaml."""
    from calib.cli.simulate import DEFAULT_PARAMS

    assert "datasets" not in DEFAULT_PARAMS.parts
    assert DEFAULT_PARAMS.read_bytes() == SHIPPED.read_bytes()


def test_calibrate_node_picks_one_of_several_nodes(tmp_path: Path) -> None:
    """``--node``: a file holding several nodes is read by the one named (issue 15)."""
    from calib.jobs.calibrate import CalibrationInputError, load_current

    body = shipped_doc()[DEFAULT_NODE]
    # two copies: one object twice would be dumped as an anchor and an alias (refused)
    two = {"/robot1/dual_worm_joint": body, "other": copy.deepcopy(body)}
    path = write_doc(tmp_path / "two.yaml", two)
    with pytest.raises(CalibrationInputError, match="expected one node"):
        load_current(path, None)
    current, _ = load_current(path, None, node="dual_worm_joint")
    assert current.node == "/robot1/dual_worm_joint"
    with pytest.raises(CalibrationInputError, match="unknown node name"):
        load_current(path, None, node="joint_9")
