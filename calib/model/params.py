"""The joint's parameter set and the docs/data.md controller parameter file.

The file is YAML in the ROS 2 parameter-file layout::

    <node>:
      ros__parameters:
        plant: {...}        # SI values, docs/model.md names
        controller: {...}
        calibration: {...}  # optional on input

:func:`load_params` validates every required key and rejects non-physical
values with a one-line :class:`ParameterFileError` naming the file and the key.
:func:`save_params` writes atomically (temporary file in the same folder,
then ``os.replace``).
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from calib.atomic import atomic_write_text
from calib.model.ros2 import ros2_clean

DEFAULT_NODE = "dual_worm_joint"


class ParameterFileError(ValueError):
    """A parameter file that cannot be used. The message is one line."""


@dataclass(frozen=True)
class PlantParams:
    """Plant parameters (SI), names as in docs/model.md / docs/data.md.

    Inertias in kg m^2, dampings in N m s/rad, radii in m, ``gamma`` in rad,
    friction coefficients dimensionless, ``epsilon`` in m/s, ``backlash`` in
    rad at the link, ``end_float_compliance`` in rad/(N m) at the link,
    ``link_compliance`` in m of tool-tip travel per N at the tip.
    """

    J_theta: float = 0.062833
    J_alpha: float = 0.002855
    J_beta: float = 0.002855
    C_theta: float = 0.005
    C_alpha: float = 0.001
    C_beta: float = 0.001
    r_theta: float = 0.025
    r_alpha: float = 0.0065
    r_beta: float = 0.0065
    gamma: float = 0.05236
    mu_s_alpha: float = 0.12
    mu_s_beta: float = 0.16
    mu_d_alpha: float = 0.10
    mu_d_beta: float = 0.14
    epsilon: float = 0.001
    backlash: float = 0.0
    end_float_compliance: float = 0.0
    link_compliance: float = 0.0

    @property
    def N(self) -> float:
        """Reduction ratio r_theta / (r_alpha tan gamma) (alpha worm; 73.39 for Table 1)."""
        return self.r_theta / (self.r_alpha * math.tan(self.gamma))

    @property
    def N_beta(self) -> float:
        """Reduction ratio of the beta worm."""
        return self.r_theta / (self.r_beta * math.tan(self.gamma))

    def with_values(self, **values: float) -> PlantParams:
        """A copy with some values replaced."""
        return replace(self, **values)

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


PLANT_KEYS: tuple[str, ...] = tuple(f.name for f in fields(PlantParams))


@dataclass(frozen=True)
class Gains:
    """PID gains of one control direction (eqs 18/20; ``Kd`` is the paper's K_v)."""

    Kp: float = 5000.0
    Ki: float = 1000.0
    Kd: float = 100.0


@dataclass(frozen=True)
class ControllerParams:
    """Controller section (docs/data.md). Torques in N m at the worm shaft."""

    rate_hz: float = 600.0
    K_u: float = 0.01
    alpha_unwinding: Gains = field(default_factory=Gains)
    beta_unwinding: Gains = field(default_factory=Gains)
    follower_torque: float = 0.15
    hold_torque: float = 0.02
    torque_limit: float = 0.4
    #: optional keys this project adds (docs/data.md allows more keys)
    extra: dict[str, Any] = field(default_factory=dict)


CONTROLLER_KEYS: tuple[str, ...] = (
    "rate_hz",
    "K_u",
    "alpha_unwinding",
    "beta_unwinding",
    "follower_torque",
    "hold_torque",
    "torque_limit",
)


@dataclass
class ParameterFile:
    """A whole parameter file: plant, controller, calibration and the node name."""

    plant: PlantParams = field(default_factory=PlantParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    calibration: dict[str, Any] = field(default_factory=dict)
    node: str = DEFAULT_NODE
    #: extra plant keys found in the file, kept on save
    plant_extra: dict[str, Any] = field(default_factory=dict)

    def to_yaml_dict(self) -> dict[str, Any]:
        plant: dict[str, Any] = self.plant.as_dict()
        plant.update(self.plant_extra)
        c = self.controller
        controller: dict[str, Any] = {
            "rate_hz": float(c.rate_hz),
            "K_u": float(c.K_u),
            "alpha_unwinding": {k: float(v) for k, v in asdict(c.alpha_unwinding).items()},
            "beta_unwinding": {k: float(v) for k, v in asdict(c.beta_unwinding).items()},
            "follower_torque": float(c.follower_torque),
            "hold_torque": float(c.hold_torque),
            "torque_limit": float(c.torque_limit),
        }
        controller.update(c.extra)
        params: dict[str, Any] = {"plant": plant, "controller": controller}
        if self.calibration:
            params["calibration"] = self.calibration
        # rcl refuses empty sequences and reads null as a string: leave those keys out
        return {self.node: {"ros__parameters": ros2_clean(params)}}


def _number(path: Path, where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterFileError(f"{path}: {where}: not a number ({value!r})")
    out = float(value)
    if not math.isfinite(out):
        raise ParameterFileError(f"{path}: {where}: not finite ({value!r})")
    return out


def _check_plant(path: Path, p: PlantParams) -> None:
    positive = ("J_theta", "J_alpha", "J_beta", "r_theta", "r_alpha", "r_beta", "epsilon")
    for key in positive:
        if getattr(p, key) <= 0.0:
            raise ParameterFileError(f"{path}: plant.{key}: must be > 0 (got {getattr(p, key)})")
    nonneg = (
        "C_theta", "C_alpha", "C_beta", "mu_d_alpha", "mu_d_beta",
        "backlash", "end_float_compliance", "link_compliance",
    )  # fmt: skip
    for key in nonneg:
        if getattr(p, key) < 0.0:
            raise ParameterFileError(f"{path}: plant.{key}: must be >= 0 (got {getattr(p, key)})")
    if not 0.0 < p.gamma < math.pi / 4:
        raise ParameterFileError(f"{path}: plant.gamma: lead angle must be in (0, pi/4) rad")
    for worm in ("alpha", "beta"):
        mu_s, mu_d = getattr(p, f"mu_s_{worm}"), getattr(p, f"mu_d_{worm}")
        if mu_s < mu_d:
            raise ParameterFileError(
                f"{path}: plant.mu_s_{worm}: static friction {mu_s} is below dynamic {mu_d}"
            )
        if mu_s >= 1.0:
            raise ParameterFileError(f"{path}: plant.mu_s_{worm}: must be < 1 (got {mu_s})")


def plant_from_mapping(path: Path, plant: Any) -> tuple[PlantParams, dict[str, Any]]:
    """Validate a ``plant`` mapping; return the typed set and any extra keys."""
    if not isinstance(plant, dict):
        raise ParameterFileError(f"{path}: plant: missing or not a mapping")
    values = {}
    for key in PLANT_KEYS:
        if key not in plant:
            raise ParameterFileError(f"{path}: plant.{key}: missing key")
        values[key] = _number(path, f"plant.{key}", plant[key])
    params = PlantParams(**values)
    _check_plant(path, params)
    extra = {k: v for k, v in plant.items() if k not in PLANT_KEYS}
    return params, extra


def _gains(path: Path, where: str, raw: Any) -> Gains:
    if not isinstance(raw, dict):
        raise ParameterFileError(f"{path}: {where}: missing or not a mapping of Kp, Ki, Kd")
    vals = {}
    for key in ("Kp", "Ki", "Kd"):
        if key not in raw:
            raise ParameterFileError(f"{path}: {where}.{key}: missing key")
        vals[key] = _number(path, f"{where}.{key}", raw[key])
        if vals[key] < 0.0:
            raise ParameterFileError(f"{path}: {where}.{key}: must be >= 0")
    return Gains(**vals)


def controller_from_mapping(path: Path, raw: Any) -> ControllerParams:
    """Validate a ``controller`` mapping."""
    if not isinstance(raw, dict):
        raise ParameterFileError(f"{path}: controller: missing or not a mapping")
    for key in CONTROLLER_KEYS:
        if key not in raw:
            raise ParameterFileError(f"{path}: controller.{key}: missing key")
    scal = {
        k: _number(path, f"controller.{k}", raw[k])
        for k in ("rate_hz", "K_u", "follower_torque", "hold_torque", "torque_limit")
    }
    for k in ("rate_hz", "K_u", "torque_limit"):
        if scal[k] <= 0.0:
            raise ParameterFileError(f"{path}: controller.{k}: must be > 0 (got {scal[k]})")
    for k in ("follower_torque", "hold_torque"):
        if not 0.0 <= scal[k] <= scal["torque_limit"]:
            raise ParameterFileError(
                f"{path}: controller.{k}: must be in [0, torque_limit] (got {scal[k]})"
            )
    extra = {k: v for k, v in raw.items() if k not in CONTROLLER_KEYS}
    return ControllerParams(
        alpha_unwinding=_gains(path, "controller.alpha_unwinding", raw["alpha_unwinding"]),
        beta_unwinding=_gains(path, "controller.beta_unwinding", raw["beta_unwinding"]),
        extra=extra,
        **scal,
    )


def _nodes(path: Path, doc: Any, prefix: tuple[str, ...] = ()) -> list[tuple[str, Any]]:
    """(node name, body) of every ``...: ros__parameters:`` in the document.

    ROS 2 accepts a node under namespaces, as one key (``/ns/node:``) or nested
    (``ns: node:``); both come back as ``/ns/node`` (a node without a namespace as
    its bare name).
    """
    out = []
    for key, body in doc.items():
        parts = (*prefix, *[p for p in str(key).split("/") if p])
        if isinstance(body, dict) and "ros__parameters" in body:
            out.append(("/" + "/".join(parts) if len(parts) > 1 else parts[-1], body))
        elif isinstance(body, dict) and body:
            out.extend(_nodes(path, body, parts))
        else:
            name = "/".join(parts)
            raise ParameterFileError(f"{path}: {name}.ros__parameters: missing key")
    return out


def _node_matches(found: str, expected: str) -> bool:
    """``expected`` names ``found``: exactly, or by its last part in any namespace."""
    if found.strip("/") == expected.strip("/"):
        return True
    return "/" not in expected and found.rsplit("/", 1)[-1] == expected


def params_from_yaml_dict(path: Path, doc: Any, node: str | None = None) -> ParameterFile:
    """Validate a parsed YAML document. ``node`` None accepts any single node name."""
    if not isinstance(doc, dict) or not doc:
        raise ParameterFileError(f"{path}: file: not a ROS 2 parameter file (no node mapping)")
    nodes = _nodes(path, doc)
    if node is None:
        if len(nodes) != 1:
            raise ParameterFileError(
                f"{path}: file: expected one node, found {sorted(n for n, _ in nodes)}"
            )
        chosen = nodes
    else:
        chosen = [(n, b) for n, b in nodes if _node_matches(n, node)]
        if len(chosen) != 1:
            what = "unknown node name" if not chosen else "more than one node named so"
            raise ParameterFileError(f"{path}: {nodes[0][0]}: {what} (expected {node!r})")
    node, body = chosen[0]
    params = body["ros__parameters"]
    if not isinstance(params, dict):
        raise ParameterFileError(f"{path}: {node}.ros__parameters: not a mapping")
    plant, plant_extra = plant_from_mapping(path, params.get("plant"))
    controller = controller_from_mapping(path, params.get("controller"))
    calibration = params.get("calibration") or {}
    if not isinstance(calibration, dict):
        raise ParameterFileError(f"{path}: calibration: not a mapping")
    return ParameterFile(plant, controller, dict(calibration), node, plant_extra)


def load_params(path: str | os.PathLike[str], node: str | None = DEFAULT_NODE) -> ParameterFile:
    """Read and validate a docs/data.md parameter file.

    Args:
        path: the YAML file.
        node: the expected top-level node name; ``None`` accepts any single node.

    Raises:
        ParameterFileError: one line naming the file, the key and the problem.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParameterFileError(f"{p}: file: not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterFileError(f"{p}: file: cannot read ({exc})") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "invalid YAML"
        raise ParameterFileError(f"{p}: file: invalid YAML ({first})") from None
    return params_from_yaml_dict(p, doc, node)


def dump_params(pf: ParameterFile) -> str:
    """The YAML text of a parameter file (key order as in docs/data.md)."""
    return yaml.safe_dump(pf.to_yaml_dict(), sort_keys=False, default_flow_style=False)


def save_params(pf: ParameterFile, path: str | os.PathLike[str]) -> None:
    """Write a parameter file atomically (docs/data.md layout)."""
    atomic_write_text(path, dump_params(pf))
