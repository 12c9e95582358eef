"""Issue 16, parameter files P1-P9 of the robustness audit (shared/audits/fuzz.md).

Every bad file is one line naming the file and the key (``ParameterFileError``),
exit 2 from the CLI; nothing is written.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from calib.cli.main import app
from calib.model.params import (
    OPTIONAL_CONTROLLER,
    ParameterFile,
    ParameterFileError,
    Range,
    dump_params,
    load_params,
    save_params,
)
from calib.safefile import MAX_YAML_BYTES
from calib.strict_yaml import MAX_DEPTH

from .conftest import DATASETS

runner = CliRunner()
SHIPPED = (DATASETS / "params" / "paper-table1.yaml").read_text(encoding="utf-8")
RATE = "      rate_hz: 600.0"
LOG = DATASETS / "logs" / "nominal-eq21.csv"


def file_with(tmp: Path, text: str, name: str = "p.yaml") -> Path:
    p = tmp / name
    p.write_text(text, encoding="utf-8")
    return p


def replaced(old: str, new: str) -> str:
    assert old in SHIPPED, old
    return SHIPPED.replace(old, new, 1)


def refused(path: Path, key: str, reason: str) -> str:
    with pytest.raises(ParameterFileError) as info:
        load_params(path, node=None)
    msg = str(info.value)
    assert "\n" not in msg and len(msg) <= 400, msg
    assert msg.startswith(f"{path}: {key}: ") and reason in msg, msg
    return msg


def cli_refuses(args: list, path: Path, key: str, reason: str) -> None:
    res = runner.invoke(app, [str(a) for a in args])
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.exit_code == 2, (res.exit_code, res.stderr, res.exception)
    assert len(lines) == 1 and f"{path}: {key}: " in lines[0] and reason in lines[0], res.stderr


def test_P1_integer_too_large_for_a_float(tmp_path):
    """P1: `J_alpha: 1` and 400 zeros was an OverflowError traceback (params.py)."""
    p = file_with(tmp_path, replaced("J_alpha: 0.002855", "J_alpha: 1" + "0" * 400))
    refused(p, "file", "outside the 64-bit range")
    cli_refuses(["estimate", "--prior", p, LOG], p, "file", "outside the 64-bit range")


def test_P1_float_overflow_of_a_parsed_integer_is_one_line(tmp_path):
    """P1: a dict built in code with an integer beyond float64 (no YAML in between)."""
    from calib.model.params import params_from_yaml_dict

    doc = ParameterFile().to_yaml_dict()
    doc["dual_worm_joint"]["ros__parameters"]["plant"]["J_alpha"] = 10**400
    with pytest.raises(ParameterFileError, match=r"plant\.J_alpha: integer beyond the float64"):
        params_from_yaml_dict(tmp_path / "x.yaml", doc)


@pytest.mark.parametrize("value", ["1.0e+9", "1.0e+308", "1.0e-9", "0.5", "100001.0"])
def test_P2_rate_hz_range_at_load_time(tmp_path, value):
    """P2: rate_hz 1e9 / 1e308 / 1e-9: MemoryError / OverflowError / ValueError in the sim."""
    p = file_with(tmp_path, replaced(RATE, f"      rate_hz: {value}"))
    refused(p, "controller.rate_hz", "must be in [1, 100000] Hz")


@pytest.mark.parametrize(
    ("line", "key", "reason"),
    [
        ('deadband: "abc"', "deadband", "not a number ('abc')"),
        ("deadband: -0.1", "deadband", "must be in [0, 1000]"),
        ("velocity_source: bogus", "velocity_source", "must be one of worm, link"),
        ("position_source: 3", "position_source", "must be one of link, worm"),
        ("integral_limit: [1, 2]", "integral_limit", "not a number ([1, 2])"),
        ("velocity_cutoff_hz: .nan", "velocity_cutoff_hz", "not finite"),
        ("accel_cutoff_hz: -1.0", "accel_cutoff_hz", "must be in [0, 100000]"),
        ("accel_limit: .inf", "accel_limit", "not finite"),
        ("follower_slew: 0.0", "follower_slew", "must be in (0, 1e+06]"),
        ("follower_slew: true", "follower_slew", "not a number"),
    ],
)
def test_P3_optional_controller_keys_are_validated(tmp_path, line, key, reason):
    """P3: `deadband: "abc"`, `velocity_source: bogus`, ... were tracebacks; NaN passed."""
    p = file_with(tmp_path, replaced(RATE, f"{RATE}\n      {line}"))
    refused(p, f"controller.{key}", reason)


def test_P3_every_optional_key_accepts_its_range_edges(tmp_path):
    """P3: the documented ranges' edges (docs/data.md, "Optional controller keys")."""
    for key, spec in OPTIONAL_CONTROLLER.items():
        values = list(spec) if isinstance(spec, tuple) else [spec.hi]
        if isinstance(spec, Range) and not spec.lo_open:
            values.append(spec.lo)
        for v in values:
            p = file_with(tmp_path, replaced(RATE, f"{RATE}\n      {key}: {v!r}"))
            pf = load_params(p, node=None)
            assert pf.controller.extra[key] == v


STDS = [('"abc"', "not a number ('abc')"), ("1.0e+300", "must be in [0, 1000]"),
        ("-1.0", "must be in [0, 1000]"), ("[1, 2]", "not a number")]  # fmt: skip


@pytest.mark.parametrize(("value", "reason"), STDS)
def test_P4_calibration_std_is_validated(tmp_path, value, reason):
    """P4: a `calibration.std` string or 1e300 crashed `validate` (ValueError/OverflowError)."""
    text = replaced("    calibration:\n", f"    calibration:\n      std: {{J_theta: {value}}}\n")
    p = file_with(tmp_path, text)
    refused(p, "calibration.std.J_theta", reason)
    cli_refuses(["validate", p, "--draws", "1", "--quiet"], p, "calibration.std.J_theta", reason)


@pytest.mark.parametrize(("text", "depth"), [("[" * 50_000 + "]" * 50_000, 50_000),
                                             ("{a: " * 3000 + "1" + "}" * 3000, 3000)])  # fmt: skip
def test_P5_deep_nesting_is_one_line(tmp_path, text, depth):
    """P5: 50 000 nested sequences or 3 000 nested maps were a RecursionError."""
    p = file_with(tmp_path, text)
    refused(p, "file", f"nesting deeper than {MAX_DEPTH} levels")


def test_P5_the_nesting_limit_is_far_above_a_parameter_file(tmp_path):
    text = "{a: " * (MAX_DEPTH - 1) + "1" + "}" * (MAX_DEPTH - 1)
    p = file_with(tmp_path, text)
    with pytest.raises(ParameterFileError, match="ros__parameters: missing key"):
        load_params(p, node=None)  # parsed: just not a parameter file


def test_P6_duplicate_key_is_refused(tmp_path):
    """P6: a duplicate key was accepted, the last one winning."""
    p = file_with(tmp_path, replaced(RATE, f"{RATE}\n      rate_hz: 500.0"))
    refused(p, "file", "duplicate key 'rate_hz' at line")


def test_P6_duplicate_node_is_refused(tmp_path):
    """P6: a node given twice (top level, and as /dual_worm_joint) was the last one."""
    body = SHIPPED.split("dual_worm_joint:\n", 1)[1]
    p = file_with(tmp_path, SHIPPED + "/dual_worm_joint:\n" + body)
    refused(p, "dual_worm_joint", "node defined twice")
    p2 = file_with(tmp_path, SHIPPED + "\n" + "dual_worm_joint:\n" + body, "twice.yaml")
    refused(p2, "file", "duplicate key 'dual_worm_joint'")


def test_P7_billion_laughs_aliases_are_refused(tmp_path):
    """P7: an alias tree inside `plant:` was accepted, and calibrate wrote 72 aliases back."""
    laughs = ['      lol0: &a0 ["lol", "lol", "lol"]']
    laughs += [f"      lol{k}: &a{k} [{', '.join([f'*a{k - 1}'] * 9)}]" for k in range(1, 9)]
    p = file_with(tmp_path, replaced("    plant:\n", "    plant:\n" + "\n".join(laughs) + "\n"))
    refused(p, "file", "anchor &a0 at line")
    p2 = file_with(tmp_path, replaced("J_alpha: 0.002855", "J_alpha: *x"), "alias.yaml")
    refused(p2, "file", "alias *x at line")


def test_P7_a_shared_value_is_written_twice_never_as_an_alias(tmp_path):
    """P7: what the tool writes, it can load (and rcl too): no anchors."""
    shared = {"source": "x"}
    pf = ParameterFile(calibration={"a": shared, "b": shared})
    assert "&" not in dump_params(pf) and "*" not in dump_params(pf)
    save_params(pf, tmp_path / "out.yaml")
    assert load_params(tmp_path / "out.yaml").calibration == {"a": shared, "b": shared}


def test_P8_large_parameter_file_is_refused_before_reading(tmp_path):
    """P8: a 100 MB parameter file was accepted after 32-60 s and 1.2 GB."""
    p = tmp_path / "big.yaml"
    p.write_text(SHIPPED)
    with p.open("r+b") as f:
        f.truncate(100 << 20)
    refused(p, "file", f"above the limit of {MAX_YAML_BYTES} bytes")
    p.write_text(SHIPPED + "#" * (MAX_YAML_BYTES - len(SHIPPED.encode()) - 1) + "\n")
    load_params(p, node=None)  # at the limit: read


def _load_in_subprocess(path: Path) -> subprocess.CompletedProcess:
    code = (
        "import sys\nfrom calib.model.params import load_params, ParameterFileError\n"
        "try:\n    load_params(sys.argv[1], node=None)\n"
        "except ParameterFileError as e:\n    print(e, file=sys.stderr); sys.exit(2)\n"
    )
    return subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                          text=True, timeout=60, check=False)  # fmt: skip


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
@pytest.mark.parametrize(
    ("kind", "reason"),
    [("fifo", "not a regular file (a FIFO)"),
     ("dev-zero", "not a regular file (a character device)"),
     ("loop", "symlink loop"), ("directory", "not a regular file (a directory)")],
)  # fmt: skip
def test_P9_only_regular_files_are_read(tmp_path, kind, reason):
    """P9: a FIFO hung forever; a symlink to /dev/zero grew to 8.9 GB."""
    p = tmp_path / "p.yaml"
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "dev-zero":
        p.symlink_to("/dev/zero")
    elif kind == "loop":
        p.symlink_to(p)
    else:
        p.mkdir()
    res = _load_in_subprocess(p)  # a hang would be the timeout
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip() == f"{p}: file: {reason}"


def test_P9_a_symlink_to_a_regular_file_is_read(tmp_path):
    p = file_with(tmp_path, SHIPPED, "real.yaml")
    link = tmp_path / "link.yaml"
    link.symlink_to(p)
    assert load_params(link, node=None).plant == load_params(p, node=None).plant
