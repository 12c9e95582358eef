"""Mapping files: logs that use other column/topic/joint names or other units.

A mapping file (YAML, docs/data.md "CSV") maps canonical channels to what a log
calls them, and converts values to SI::

    t:       {column: time_ms, unit: ms}               # CSV column
    theta:   {column: enc_counts, scale: 0.0003141593}  # value = scale*raw + offset
    tau_u:   {column: handle_force_N, scale: 0.4}       # N at 0.4 m -> N m
    phi_alpha: {topic: /motors, joint: motor_a, field: position, unit: deg}   # ROS 2
    tau_m_alpha: {topic: /motors, joint: motor_a, field: effort}
    tau_u:   {topic: /handle/wrench, field: wrench.torque.z}                  # any message
    theta:   {topic: /enc, field: angle}                                      # JSON MCAP key

Per channel: ``column`` (CSV), or ``topic`` with ``field`` (JSON key, or ROS 2
field path, dotted) and for ``sensor_msgs/msg/JointState`` topics ``joint``
(the name whose index selects ``position``/``velocity``/``effort``);
``scale`` (default 1), ``offset`` (default 0) and ``unit`` (default SI): the
value in SI is ``unit_factor * (scale * raw + offset)``. Channels not named
keep docs/data.md's default names.

Time base of ROS 2 logs: ``t: {field: header.stamp}`` (optionally with the theta
topic, ``t: {topic: /joint_states, field: header.stamp}``) takes each message's
header stamp as its time instead of its receive (log) time, as ``--time header``
does (:func:`with_time`; see :mod:`calib.io._timing`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from calib.io._timing import TIME_BASES
from calib.io.errors import LogError
from calib.io.run import CHANNEL_UNITS
from calib.safefile import MAX_YAML_BYTES, UnsafeFileError, read_bounded
from calib.strict_yaml import strict_load

#: unit -> factor to the SI unit, per SI unit of the canonical channels
UNITS: dict[str, dict[str, float]] = {
    "s": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9, "min": 60.0},
    "rad": {"rad": 1.0, "mrad": 1e-3, "deg": math.pi / 180.0, "rev": 2 * math.pi,
            "turn": 2 * math.pi},
    "N m": {"N m": 1.0, "Nm": 1.0, "N*m": 1.0, "N.m": 1.0, "mN m": 1e-3, "mNm": 1e-3,
            "N mm": 1e-3, "Nmm": 1e-3, "kN m": 1e3},
    "N": {"N": 1.0, "mN": 1e-3, "kN": 1e3},
    "m": {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "cm": 1e-2},
}  # fmt: skip

#: ``t``'s field that selects the header stamps as the time base
HEADER_STAMP = "header.stamp"

_KEYS = {"column", "topic", "field", "joint", "scale", "offset", "unit"}


@dataclass(frozen=True)
class ChannelMap:
    """Where one canonical channel is in a log, and how to convert it to SI."""

    channel: str
    column: str | None = None
    topic: str | None = None
    field: str | None = None
    joint: str | None = None
    scale: float = 1.0
    offset: float = 0.0
    factor: float = 1.0  # unit -> SI

    @property
    def is_identity(self) -> bool:
        return self.scale == 1.0 and self.offset == 0.0 and self.factor == 1.0

    def to_si(self, raw: np.ndarray) -> np.ndarray:
        """``factor * (scale * raw + offset)``: raw log values to SI."""
        if self.is_identity:
            return raw
        return self.factor * (self.scale * raw + self.offset)


@dataclass(frozen=True)
class Mapping:
    """A parsed mapping file; empty means docs/data.md's default names and SI units."""

    channels: dict[str, ChannelMap] = field(default_factory=dict)
    source: Path | None = None
    #: ROS 2 time base: ``"log"`` (receive times) or ``"header"`` (header stamps)
    time: str = "log"

    def get(self, channel: str) -> ChannelMap | None:
        return self.channels.get(channel)

    def column(self, channel: str) -> str:
        """The CSV column holding ``channel``."""
        cm = self.channels.get(channel)
        return cm.column if cm is not None and cm.column else channel

    def to_si(self, channel: str, raw: np.ndarray) -> np.ndarray:
        cm = self.channels.get(channel)
        return raw if cm is None else cm.to_si(raw)


IDENTITY = Mapping()


def unit_factor(where: Path, channel: str, unit: str) -> float:
    """Factor from ``unit`` to the SI unit of ``channel``; LogError if it cannot convert."""
    si = CHANNEL_UNITS[channel]
    table = UNITS[si]
    if unit in table:
        return table[unit]
    known = ", ".join(table)
    raise LogError(where, channel, f"unit {unit!r} cannot be converted to {si} (known: {known})")


def _number(where: Path, channel: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise LogError(where, channel, f"{key} must be a finite number, not {value!r}")
    return float(value)


def parse_mapping(doc: Any, where: Path) -> Mapping:
    """Validate a parsed mapping document (see module docstring)."""
    if doc is None:
        return Mapping(source=where)
    if not isinstance(doc, dict):
        raise LogError(where, "file", "a mapping file is a YAML mapping of channel names")
    out: dict[str, ChannelMap] = {}
    for name, spec in doc.items():
        channel = str(name)
        if channel not in CHANNEL_UNITS:
            raise LogError(where, channel, f"not a canonical channel ({', '.join(CHANNEL_UNITS)})")
        if isinstance(spec, str):
            spec = {"column": spec}
        if not isinstance(spec, dict):
            raise LogError(where, channel, "expected a mapping such as {column: NAME, scale: 1.0}")
        unknown = set(spec) - _KEYS
        if unknown:
            raise LogError(where, channel, f"unknown key(s) {sorted(unknown)}; use {sorted(_KEYS)}")
        if "column" in spec and "topic" in spec:
            raise LogError(where, channel, "give either column (CSV) or topic (MCAP), not both")
        strings = {}
        for key in ("column", "topic", "field", "joint"):
            if key in spec:
                if not isinstance(spec[key], str) or not spec[key]:
                    raise LogError(where, channel, f"{key} must be a non-empty string")
                strings[key] = spec[key]
        scale = _number(where, channel, "scale", spec.get("scale", 1.0))
        offset = _number(where, channel, "offset", spec.get("offset", 0.0))
        factor = 1.0
        if "unit" in spec:
            factor = unit_factor(where, channel, str(spec["unit"]))
        out[channel] = ChannelMap(channel, scale=scale, offset=offset, factor=factor, **strings)
    time = "log"
    t = out.get("t")
    if t is not None and (t.topic or t.field or t.joint):
        if t.field != HEADER_STAMP or t.joint or not t.is_identity:
            raise LogError(
                where,
                "t",
                f"from a topic, t can only be {{field: {HEADER_STAMP}}} (header stamps in s, "
                "no joint, scale, offset or unit); CSV logs name a column",
            )
        time = "header"
    return Mapping(out, where, time)


MappingArg = Mapping | str | Path | None


def with_time(mapping: MappingArg, time: str | None) -> MappingArg:
    """``mapping`` with the ROS 2 time base ``time`` (``"log"``, ``"header"``, None: as it is).

    Raises:
        LogError: an unknown time base, or a bad mapping file.
    """
    if time is None:
        return mapping
    if time not in TIME_BASES:
        raise LogError("--time", "t", f"unknown time base {time!r} (use log or header)")
    m = mapping if isinstance(mapping, Mapping) else load_mapping(mapping)
    return dataclasses.replace(m, time=time)


def load_mapping(path: str | Path | None) -> Mapping:
    """Read a mapping file; ``None`` gives the identity mapping.

    Raises:
        LogError: one line naming the mapping file, the channel and the problem.
    """
    if path is None:
        return IDENTITY
    where = Path(path)
    try:
        text = read_bounded(where, MAX_YAML_BYTES).decode("utf-8")
    except UnsafeFileError as exc:
        reason = "no such mapping file" if exc.reason == "no such file" else exc.reason
        raise LogError(where, "file", reason) from None
    except UnicodeDecodeError as exc:
        raise LogError(where, "file", f"cannot read mapping file ({exc})") from None
    try:
        doc = strict_load(text)
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "invalid YAML"
        raise LogError(where, "file", f"invalid YAML in mapping file ({first})") from None
    return parse_mapping(doc, where)
