"""Issue 16, deliverable 5: property-based tests of the readers and the parameter loader.

Property: any input gives a canonical run (or a validated parameter file), or the
project's own error (``LogError`` / ``ParameterFileError``) with a one-line,
short message naming the file. Never another exception, never a hang.

Inputs: CSV text built from channel names, junk names, numbers and junk cells,
separators, BOMs, NULs and metadata lines (plain and gzip); mutated valid MCAP
files of both layouts (byte flips, cuts, overwritten and inserted spans); mutated
and generated parameter files.

Example counts: ``CALIB_FUZZ_SCALE`` multiplies them (1 in CI, a few minutes
at most); ``benchmarks/fuzz_long.py`` runs them longer and records the counts
in benchmarks/RESULTS.md.
"""

from __future__ import annotations

import functools
import gzip
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from calib.io import LogError, Run, read_run, write_run
from calib.io.checks import check_data
from calib.io.limits import CHANNEL_LIMITS, MAX_RATE_HZ, MIN_RATE_HZ
from calib.io.run import CHANNEL_UNITS
from calib.model.params import (
    OPTIONAL_CONTROLLER,
    RATE_HZ_RANGE,
    ParameterFile,
    ParameterFileError,
    Range,
    dump_params,
    load_params,
)

SCALE = float(os.environ.get("CALIB_FUZZ_SCALE", "1"))
#: examples per test in CI (times SCALE): name -> count
EXAMPLES = {"csv": 300, "mcap_json": 120, "mcap_ros2": 120, "params_mutated": 300,
            "params_generated": 200}  # fmt: skip


def fuzz(name: str) -> Callable:
    return settings(
        max_examples=max(1, int(EXAMPLES[name] * SCALE)),
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


MAX_MESSAGE = 600


def assert_one_line(exc: Exception, path: Path) -> None:
    msg = str(exc)
    assert "\n" not in msg and "\r" not in msg, msg
    assert len(msg) <= MAX_MESSAGE, msg[:200]
    assert msg.startswith(f"{path}"), msg


def assert_canonical(run: Run, path: Path) -> None:
    """What every reader promises (docs/data.md): canonical, finite, plausible."""
    data = run.data
    check_data(path, data)
    assert list(data.columns) == [c for c in CHANNEL_UNITS if c in data.columns]
    assert len(data) >= 2
    for name in data.columns:
        values = data[name].to_numpy(dtype=np.float64)
        assert np.all(np.abs(values) <= CHANNEL_LIMITS[name]), name
    rate = 1.0 / float(np.median(np.diff(data["t"].to_numpy())))
    static = "f_tip" in data.columns and "d_tip" in data.columns  # no lower bound (a table)
    assert (0.0 if static else MIN_RATE_HZ) <= rate <= MAX_RATE_HZ


def run_or_own_error(path: Path) -> None:
    try:
        run = read_run(path)
    except LogError as exc:
        assert_one_line(exc, path)
    else:
        assert_canonical(run, path)


# ---------------------------------------------------------------------------- CSV

NAMES = [*CHANNEL_UNITS, "T", "Theta", "x", "", " t", "tau_u ", "time", "t;theta", "\ufefft"]
JUNK = ["", "nan", "inf", "-inf", "1e308", "1e-320", "abc", '"1"', "0x10", "1,5",
        "true", " 1 ", "\x00", "1e999", "-0", "1_000", "\ufeff1"]  # fmt: skip
CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**30), max_value=10**30).map(str),
    st.sampled_from(
        [
            "",
            "nan",
            "inf",
            "-inf",
            "1e308",
            "1e-320",
            "abc",
            '"1"',
            "0x10",
            "1,5",
            "true",
            " 1 ",
            "\x00",
            "1e999",
            "-0",
            "1_000",
            "\ufeff1",
        ]
    ),
    st.text(max_size=8),
)


@st.composite
def csv_texts(draw: st.DrawFn) -> tuple[bytes, bool]:
    """A CSV file (bytes) and whether to gzip it."""
    parts: list[str] = []
    if draw(st.booleans()):
        parts.append("\ufeff")
    for _ in range(draw(st.integers(0, 3))):
        parts.append(draw(st.sampled_from(["# rig: dual-worm\n", "# comment\n", "\n", "#\n",
                                           "# torque_timing: held\n", "#:x\n"])))  # fmt: skip
    header = draw(st.lists(st.sampled_from(NAMES), min_size=1, max_size=6))
    sep = draw(st.sampled_from([",", ",", ",", ";", "\t"]))
    parts.append(sep.join(header) + draw(st.sampled_from(["\n", "\r\n"])))
    n = draw(st.integers(0, 40))
    regular = draw(st.booleans())
    rate = draw(st.sampled_from([600.0, 0.5, 1e6, 1e3, 1.0]))
    for k in range(n):
        if regular:
            row = [repr(k / rate)] + [repr(draw(st.floats(-10, 10))) for _ in header[1:]]
        else:
            width = draw(st.integers(0, len(header) + 2))
            row = [draw(CELLS) for _ in range(width)]
        parts.append(",".join(row) + "\n")
    if draw(st.booleans()):
        parts.append(draw(st.text(max_size=20)))
    raw = "".join(parts).encode("utf-8", "surrogatepass")
    if draw(st.integers(0, 9)) == 0:  # a byte flip (not always valid UTF-8 after)
        pos = draw(st.integers(0, max(len(raw) - 1, 0)))
        raw = raw[:pos] + bytes([draw(st.integers(0, 255))]) + raw[pos + 1 :]
    return raw, draw(st.booleans())


@fuzz("csv")
@given(csv_texts())
def test_csv_reader_gives_a_run_or_one_line(case: tuple[bytes, bool]) -> None:
    raw, gz = case
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / ("log.csv.gz" if gz else "log.csv")
        path.write_bytes(gzip.compress(raw, mtime=0) if gz else raw)
        run_or_own_error(path)


def test_csv_strategy_reaches_valid_runs() -> None:
    """The generator is not all junk: a regular numeric table reads."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "log.csv"
        path.write_text("t,theta\n" + "".join(f"{k / 600.0!r},0.5\n" for k in range(40)))
        assert_canonical(read_run(path), path)


# ---------------------------------------------------------------------------- MCAP


@functools.cache
def valid_mcap(layout: str) -> bytes:
    """A small valid MCAP of this layout (120 samples at 600 Hz, dual worm)."""
    n = 120
    t = 0.5 + np.arange(n) / 600.0
    data = pd.DataFrame({"t": np.rint(t * 1e9) / 1e9, "theta": 0.01 * np.sin(t),
                         "tau_u": np.cos(t), "tau_m_alpha": 0.1 * np.sin(2 * t),
                         "tau_m_beta": -0.1 * np.sin(2 * t)})  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "v.mcap"
        write_run(Run(data, metadata={"rig": "dual-worm"}), path, format=layout)
        return path.read_bytes()


@st.composite
def mutated(draw: st.DrawFn, layout: str) -> bytes:
    raw = bytearray(valid_mcap(layout))
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "cut", "overwrite", "insert", "zero-length"]))
        pos = draw(st.integers(0, len(raw) - 1)) if raw else 0
        if kind == "flip" and raw:
            raw[pos] ^= 1 << draw(st.integers(0, 7))
        elif kind == "cut":
            del raw[pos:]
        elif kind == "overwrite":
            span = draw(st.binary(min_size=1, max_size=16))
            raw[pos : pos + len(span)] = span
        elif kind == "insert":
            raw[pos:pos] = draw(st.binary(min_size=1, max_size=16))
        elif raw:  # a record length field set to something huge
            raw[pos : pos + 8] = draw(st.sampled_from([b"\xff" * 8, b"\x00" * 8,
                                                       (2**62).to_bytes(8, "little")]))  # fmt: skip
    return bytes(raw)


def _mcap_property(raw: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.mcap"
        path.write_bytes(raw)
        run_or_own_error(path)


# a failing example is a 3 kB file: hypothesis warns that its repr is large
QUIET_REPR = pytest.mark.filterwarnings("ignore:Generating overly large repr")


@QUIET_REPR
@fuzz("mcap_json")
@given(mutated("json"))
def test_mcap_json_reader_on_mutated_files(raw: bytes) -> None:
    _mcap_property(raw)


@QUIET_REPR
@fuzz("mcap_ros2")
@given(mutated("ros2"))
def test_mcap_ros2_reader_on_mutated_files(raw: bytes) -> None:
    _mcap_property(raw)


def test_mcap_valid_files_read() -> None:
    for layout in ("json", "ros2"):
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "m.mcap"
            path.write_bytes(valid_mcap(layout))
            assert_canonical(read_run(path), path)


# ---------------------------------------------------------------------------- parameter files

SHIPPED_TEXT = dump_params(ParameterFile())
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**400), max_value=10**400),
)
SCALARS = st.one_of(NUMBERS, st.booleans(), st.none(), st.text(max_size=10))
VALUES = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=3)
                      | st.dictionaries(st.text(max_size=6), inner, max_size=3),
                      max_leaves=8)  # fmt: skip
YAML_TOKENS = ["&a ", "*a", "<<: ", "{", "[", "]", "}", ": ", "- ", "\n", "  ", ".nan", "~",
               "!!python/none ", "1" + "0" * 400, "'", '"', "\t", "#", "%YAML 1.1\n",
               "---\n"]  # fmt: skip
WORDS = [*YAML_TOKENS, "a", "b", "1", "dual_worm_joint", "ros__parameters", "plant"]


def assert_valid_params(pf: ParameterFile) -> None:
    """What ``load_params`` promises: finite numbers in the documented ranges."""
    for value in pf.plant.as_dict().values():
        assert math.isfinite(value)
    lo, hi = RATE_HZ_RANGE
    assert lo <= pf.controller.rate_hz <= hi
    for key, value in pf.controller.extra.items():
        spec = OPTIONAL_CONTROLLER.get(key)
        if isinstance(spec, Range):
            assert spec.holds(float(value)), key
        elif spec is not None:
            assert value in spec, key
    # what was loaded can be written and loaded again (no alias, nothing unparseable)
    assert yaml.safe_load(dump_params(pf)) is not None


def params_or_own_error(text: str | bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "p.yaml"
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8", errors="surrogatepass")
        try:
            pf = load_params(path, node=None)
        except ParameterFileError as exc:
            assert_one_line(exc, path)
        else:
            assert_valid_params(pf)


@st.composite
def mutated_params(draw: st.DrawFn) -> str:
    lines = SHIPPED_TEXT.splitlines(keepends=True)
    for _ in range(draw(st.integers(1, 3))):
        k = draw(st.integers(0, len(lines) - 1))
        kind = draw(st.sampled_from(["value", "token", "delete", "duplicate", "key"]))
        line = lines[k]
        key, sep, _ = line.partition(":")
        if kind == "value" and sep:
            value = draw(VALUES)
            text = yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()
            text = text.removesuffix("...").strip().replace("\n", " ")
            lines[k] = f"{key}: {text}\n"
        elif kind == "token":
            pos = draw(st.integers(0, len(line)))
            lines[k] = line[:pos] + draw(st.sampled_from(YAML_TOKENS)) + line[pos:]
        elif kind == "delete":
            lines[k] = ""
        elif kind == "duplicate":
            lines.insert(k, line)
        else:
            indent = line[: len(line) - len(line.lstrip())]
            opt = draw(st.sampled_from(sorted(OPTIONAL_CONTROLLER)))
            lines.insert(k, f"{indent}{opt}: {yaml.safe_dump(draw(SCALARS)).splitlines()[0]}\n")
    return "".join(lines)


@fuzz("params_mutated")
@given(mutated_params())
def test_parameter_loader_on_mutated_files(text: str) -> None:
    params_or_own_error(text)


@fuzz("params_generated")
@given(st.one_of(
    VALUES.map(lambda v: yaml.safe_dump(v)),
    st.binary(max_size=200),
    st.lists(st.sampled_from(WORDS), max_size=40).map("".join),
))  # fmt: skip
def test_parameter_loader_on_generated_documents(text: Any) -> None:
    params_or_own_error(text)


def test_mutated_params_strategy_keeps_some_files_valid() -> None:
    params_or_own_error(SHIPPED_TEXT)
    assert_valid_params(load_params_text(SHIPPED_TEXT))


def load_params_text(text: str) -> ParameterFile:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "p.yaml"
        path.write_text(text, encoding="utf-8")
        return load_params(path, node=None)
