"""What ROS 2's parameter-file parser accepts (docs/data.md, "ROS 2 loading rules").

A node loads the file through rcl_yaml_param_parser. Its rules, applied to the
YAML text as written (event by event, so that quoting, anchors and empty values
are seen as the parser sees them):

- every sequence has at least one element, all of one type, and only scalars;
- no anchors or aliases, no empty plain value, no ``null`` / ``~`` (read as the
  strings "null" and "~");
- a leaf's type comes from its text: ``true/false/yes/no/on/off/y/n`` a bool, a
  whole-string integer an integer, a whole-string float (or ``.nan``/``.inf``) a
  double, anything else and every quoted scalar a string.

:func:`ros2_problems` lists what breaks them; :func:`leaf_types` gives each dotted
parameter name its type, so that tests can require one type per key across files.
:func:`ros2_clean` removes what a writer must leave out (empty sequences and maps,
``None``) from a mapping before it is dumped.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

_BOOL = re.compile(r"^(true|false|yes|no|on|off|y|n)$", re.IGNORECASE)
_INT = re.compile(r"^[-+]?(0|[1-9][0-9]*|0[xX][0-9a-fA-F]+|0[0-7]+)$")
_FLOAT = re.compile(
    r"^([-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|[-+]?\.(inf|Inf|INF)|\.(nan|NaN|NAN))$"
)


def scalar_type(value: str, plain: bool) -> str:
    """rcl's type of a scalar: ``bool``, ``integer``, ``double`` or ``string``."""
    if not plain:
        return "string"
    if _BOOL.match(value):
        return "bool"
    if _INT.match(value):
        return "integer"
    if _FLOAT.match(value):
        return "double"
    return "string"


def _walk(text: str) -> tuple[dict[str, str], list[str]]:
    """(dotted name -> type, problems) from the YAML events of ``text``."""
    types: dict[str, str] = {}
    problems: list[str] = []
    path: list[str] = []
    # stack of frames: ["map", expecting_key, key] or ["seq", name, element types]
    stack: list[list[Any]] = []

    def name() -> str:
        return ".".join(path)

    def leaf(kind: str) -> None:
        top = stack[-1] if stack else None
        if top is not None and top[0] == "seq":
            top[2].add(kind)
            return
        types[name()] = kind

    for ev in yaml.parse(text):
        if isinstance(ev, yaml.AliasEvent) or getattr(ev, "anchor", None):
            problems.append(f"{name() or 'top level'}: anchor or alias (refused by rcl)")
        if isinstance(ev, yaml.AliasEvent):
            top = stack[-1] if stack else None
            if top is not None and top[0] == "map" and top[1]:
                top[1], top[2] = False, "*alias"
                path.append("*alias")
            else:
                _value_done(stack, path)
            continue
        if isinstance(ev, yaml.MappingStartEvent | yaml.SequenceStartEvent | yaml.ScalarEvent):
            top = stack[-1] if stack else None
            is_key = top is not None and top[0] == "map" and top[1]
            if is_key:
                if not isinstance(ev, yaml.ScalarEvent):
                    problems.append(f"{name()}: a key that is not a scalar")
                    key = "?"
                else:
                    key = ev.value
                top[1], top[2] = False, key
                path.append(key)
                continue
            if top is not None and top[0] == "seq" and not isinstance(ev, yaml.ScalarEvent):
                problems.append(f"{top[1]}: a sequence of maps or sequences (unsupported)")
        if isinstance(ev, yaml.MappingStartEvent):
            stack.append(["map", True, None])
        elif isinstance(ev, yaml.MappingEndEvent):
            stack.pop()
            _value_done(stack, path)
        elif isinstance(ev, yaml.SequenceStartEvent):
            stack.append(["seq", name(), set()])
        elif isinstance(ev, yaml.SequenceEndEvent):
            _, seq_name, kinds = stack.pop()
            if not kinds:
                problems.append(f"{seq_name}: empty sequence (rclcpp throws on start)")
            elif len(kinds) > 1:
                problems.append(f"{seq_name}: sequence of mixed types {sorted(kinds)}")
            else:
                types[seq_name] = f"{next(iter(kinds))}_array"
            _value_done(stack, path)
        elif isinstance(ev, yaml.ScalarEvent):
            plain = ev.style is None
            if plain and ev.value in ("", "~", "null", "Null", "NULL"):
                what = "no value" if ev.value == "" else f"{ev.value!r} (read as a string)"
                problems.append(f"{name()}: {what}")
            leaf(scalar_type(ev.value, plain))
            if not (stack and stack[-1][0] == "seq"):
                _value_done(stack, path)
    return types, problems


def _value_done(stack: list[list[Any]], path: list[str]) -> None:
    """A map's value ended: the map now expects its next key."""
    if stack and stack[-1][0] == "map" and not stack[-1][1]:
        stack[-1][1] = True
        if path:
            path.pop()


def ros2_problems(text: str) -> list[str]:
    """What in ``text`` rcl_yaml_param_parser refuses or misreads (empty: loadable)."""
    try:
        return _walk(text)[1]
    except yaml.YAMLError as exc:
        return [f"not YAML: {str(exc).splitlines()[0]}"]


def leaf_types(text: str) -> dict[str, str]:
    """Each parameter's dotted name (node keys included) -> its rcl type."""
    return _walk(text)[0]


def ros2_clean(value: Any) -> Any:
    """``value`` without what a ROS 2 file must not hold: ``None``, ``[]`` and ``{}``.

    Keys whose value is one of those are left out (a missing key is the documented
    way to say "none"); sequences keep their elements, which the writer keeps of one
    type.
    """
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            c = ros2_clean(v)
            if c is None or (isinstance(c, list | dict) and not c):
                continue
            out[k] = c
        return out
    if isinstance(value, list | tuple):
        return [ros2_clean(v) for v in value if v is not None]
    return value


def type_conflicts(texts: dict[str, str]) -> list[str]:
    """Parameters whose rcl type differs between files (``{label: yaml text}``).

    A node declares each parameter once, with one type: a key that is a double in
    one file and an integer (or an empty sequence) in the next breaks the node.
    """
    seen: dict[str, tuple[str, str]] = {}
    out = []
    for label, text in texts.items():
        for key, kind in leaf_types(text).items():
            first = seen.setdefault(key, (kind, label))
            if first[0] != kind:
                out.append(f"{key}: {first[0]} in {first[1]}, {kind} in {label}")
    return out
