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
from calib.safefile import MAX_YAML_BYTES, UnsafeFileError, read_bounded
from calib.strict_yaml import strict_load

DEFAULT_NODE = "dual_worm_joint"


class ParameterFileError(ValueError):
    """A parameter file that cannot be used. The message is one line, cut to 400 characters."""

    def __init__(self, message: str) -> None:
        line = " ".join(str(message)[:2000].split())
        super().__init__(line if len(line) <= 400 else line[:397] + "...")


#: ``controller.rate_hz``, Hz: the plausible control rates (docs/data.md; the logs'
#: sample-rate range, calib.io.limits). 1e9 would make the simulator allocate 210 GiB.
RATE_HZ_RANGE = (1.0, 100_000.0)


@dataclass(frozen=True)
class Range:
    """A closed numeric range ``[lo, hi]`` (``(lo, hi]`` when ``lo_open``)."""

    lo: float
    hi: float
    lo_open: bool = False

    def text(self) -> str:
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]"

    def holds(self, x: float) -> bool:
        return (self.lo < x if self.lo_open else self.lo <= x) and x <= self.hi


#: Optional controller keys (docs/data.md, "Optional controller keys"; read by the
#: simulator's ``ControlExtras``): a numeric range, or the words allowed.
OPTIONAL_CONTROLLER: dict[str, Range | tuple[str, ...]] = {
    "deadband": Range(0.0, 1000.0),  # N m of tau_u: the channel's plausible range
    "velocity_source": ("worm", "link"),
    "position_source": ("link", "worm"),
    "velocity_cutoff_hz": Range(0.0, RATE_HZ_RANGE[1]),  # 0: no low-pass
    "accel_cutoff_hz": Range(0.0, RATE_HZ_RANGE[1]),
    "integral_limit": Range(0.0, 1000.0),  # rad s
    "accel_limit": Range(0.0, 1e6),  # rad/s^2; 0: from follower_torque
    "follower_slew": Range(0.0, 1e6, lo_open=True),  # N m/s
}

#: Largest ``calibration.std`` entry (every plant value is below 1 in SI).
MAX_STD = 1000.0


@dataclass(frozen=True)
class PlantParams:
    """Plant parameters (SI), names as in docs/model.md / docs/data.md; each key's unit
    is ``PLANT_UNITS`` (``backlash`` at the link, ``end_float_compliance`` at the link,
    ``link_compliance`` in m of tool-tip travel per N at the tip).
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

#: each plant key's SI unit (``-``: dimensionless), as docs/data.md lists them: the one
#: table (the estimators' ``Parameter`` records and the report's parameter table read it)
PLANT_UNITS: dict[str, str] = {
    "J_theta": "kg m^2",
    "J_alpha": "kg m^2",
    "J_beta": "kg m^2",
    "C_theta": "N m s/rad",
    "C_alpha": "N m s/rad",
    "C_beta": "N m s/rad",
    "r_theta": "m",
    "r_alpha": "m",
    "r_beta": "m",
    "gamma": "rad",
    "mu_s_alpha": "-",
    "mu_s_beta": "-",
    "mu_d_alpha": "-",
    "mu_d_beta": "-",
    "epsilon": "m/s",
    "backlash": "rad",
    "end_float_compliance": "rad/(N m)",
    "link_compliance": "m/N",
}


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
        shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:56] + "..."
        raise ParameterFileError(f"{path}: {where}: not a number ({shown})")
    try:
        out = float(value)
    except OverflowError:
        raise ParameterFileError(f"{path}: {where}: integer beyond the float64 range") from None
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
    lo, hi = RATE_HZ_RANGE
    if not lo <= scal["rate_hz"] <= hi:
        raise ParameterFileError(
            f"{path}: controller.rate_hz: must be in [{lo:g}, {hi:g}] Hz (got {scal['rate_hz']})"
        )
    for k in ("K_u", "torque_limit"):
        if scal[k] <= 0.0:
            raise ParameterFileError(f"{path}: controller.{k}: must be > 0 (got {scal[k]})")
    for k in ("follower_torque", "hold_torque"):
        if not 0.0 <= scal[k] <= scal["torque_limit"]:
            raise ParameterFileError(
                f"{path}: controller.{k}: must be in [0, torque_limit] (got {scal[k]})"
            )
    extra = {k: v for k, v in raw.items() if k not in CONTROLLER_KEYS}
    for k, v in extra.items():
        _check_optional(path, k, v)
    return ControllerParams(
        alpha_unwinding=_gains(path, "controller.alpha_unwinding", raw["alpha_unwinding"]),
        beta_unwinding=_gains(path, "controller.beta_unwinding", raw["beta_unwinding"]),
        extra=extra,
        **scal,
    )


def _check_optional(path: Path, key: str, value: Any) -> None:
    """An optional controller key: its type and range (:data:`OPTIONAL_CONTROLLER`)."""
    spec = OPTIONAL_CONTROLLER.get(key)
    where = f"controller.{key}"
    if spec is None:
        return  # more keys may be added (docs/data.md); they are kept on save
    if isinstance(spec, tuple):
        if value not in spec:
            shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:56] + "..."
            raise ParameterFileError(
                f"{path}: {where}: must be one of {', '.join(spec)} (got {shown})"
            )
        return
    x = _number(path, where, value)
    if not spec.holds(x):
        raise ParameterFileError(f"{path}: {where}: must be in {spec.text()} (got {x})")


def _check_std(path: Path, calibration: dict[str, Any]) -> None:
    """``calibration.std``: a map of key -> a finite std in [0, MAX_STD] (or no value)."""
    std = calibration.get("std")
    if std is None:
        return
    if not isinstance(std, dict):
        raise ParameterFileError(f"{path}: calibration.std: not a mapping")
    for key, value in std.items():
        if value is None:
            continue
        x = _number(path, f"calibration.std.{key}", value)
        if not 0.0 <= x <= MAX_STD:
            raise ParameterFileError(
                f"{path}: calibration.std.{key}: must be in [0, {MAX_STD:g}] (got {x})"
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
    names = [n.strip("/") for n, _ in nodes]
    for n in names:
        if names.count(n) > 1:
            raise ParameterFileError(f"{path}: {n}: node defined twice (as {n!r} and nested)")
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
    _check_std(path, calibration)
    return ParameterFile(plant, controller, dict(calibration), node, plant_extra)


def load_params(path: str | os.PathLike[str], node: str | None = DEFAULT_NODE) -> ParameterFile:
    """Read and validate a docs/data.md parameter file.

    Args:
        path: the YAML file.
        node: the expected top-level node name; ``None`` accepts any single node.

    Only a regular file of at most ``MAX_YAML_BYTES`` (1 MiB) is read; the YAML
    may not hold aliases, anchors, duplicate keys, integers beyond int64 or more
    than 64 levels of nesting (:mod:`calib.strict_yaml`, the ROS 2 rules).

    Raises:
        ParameterFileError: one line naming the file, the key and the problem.
    """
    p = Path(path)
    try:
        text = read_bounded(p, MAX_YAML_BYTES).decode("utf-8")
    except UnsafeFileError as exc:
        reason = "not found" if exc.reason == "no such file" else exc.reason
        raise ParameterFileError(f"{p}: file: {reason}") from None
    except UnicodeDecodeError as exc:
        raise ParameterFileError(f"{p}: file: cannot read ({exc})") from None
    try:
        doc = strict_load(text)
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "invalid YAML"
        raise ParameterFileError(f"{p}: file: invalid YAML ({first})") from None
    return params_from_yaml_dict(p, doc, node)


class _NoAliasDumper(yaml.SafeDumper):
    """Writes a value shared by two keys twice: rcl (and :func:`load_params`) refuse aliases."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def dump_params(pf: ParameterFile) -> str:
    """The YAML text of a parameter file (key order as in docs/data.md), without aliases."""
    return yaml.dump(
        pf.to_yaml_dict(), Dumper=_NoAliasDumper, sort_keys=False, default_flow_style=False
    )


def save_params(pf: ParameterFile, path: str | os.PathLike[str]) -> None:
    """Write a parameter file atomically (docs/data.md layout)."""
    atomic_write_text(path, dump_params(pf))
