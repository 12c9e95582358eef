"""Every bad input of docs/data.md's list: one line naming file, channel and reason, exit 2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.writer import Writer as McapWriter
from typer.testing import CliRunner

from calib.cli.main import app
from calib.io import Run, write_run

runner = CliRunner()


def _good(n: int = 600) -> pd.DataFrame:
    t = np.arange(n) / 600.0
    return pd.DataFrame({"t": t, "theta": 0.01 * t, "tau_u": np.ones(n)})


def _csv(tmp: Path, text: str) -> Path:
    p = tmp / "bad.csv"
    p.write_text(text)
    return p


def _missing(tmp):
    return _csv(tmp, "t,tau_u\n0,1\n0.1,1\n"), "theta", "missing channel"


def _non_numeric(tmp):
    return _csv(tmp, "t,theta\n0,0\n0.1,abc\n"), "theta", "non-numeric"


def _not_increasing(tmp):
    return _csv(tmp, "t,theta\n0.2,0\n0.1,0\n"), "t", "not strictly increasing"


def _duplicate(tmp):
    return _csv(tmp, "t,theta\n0.1,0\n0.1,0\n"), "t", "duplicate timestamp"


def _nan(tmp):
    return _csv(tmp, "t,theta\n0,0\n0.1,nan\n"), "theta", "NaN"


def _inf(tmp):
    return _csv(tmp, "t,theta\n0,0\n0.1,inf\n"), "theta", "infinite"


def _truncated(tmp):
    p = tmp / "cut.mcap"
    write_run(Run(_good(6000)), p)
    raw = p.read_bytes()
    p.write_bytes(raw[: len(raw) // 2])
    return p, "file", "truncated MCAP"


def _corrupt(tmp):
    p = tmp / "corrupt.mcap"
    write_run(Run(_good(6000)), p)
    raw = bytearray(p.read_bytes())
    raw[300:332] = bytes(32)  # inside the first chunk: its CRC no longer matches
    p.write_bytes(bytes(raw))
    return p, "file", "corrupt MCAP"


def _unknown_schema(tmp):
    p = tmp / "proto.mcap"
    with p.open("wb") as f:
        w = McapWriter(f)
        w.start()
        sid = w.register_schema("foo.Bar", "protobuf", b"\x00")
        cid = w.register_channel("/joint/state", "protobuf", sid)
        w.add_message(cid, 1, b"\x00", 1)
        w.finish()
    return p, "file", "unknown MCAP schema"


def _bad_unit(tmp):
    log = tmp / "ok.csv"
    write_run(Run(_good()), log)
    m = tmp / "map.yaml"
    m.write_text("tau_u: {column: tau_u, unit: deg}\n")
    return (log, m), "tau_u", "cannot be converted to N m"


CASES = [_missing, _non_numeric, _not_increasing, _duplicate, _nan, _inf, _truncated,
         _corrupt, _unknown_schema, _bad_unit]  # fmt: skip


@pytest.mark.parametrize("case", CASES, ids=[c.__name__[1:] for c in CASES])
def test_bad_input_exit_2_and_one_line(tmp_path, case):
    target, channel, reason = case(tmp_path)
    if isinstance(target, tuple):
        log, mapping = target
        args, named = ["inspect", str(log), "--map", str(mapping)], mapping
    else:
        args, named = ["inspect", str(target)], target
    res = runner.invoke(app, args)
    assert res.exit_code == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert f"{named}: {channel}: " in lines[0] and reason in lines[0]
    assert res.stdout.strip() == ""  # nothing half-reported


def test_bad_log_next_to_good_ones_is_skipped_with_exit_3(tmp_path):
    good = tmp_path / "good.csv"
    write_run(Run(_good()), good)
    bad, _, _ = _nan(tmp_path)
    res = runner.invoke(app, ["inspect", "--json", str(good), str(bad)])
    assert res.exit_code == 3
    assert f"skipped: {bad}: theta: NaN" in res.stderr
    assert '"samples": 600' in res.stdout


def test_version_flag():
    from typer.testing import CliRunner

    from calib import __version__
    from calib.cli.main import app

    res = CliRunner().invoke(app, ["--version"])
    assert res.exit_code == 0 and res.stdout.strip() == f"calib {__version__}"
