"""A YAML loader for the tool's inputs: no aliases, duplicates, deep nesting or huge integers.

PyYAML's ``safe_load`` accepts a billion-laughs tree of aliases, lets the last
of two equal keys win silently, recurses once per nesting level (a file of
50 000 ``[`` is a ``RecursionError``) and builds integers of any size. The ROS 2
parameter parser (rcl ``parse.c``) refuses anchors and aliases, and holds
integers as int64, so a file it could not load is refused here too
(docs/data.md, "ROS 2 loading rules").
"""

from __future__ import annotations

from typing import Any

import yaml
from yaml.events import AliasEvent, CollectionStartEvent, ScalarEvent

#: Deepest nesting of maps and sequences accepted (a parameter file nests 5 deep).
MAX_DEPTH = 64
#: Integers a ROS 2 node can hold (int64).
INT_RANGE = (-(2**63), 2**63 - 1)


class StrictYAMLError(yaml.YAMLError):
    """A construct the strict loader refuses. The message is one line with its YAML line."""


def _line(mark: Any) -> str:
    return f"line {mark.line + 1}" if mark is not None else "somewhere"


class StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` refusing aliases and anchors, duplicate keys, deep nesting, big ints."""

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        if isinstance(event, AliasEvent):
            raise StrictYAMLError(
                f"alias *{event.anchor} at {_line(event.start_mark)}: aliases are refused "
                "(the ROS 2 parameter parser refuses them)"
            )
        if isinstance(event, ScalarEvent | CollectionStartEvent) and event.anchor:
            raise StrictYAMLError(
                f"anchor &{event.anchor} at {_line(event.start_mark)}: anchors are refused "
                "(the ROS 2 parameter parser refuses them)"
            )
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise StrictYAMLError(
                    f"nesting deeper than {MAX_DEPTH} levels at {_line(event.start_mark)}"
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise StrictYAMLError(f"a key that is not a scalar at {_line(key_node.start_mark)}")
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise StrictYAMLError(
                    f"duplicate key {str(key)[:80]!r} at {_line(key_node.start_mark)}"
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: Any) -> int:
        digits = str(node.value).replace("_", "").lstrip("+-")
        too_big = len(digits) > 30
        value = 0 if too_big else super().construct_yaml_int(node)
        if too_big or not INT_RANGE[0] <= value <= INT_RANGE[1]:
            text = str(node.value)
            shown = text if len(text) <= 24 else f"{text[:20]}... ({len(text)} characters)"
            raise StrictYAMLError(
                f"integer {shown} at {_line(node.start_mark)} is outside the 64-bit range"
            )
        return value


StrictLoader.add_constructor("tag:yaml.org,2002:int", StrictLoader.construct_yaml_int)


def strict_load(text: str) -> Any:
    """Parse one YAML document with :class:`StrictLoader`.

    Raises:
        yaml.YAMLError: invalid YAML, or :class:`StrictYAMLError` for a refused construct.
    """
    loader = StrictLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()
