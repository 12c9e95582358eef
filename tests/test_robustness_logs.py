"""Issue 16, logs L1-L11 and C1-C2 of the robustness audit (shared/audits/fuzz.md).

Each test names its audit row. "Clean" means what docs/data.md, "Bad input", says:
exit 2, one stderr line ``FILE: CHANNEL: reason``, no traceback, no numpy text.
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from typer.testing import CliRunner

from calib.cli.main import app
from calib.io import LogError, Run, read_run, write_run
from calib.io.errors import MAX_REASON
from calib.io.limits import CHANNEL_LIMITS, MAX_ROWS

from .conftest import DATASETS

runner = CliRunner()
LOGS = DATASETS / "logs"
NUMPY_TEXT = ("broadcast", "Singular", "NaN to integer", "Residuals", "Traceback", "Error:")


def one_line(args: list[str], named: Path | str, channel: str, reason: str) -> str:
    """Run the CLI; assert exit 2 and one clean ``FILE: CHANNEL: reason`` line; return it."""
    res = runner.invoke(app, [str(a) for a in args])
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.exit_code == 2, (res.exit_code, res.stderr, res.exception)
    assert len(lines) == 1, res.stderr
    line = lines[0]
    assert f"{named}: {channel}: " in line and reason in line, line
    assert not any(t in line for t in NUMPY_TEXT), line
    return line


def shipped() -> pd.DataFrame:
    return read_run(LOGS / "nominal-eq21.csv").data


def csv(tmp: Path, data: pd.DataFrame, name: str = "log.csv", **kw) -> Path:
    p = tmp / name
    data.to_csv(p, index=False, **kw)
    return p


# ---------------------------------------------------------------------------- L1


@pytest.mark.parametrize("drop", ["tau_u", "tau_m_alpha"])
def test_L1_estimate_without_tau_u_is_one_line(tmp_path, drop):
    """L1: `calib estimate --json` on a log without tau_u: KeyError traceback before."""
    log = csv(tmp_path, shipped().drop(columns=[drop]))
    one_line(["estimate", "--json", log], log, drop, "missing channel")


# ---------------------------------------------------------------------------- L2, L3


def test_L2_first_line_longer_than_the_field_limit(tmp_path):
    """L2: a header of 140 000 characters was `_csv.Error: field larger than field limit`."""
    p = tmp_path / "long.csv"
    p.write_text("t," + "x" * 140_000 + "\n0,0\n")
    one_line(["inspect", p], p, "file", "longer than")


def _subprocess_inspect(path: Path, timeout: float = 120.0) -> subprocess.CompletedProcess:
    code = "from calib.cli.main import app; app()"
    return subprocess.run(
        [sys.executable, "-c", code, "inspect", str(path)],
        capture_output=True, text=True, timeout=timeout, check=False,
    )  # fmt: skip


def test_L2_sparse_gigabyte_of_nuls_is_refused_at_once(tmp_path):
    """L2: `truncate -s 1G x.csv` (nothing but NULs): 2.3 GB RSS and a traceback before."""
    p = tmp_path / "x.csv"
    with p.open("wb") as f:
        f.truncate(1 << 30)
    res = _subprocess_inspect(p)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{p}: file: NUL byte" in lines[0], res.stderr


def test_L3_nuls_after_a_valid_row_fail_fast_with_a_short_line(tmp_path):
    """L3: a valid row then 1 GB of NULs: 12 GB, and a 4 GB error line, before."""
    p = tmp_path / "f.csv"
    p.write_text("t,theta\n0,0\n")
    with p.open("r+b") as f:
        f.truncate(1 << 30)
    res = _subprocess_inspect(p)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and len(lines[0]) < 400, res.stderr[:500]
    assert f"{p}: file: NUL byte at byte 12" in lines[0]


def test_L3_error_lines_are_cut_short(tmp_path):
    """L3: error lines cut to one short line, whatever the reason holds."""
    exc = LogError(tmp_path / "x.csv", "theta", "bad value " + "9" * 10_000 + "\nsecond line")
    assert "\n" not in str(exc) and len(exc.reason) <= MAX_REASON
    p = tmp_path / "cell.csv"
    p.write_text("t,theta\n0,0\n0.1," + "z" * 60_000 + "\n")
    line = one_line(["inspect", p], p, "theta", "non-numeric value")
    assert len(line) < 400


def test_L3b_gzip_bomb_stops_at_the_row_limit(tmp_path):
    """L3b: a small .csv.gz of 100 M rows: 28 s and 4.8 GB before; now the row limit."""
    p = tmp_path / "bomb.csv.gz"
    row = b"0.5,0.25\n"
    block = row * (1 << 16)
    with gzip.open(p, "wb", compresslevel=9) as gz:
        gz.write(b"t,theta\n")
        for _ in range(MAX_ROWS // (1 << 16) + 2):  # just past the limit
            gz.write(block)
    assert p.stat().st_size < 2 << 20
    res = _subprocess_inspect(p, timeout=300)
    assert res.returncode == 2, res.stderr
    assert f"{p}: file: more than {MAX_ROWS} samples" in res.stderr


# ---------------------------------------------------------------------------- L4, L11


def test_L4_ragged_row_without_known_column(tmp_path):
    """L4: `x\\n0.0,0.0\\n` was an IndexError (csv_log.py)."""
    p = tmp_path / "ragged.csv"
    p.write_text("x\n0.0,0.0\n")
    one_line(["inspect", p], p, "file", "no known column")


def test_L4_gzipped_bom_and_ragged_row(tmp_path):
    """L4, minimal: gzipped '\\ufefft\\n0.0,0.0\\n' was an IndexError; the BOM is dropped."""
    p = tmp_path / "bom.csv.gz"
    with gzip.open(p, "wt", encoding="utf-8") as g:
        g.write("\ufefft\n0.0,0.0\n")
    one_line(["inspect", p], p, "theta", "missing channel")


def test_L11_upper_case_header_names_the_case(tmp_path):
    """L11: an upper-case header said "no data rows after the header" (12 000 rows there)."""
    d = shipped()
    d.columns = [c.upper() for c in d.columns]
    p = csv(tmp_path, d)
    one_line(["inspect", p], p, "file", "channel names are lower case")


@pytest.mark.parametrize(("sep", "name"), [(";", "semicolons"), ("\t", "tabs")])
def test_L11_other_separator_is_named(tmp_path, sep, name):
    """L11: `;` or tab separated: "no data rows after the header" before."""
    p = csv(tmp_path, shipped(), sep=sep)
    one_line(["inspect", p], p, "file", f"separated by {name}")


def test_L11_bom_before_the_metadata_lines_is_read(tmp_path):
    """L11: a BOM before the `#` lines: the whole log was refused; it reads as without."""
    src = LOGS / "nominal-eq21.csv"
    p = tmp_path / "bom.csv"
    p.write_bytes(b"\xef\xbb\xbf" + src.read_bytes())
    run, ref = read_run(p), read_run(src)
    assert run.metadata == ref.metadata
    pd.testing.assert_frame_equal(run.data, ref.data)


# ---------------------------------------------------------------------------- L5


def _bag(tmp: Path, metadata: str) -> Path:
    bag = tmp / "bag"
    bag.mkdir()
    shutil.copy(LOGS / "worn-excite-ros2.mcap", bag / "a.mcap")
    (bag / "metadata.yaml").write_text(metadata)
    return bag


@pytest.mark.parametrize(
    ("metadata", "named", "channel", "reason"),
    [
        ("- a\n- b\n", "metadata.yaml", "file", "is a list, not a mapping"),
        ("just a string\n", "metadata.yaml", "file", "is a str, not a mapping"),
        ("rosbag2_bagfile_information:\n  relative_file_paths: 5\n", "metadata.yaml",
         "relative_file_paths", "not a list of file names"),
        ("rosbag2_bagfile_information:\n  relative_file_paths: ['.']\n", "", "file",
         "not a .mcap or .db3 file"),
        ("rosbag2_bagfile_information: [1]\n", "metadata.yaml",
         "rosbag2_bagfile_information", "not a mapping"),
    ],
    ids=["list", "string", "paths-5", "paths-dot", "info-list"],
)  # fmt: skip
def test_L5_bad_rosbag2_metadata_is_one_line(tmp_path, metadata, named, channel, reason):
    """L5: AttributeError / TypeError / RecursionError tracebacks (io/__init__.py) before."""
    bag = _bag(tmp_path, metadata)
    one_line(["inspect", bag], bag / named if named else bag, channel, reason)


# ---------------------------------------------------------------------------- L6


def _rewrite(src: Path, dst: Path, edit=None, shift_ns: int = 0, **writer) -> None:
    """Copy an MCAP message by message (mcap library), editing payloads or times."""
    with src.open("rb") as f, dst.open("wb") as g:
        w = Writer(g, **writer)
        w.start()
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for k, (schema, channel, msg) in enumerate(make_reader(f).iter_messages()):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], channel.metadata
                )
            data = edit(k, channel.topic, msg.data) if edit else msg.data
            w.add_message(channels[channel.id], msg.log_time + shift_ns, data,
                          msg.publish_time + shift_ns)  # fmt: skip
        w.finish()


def test_L6_json_integer_beyond_float64(tmp_path):
    """L6: a theta of 10^400 (a JSON integer) was an OverflowError traceback."""
    done = []

    def edit(k: int, topic: str, data: bytes) -> bytes:
        if topic != "/joint/state" or done:
            return data
        done.append(k)
        obj = json.loads(data)
        obj["theta"] = "@"
        return json.dumps(obj).replace('"@"', "1" + "0" * 400).encode()

    p = tmp_path / "big.mcap"
    _rewrite(LOGS / "worn-excite.mcap", p, edit)
    one_line(["inspect", p], p, "theta", "beyond the float64 range")


@pytest.mark.parametrize("src", ["worn-excite.mcap", "worn-excite-ros2.mcap"])
def test_L6_log_times_above_2_63(tmp_path, src):
    """L6: log times above 2^63 (legal uint64) were an OverflowError traceback."""
    p = tmp_path / "late.mcap"
    _rewrite(LOGS / src, p, shift_ns=2**63)
    one_line(["inspect", p], p, "t", "above 2^63 - 1 ns")


# ---------------------------------------------------------------------------- L7, L8, L10


def test_L7_picosecond_steps_are_an_implausible_rate(tmp_path):
    """L7: t steps of 1e-12 s were `MemoryError: Unable to allocate 1.75 TiB`."""
    d = shipped()
    d["t"] = np.arange(len(d)) * 1e-12
    p = csv(tmp_path, d)
    one_line(["estimate", p], p, "t", "implausible sample rate 1e+12 Hz")


UNITS = [("ms", 1e3, 0.0), ("us", 1e6, 0.0), ("epoch-ns", 1e9, 1.7e18)]


@pytest.mark.parametrize(("unit", "scale", "offset"), UNITS)
def test_L8_times_in_other_units_are_an_implausible_rate(tmp_path, unit, scale, offset):
    """L8: times in ms, us or epoch ns gave `Singular matrix` with no file named."""
    d = shipped()
    d["t"] = d["t"] * scale + offset
    p = csv(tmp_path, d)
    one_line(["estimate", p], p, "t", "implausible sample rate")


def test_L8_one_row_is_too_short(tmp_path):
    """L8: one data row gave `cannot convert float NaN to integer`."""
    p = csv(tmp_path, shipped().iloc[:1])
    one_line(["estimate", p], p, "t", "too short")


def test_L8_two_rows_are_too_short_for_estimation(tmp_path):
    """L8: two rows gave `operands could not be broadcast together`."""
    p = csv(tmp_path, shipped().iloc[:2])
    one_line(["estimate", p], p, "t", "too short for estimation")


def test_L8_every_tau_u_out_of_range(tmp_path):
    """L8: every tau_u = 1e308 gave `Residuals are not finite in the initial point`."""
    d = shipped()
    d["tau_u"] = 1e308
    p = csv(tmp_path, d)
    one_line(["estimate", p], p, "tau_u", "outside the plausible range")


def test_L10_one_theta_cell_out_of_range_is_refused(tmp_path):
    """L10: one theta of 1e308 was exit 0, a file written, RuntimeWarnings only."""
    d = shipped()
    d.loc[100, "theta"] = 1e308
    p = csv(tmp_path, d)
    out = tmp_path / "out.yaml"
    one_line(["calibrate", p, "--out", out, "--quiet"], p, "theta", "outside the plausible range")
    assert not out.exists()


@pytest.mark.parametrize("channel", sorted(CHANNEL_LIMITS))
def test_L10_every_channel_has_its_range_at_read(tmp_path, channel):
    """L10: the range edge of each channel: the limit itself is read, beyond it refused."""
    n = 200
    t = np.arange(n) / 600.0
    data = {"t": t, "theta": np.zeros(n)}
    limit = CHANNEL_LIMITS[channel]
    if channel == "t":
        data["t"] = limit - t[::-1]
    else:
        data[channel] = np.zeros(n)
        data[channel][7] = -limit
    p = tmp_path / "edge.csv"
    write_run(Run(pd.DataFrame(data)), p)
    read_run(p)
    if channel == "t":
        data["t"] = data["t"] + 1.0
    else:
        data[channel][7] = -np.nextafter(limit, np.inf)
    write_run(Run(pd.DataFrame(data)), p)
    with pytest.raises(LogError, match=f"{channel}: .*outside the plausible range"):
        read_run(p)


# ---------------------------------------------------------------------------- L9


def test_L9_rosbag2_folder_digest_is_the_run_digest(tmp_path):
    """L9: a rosbag2 folder to calibrate: `Is a directory: BAG` blamed on the output.

    ``calibrate`` records ``logs_sha256`` with :func:`calib.io.log_sha256`, the
    one definition of ``Run.sha256``; a folder is hashed, never opened as a file.
    """
    from calib.io import log_sha256

    bag = _bag(tmp_path, "rosbag2_bagfile_information:\n  relative_file_paths: [a.mcap]\n")
    assert log_sha256(bag) == read_run(bag).sha256


# ---------------------------------------------------------------------------- C1, C2


def test_C2_summary_with_channels_but_not_schemas_is_read(tmp_path):
    """C2: `Writer(repeat_schemas=False, repeat_channels=True)`: "refers to schema id 1"."""
    for name in ("worn-excite.mcap", "worn-excite-ros2.mcap"):
        p = tmp_path / name
        _rewrite(LOGS / name, p, repeat_schemas=False, repeat_channels=True)
        run, ref = read_run(p), read_run(LOGS / name)
        pd.testing.assert_frame_equal(run.data, ref.data)


def test_C1_channels_in_the_summary_schemas_in_the_data_section_layout(tmp_path):
    """C1: the layout check said "no schema" although the schema is in the file."""
    from calib.io._mcap_common import detect_layout

    p = tmp_path / "c1.mcap"
    _rewrite(LOGS / "worn-excite-ros2.mcap", p, repeat_schemas=False, repeat_channels=True)
    assert detect_layout(p) == "ros2"
    res = runner.invoke(app, ["inspect", str(p)])
    assert res.exit_code == 0, res.stderr


# ---------------------------------------------------------------------------- regular files


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
@pytest.mark.parametrize("kind", ["fifo", "dev-zero", "loop", "dangling"])
def test_logs_are_read_only_from_regular_files(tmp_path, kind):
    """Bounded resources: a FIFO, /dev/zero or a symlink loop never hangs or grows."""
    p = tmp_path / "x.csv"
    if kind == "fifo":
        os.mkfifo(p)
        reason = "not a regular file (a FIFO)"
    elif kind == "dev-zero":
        p.symlink_to("/dev/zero")
        reason = "not a regular file (a character device)"
    elif kind == "loop":
        p.symlink_to(p)
        reason = "symlink loop"
    else:
        p.symlink_to(tmp_path / "gone.csv")
        reason = "dangling symlink"
    res = _subprocess_inspect(p, timeout=60)
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().startswith(f"skipped: {p}: file: {reason}"), res.stderr


def test_plausible_ranges_are_documented():
    """docs/data.md, "Limits and plausible values", is calib.io.limits."""
    from calib.io import limits

    from .test_docs import DATA, table

    rows = table(DATA, "channel", "plausible range", "why")
    assert [r[0] for r in rows] == list(CHANNEL_LIMITS)
    for channel, spec, _ in rows:
        value, unit = spec.removeprefix("+-").split(" ", 1)
        assert float(value) == CHANNEL_LIMITS[channel], channel
        assert unit == limits.CHANNEL_UNITS[channel], channel
    text = " ".join(DATA.split())
    assert f"at most {limits.MAX_ROWS:,} samples per log".replace(",", " ") in text
    assert f"at most {limits.MAX_LOG_BYTES >> 30} GiB per file" in text
    assert f"longer than {limits.MAX_LINE} characters" in text
    assert f"[{limits.MIN_RATE_HZ:g} Hz, {limits.MAX_RATE_HZ / 1000:g} kHz]" in text


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_mapping_and_bag_metadata_are_read_only_from_regular_files(tmp_path):
    """Bounded resources: the YAML beside a log (mapping, metadata.yaml) is checked too."""
    from calib.io import load_mapping

    m = tmp_path / "map.yaml"
    m.symlink_to("/dev/zero")
    with pytest.raises(LogError, match="not a regular file"):
        load_mapping(m)
    bag = tmp_path / "bag"
    bag.mkdir()
    shutil.copy(LOGS / "worn-excite-ros2.mcap", bag / "a.mcap")
    os.mkfifo(bag / "metadata.yaml")
    with pytest.raises(LogError, match=r"metadata\.yaml: file: not a regular file \(a FIFO\)"):
        read_run(bag)


def test_L8_a_static_table_of_one_row_a_minute_is_no_rate_error(tmp_path):
    """L8's rate bound is for motion logs: a static test read by hand has no lower bound."""
    n = 12
    data = pd.DataFrame({"t": np.arange(n) * 60.0, "theta": np.zeros(n)})
    data["f_tip"], data["d_tip"] = np.linspace(0, 20, n), np.linspace(0, 4e-4, n)
    p = tmp_path / "table.csv"
    write_run(Run(data), p)
    assert len(read_run(p).data) == n
    data["t"] = np.arange(n) * 1e-6  # the upper bound holds for every log
    write_run(Run(data), p)
    with pytest.raises(LogError, match="implausible sample rate"):
        read_run(p)
