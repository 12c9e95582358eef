"""``calib calibrate`` end to end: worn-joint logs + the Table 1 file -> a validated new file.

Through the CLI (typer's CliRunner on ``calib.cli.main:app``) and the library
function ``calib.jobs.calibrate.calibrate``. One calibrate run per fixture is
shared by the tests of a module (each costs a few seconds); draws are kept at
3-4 where the number of draws is not the point.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import calib
import calib.atomic
import calib.jobs.calibrate as job
import calib.validation.closed_loop as closed_loop
from calib.cli.main import app
from calib.estimators.parameters import ESTIMATED
from calib.io import write_run
from calib.jobs.calibrate import CalibrationInputError, calibrate
from calib.model.params import PLANT_KEYS, load_params, save_params
from calib.sim.config import SimConfig
from calib.sim.mismatch import RIGS, operation_log
from calib.sim.profiles import constant
from calib.sim.simulate import simulate
from calib.validation.criteria import check_run

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "datasets" / "params" / "paper-table1.yaml"
WORN = ROOT / "datasets" / "params" / "worn-truth.yaml"
LOGS = ROOT / "datasets" / "logs"
EXCITE = LOGS / "worn-excite.mcap"  # 60 s, excitation, worn joint, Table 1 controller
EXCITE_ROS2 = LOGS / "worn-excite-ros2.mcap"  # the same samples as ROS 2 CDR
BREAKAWAY = LOGS / "worn-breakaway.mcap"  # the breakaway test: 3 slow leader ramps each way
EQ21 = LOGS / "worn-eq21.csv.gz"  # 20 s of eq (21): the cheap log for the failure paths
DRAWS = 4
LINK_COUNT = 2 * math.pi / SimConfig().link_counts  # rad: one link-encoder count (3.1e-4)

runner = CliRunner()


def _plant(path: Path) -> dict[str, float]:
    return load_params(path, node=None).plant.as_dict()


def _leftovers(folder: Path) -> list[str]:
    """Temporary files of calib.atomic (``.<name>.<hex>.partial<ext>``) left in ``folder``."""
    return sorted(p.name for p in folder.iterdir() if ".partial" in p.name)


@pytest.fixture(scope="module")
def table1() -> dict[str, float]:
    return _plant(TABLE1)


@pytest.fixture(scope="module")
def truth() -> dict[str, float]:
    return _plant(WORN)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """``calib calibrate worn-excite.mcap --out new.yaml --json`` (progress not quieted)."""
    folder = tmp_path_factory.mktemp("cli")
    out = folder / "new.yaml"
    before = datetime.now(UTC).replace(microsecond=0)
    res = runner.invoke(
        app, ["calibrate", str(EXCITE), "--out", str(out), "--json", "--draws", str(DRAWS),
              "--seed", "0"],
    )  # fmt: skip
    after = datetime.now(UTC)
    return {"res": res, "out": out, "folder": folder, "before": before, "after": after}


@pytest.fixture(scope="module")
def lib_run(tmp_path_factory):
    """``calibrate()`` on the ROS 2 copy of the same log, over an existing ``out``."""
    folder = tmp_path_factory.mktemp("lib")
    out = folder / "joint.yaml"
    old = b"# the file in use before the calibration\n" + TABLE1.read_bytes()
    out.write_bytes(old)
    steps: list[tuple[str, int, int]] = []
    r = calibrate([EXCITE_ROS2], out, TABLE1, draws=DRAWS, seed=0,
                  progress=lambda s, d, t: steps.append((s, d, t)))  # fmt: skip
    return {"r": r, "out": out, "old": old, "steps": steps, "folder": folder}


# ---------------------------------------------------------------- 1. the main path
def test_cli_writes_a_file_close_to_the_truth(cli_run, table1, truth):
    res, out = cli_run["res"], cli_run["out"]
    assert res.exit_code == 0, res.output  # written and validated
    new = _plant(out)  # the written file passes load_params' checks
    std = load_params(out, node=None).calibration["std"]
    for worm in ("alpha", "beta"):
        # mu_d within 3 reported std (measured +0.30 / +0.11 %, std 0.24 / 0.12 %;
        # docs/estimators.md's "+0.1 % closed-loop log alone" is a mean over seeds)
        key = f"mu_d_{worm}"
        assert abs(new[key] - truth[key]) < 3 * std[key], key
        # inertias: docs/estimators.md's "< 0.5 %" (measured -0.14 / -0.21 %)
        assert new[f"J_{worm}"] == pytest.approx(truth[f"J_{worm}"], rel=0.005)
        # the Table 1 value of mu_d is 10-25 % off: the file must have moved away from it
        assert abs(new[f"mu_d_{worm}"] - table1[f"mu_d_{worm}"]) > 0.05 * table1[f"mu_d_{worm}"]
        assert new[f"mu_s_{worm}"] >= new[f"mu_d_{worm}"]  # static never below dynamic


def test_calibration_set_identifies_the_dampings_mu_s_and_epsilon(tmp_path, table1, truth):
    """The README's main command: the motion log and the breakaway test together."""
    out = tmp_path / "joint.yaml"
    r = calibrate([EXCITE, BREAKAWAY], out, TABLE1, draws=DRAWS, seed=0)
    assert r.status == "written", r.message
    doc = load_params(out, node=None)
    new, cal = doc.plant.as_dict(), doc.calibration
    for worm in ("alpha", "beta"):
        # dampings, mu_s (from the breakaways, not the mu_s/mu_d ratio rule) and mu_d
        # within 3 reported std: measured C -0.30 / -1.70 % (std 1.7 / 1.6 %), mu_s
        # +0.12 / +0.18 % (std 0.18 / 0.11 %). Table 1 is 23 / 17 % off in C, so the
        # file must have moved to the truth
        assert abs(new[f"C_{worm}"] - table1[f"C_{worm}"]) > 0.10 * table1[f"C_{worm}"]
        assert f"mu_s_{worm}" in cal["std"]
        for key in (f"C_{worm}", f"mu_s_{worm}", f"mu_d_{worm}"):
            assert abs(new[key] - truth[key]) < 3 * cal["std"][key], key
    # epsilon from the breakaway run-ups (output error): docs/calibrate.md's "within
    # 9 %" (measured -8.2 %)
    assert new["epsilon"] == pytest.approx(truth["epsilon"], rel=0.09)
    assert (
        "epsilon" in cal["std"]
        and abs(new["epsilon"] - truth["epsilon"]) < 3 * cal["std"]["epsilon"]
    )
    # the data gate ran on the motion log's held-out part; the breakaway test (no user)
    # was fitted whole and is not gated
    g = r.validation.data_gate
    assert g is not None and g.passed and len(g.new) == 1
    assert g.not_gated == [str(BREAKAWAY)]
    # the breakaway test pins the curve below the output error's floors (mu_s 1 %,
    # epsilon 10 %): it could not be the more certain, so the jobs' ls+oe skips it
    oe = r.estimates.diagnostics["oe"]
    assert oe["fitted"] is False and "floor" in oe["why"], oe


def test_a_rig_at_300_hz_calibrates_end_to_end(tmp_path):
    """A rig that controls and logs at 300 Hz (its file says so): estimated, gated on
    its held-out data and validated in closed loop at its own rate, nothing retuned
    (docs/estimators.md, "Other rigs"). mu_d within the matrix's 0.5 % (measured
    +0.09 / +0.05 %, std 0.32 / 0.28 %) and within 3 reported std."""
    table1 = load_params(TABLE1)
    rig = RIGS[1]
    assert rig.rate_hz == 300.0
    pf = dataclasses.replace(
        table1, controller=dataclasses.replace(table1.controller, rate_hz=rig.rate_hz)
    )
    save_params(pf, tmp_path / "rig.yaml")
    res = operation_log(rig, pf, seed=3, duration=60.0)
    write_run(res.run, tmp_path / "rig.csv")
    out = tmp_path / "new.yaml"
    r = calibrate([tmp_path / "rig.csv"], out, tmp_path / "rig.yaml", draws=DRAWS, seed=0)
    assert r.status == "written", r.message
    doc = load_params(out, node=None)
    assert doc.controller.rate_hz == rig.rate_hz
    truth = rig.truth(table1.plant)
    for key in ("mu_d_alpha", "mu_d_beta"):
        err = abs(getattr(doc.plant, key) - getattr(truth, key))
        assert err < min(0.005 * getattr(truth, key), 3 * doc.calibration["std"][key]), key
    g = r.validation.data_gate
    assert g is not None and g.passed and len(g.new) == 1


def test_cli_keeps_what_the_data_did_not_identify(cli_run, table1):
    out = cli_run["out"]
    doc = load_params(out, node=None)
    new, cal = doc.plant.as_dict(), doc.calibration
    identified = set(cal["std"])  # std only for identified (or measured) values
    not_identified = set(cal["not_identified"])
    assert identified and identified.isdisjoint(not_identified)
    for key in PLANT_KEYS:
        if key in identified:
            continue
        worm = key[5:]
        if key.startswith("mu_s_") and f"mu_d_{worm}" in identified:
            # the documented exception (docs/calibrate.md, "The command"): mu_s not identified, mu_d
            # identified -> mu_s moves with mu_d at the file's mu_s/mu_d ratio (Table 1:
            # 1.2 on alpha, 1.14 on beta), never below mu_d; exact up to rounding
            ratio = max(table1[key] / table1[f"mu_d_{worm}"], 1.0)
            assert new[key] == pytest.approx(new[f"mu_d_{worm}"] * ratio, rel=1e-12)
            assert key in cal["updated"]
            assert "ratio" in cal["not_identified"][key]  # the file says why it moved
        else:
            assert new[key] == table1[key], key  # bit-for-bit the Table 1 value
    # geometry and what needs a test log (backlash, end-float) never come from motion logs
    for key in ("r_theta", "r_alpha", "r_beta", "gamma", "backlash", "end_float_compliance"):
        assert new[key] == table1[key]


def test_ls_leaves_mu_s_and_it_moves_with_mu_d_at_the_files_ratio(tmp_path, table1):
    # the jobs' ls+oe identifies mu_s on this log (the output error), so the ratio rule
    # is exercised with ls, which leaves the Stribeck curve at the prior here; it is
    # what the file gets wherever the output error's fill is refused too
    out = tmp_path / "new.yaml"
    args = ["calibrate", str(EXCITE), "--out", str(out), "--json", "--draws", str(DRAWS),
            "--seed", "0", "--estimator", "ls"]  # fmt: skip
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    doc = load_params(out, node=None)
    cal, new = doc.calibration, doc.plant.as_dict()
    for worm in ("alpha", "beta"):
        key = f"mu_s_{worm}"
        assert key not in cal["std"] and f"mu_d_{worm}" in cal["std"]
        # Table 1: 1.2 on alpha, 1.14 on beta; never below mu_d; exact up to rounding
        ratio = max(table1[key] / table1[f"mu_d_{worm}"], 1.0)
        assert new[key] == pytest.approx(new[f"mu_d_{worm}"] * ratio, rel=1e-12)
        assert key in cal["updated"] and "ratio" in cal["not_identified"][key]


def test_cli_calibration_section(cli_run, table1):
    out = cli_run["out"]
    doc = load_params(out, node=None)
    new, cal = doc.plant.as_dict(), doc.calibration
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", cal["created"])  # UTC, Z
    created = datetime.strptime(cal["created"], "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=UTC)
    assert cli_run["before"] <= created <= cli_run["after"]  # the clock of this run, in UTC
    assert cal["tool_version"] == calib.__version__
    assert cal["logs"] == [str(EXCITE)]
    assert cal["logs_sha256"] == [hashlib.sha256(EXCITE.read_bytes()).hexdigest()]
    assert all(v > 0 and math.isfinite(v) for v in cal["std"].values())
    changed = {k for k in PLANT_KEYS if new[k] != table1[k]}
    assert set(cal["updated"]) == changed  # exactly the values that differ from Table 1
    assert len(cal["updated"]) == len(changed)  # no duplicates
    assert cal["validation"]["passed"] is True
    assert "violations" not in cal["validation"]  # none, and docs/data.md forbids an empty list
    gate = cal["validation"]["data_gate"]
    assert gate["passed"] is True and gate["regimes_failed"] == 0 and gate["regimes_tested"] > 0
    assert cal["validation"]["draws"] == DRAWS + max(1, DRAWS // 4)  # + around the old file


def test_cli_validation_beats_the_old_file(cli_run):
    v = json.loads(cli_run["res"].stdout)["validation"]
    assert v["passed"] is True
    # the paper's criterion in every draw and input for the new file, except on drawn
    # plants (the frozen dampings, epsilon and mu_s at their prior std) where the current
    # file fails it too, and worse: those are reported, not held against the update
    assert v["max_tracking_error_rad"] < 1.5e-3 or v["shared_with_current"]
    assert all(not line.startswith("draw 0,") for line in v.get("shared_with_current", []))
    # the data gate on the held-out 30 %: the new file passes, and explains the worn joint's
    # torques far better than Table 1 (whose friction is 10-25 % low: its residual is
    # ~100 times the noise, the new file's within a few times it)
    g = v["data_gate"]
    assert g["passed"] is True and g["regimes_failed"] == 0
    assert g["weighted_rms"] < 0.1 * g["old_weighted_rms"]
    assert abs(g["worst_bias_Nm"]) <= g["worst_bound_Nm"] < abs(g["old_worst_bias_Nm"])
    # rms over all draws and inputs: not worse than the old file's
    assert v["rms_tracking_error_rad"] <= v["old_rms_tracking_error_rad"]
    # the max is within about one link-encoder count (3.1e-4 rad) for both files, so
    # its comparison is quantization noise: only "not worse by more than a count" holds
    assert v["max_tracking_error_rad"] <= v["old_max_tracking_error_rad"] + LINK_COUNT


def test_library_result_matches_the_cli(cli_run, lib_run):
    r = lib_run["r"]
    assert r.status == "written" and r.passed
    assert r.out == lib_run["out"]
    # the ROS 2 log holds the very samples of the JSON one: the same estimate, bit for bit
    assert r.candidate.plant.as_dict() == _plant(cli_run["out"])
    assert load_params(lib_run["out"], node=None).plant == r.candidate.plant
    assert r.validation.draws == DRAWS + max(1, DRAWS // 4)  # + around the old file
    assert r.validation.inputs == ["eq21", f"replay:{EXCITE_ROS2.name}"]
    # the progress callback saw each step; validation counts every simulation:
    # plants x (eq21 + one replay) x (new + old file)
    names = [s for s, _, _ in lib_run["steps"]]
    assert names.index("reading logs") < names.index("estimating") < names.index("validating")
    last = [(d, t) for s, d, t in lib_run["steps"] if s == "validating"][-1]
    # plants: DRAWS around the estimate and DRAWS // 4 (at least 1) around the current file
    plants = DRAWS + max(1, DRAWS // 4)
    assert last == (plants * 2 * 2, plants * 2 * 2)
    json.dumps(r.as_dict())  # the CLI's --json object is serializable


# ---------------------------------------------------------------- 2. --json
def test_json_is_the_only_thing_on_stdout(cli_run):
    res, out = cli_run["res"], cli_run["out"]
    assert res.exit_code == 0
    text = res.stdout.strip()
    assert text.startswith("{") and text.endswith("}")
    doc = json.loads(res.stdout)  # raises on anything before or after the one object
    assert isinstance(doc, dict)
    assert {"params", "std", "updated", "validation", "out"} <= set(doc)
    assert {"passed", "max_tracking_error_rad", "old_max_tracking_error_rad", "data_gate",
            "closed_loop_passed"} <= set(doc["validation"])  # fmt: skip
    assert doc["out"] == str(out)
    written = load_params(out, node=None)
    assert doc["params"] == written.plant.as_dict()
    assert doc["updated"] == written.calibration["updated"]
    assert doc["std"] == written.calibration["std"]
    assert "{" not in res.stderr  # the JSON is not echoed on stderr (progress only)


# ---------------------------------------------------------------- 3. bad logs
def _garbage_mcap(folder: Path) -> Path:
    p = folder / "garbage.mcap"
    p.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 16)
    return p


def _truncated_mcap(folder: Path) -> Path:
    p = folder / "cut.mcap"
    raw = EXCITE.read_bytes()
    p.write_bytes(raw[: len(raw) // 2])
    return p


def _no_tau_u(folder: Path) -> Path:
    from calib.io import read_run

    p = folder / "no_tau_u.csv"
    read_run(EQ21).data.drop(columns=["tau_u"]).to_csv(p, index=False)
    return p


@pytest.mark.parametrize(
    "make",
    [
        _garbage_mcap,
        _truncated_mcap,
        _no_tau_u,
    ],
)  # fmt: skip
def test_bad_log_exits_2_and_leaves_out_untouched(tmp_path, make):
    bad = make(tmp_path)
    out = tmp_path / "joint.yaml"
    before = b"# in use\n" + TABLE1.read_bytes()
    out.write_bytes(before)
    names = sorted(p.name for p in tmp_path.iterdir())
    res = runner.invoke(app, ["calibrate", str(bad), "--out", str(out), "--quiet",
                              "--draws", "3"])  # fmt: skip
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ")  # one line
    assert str(bad) in lines[0]  # naming the file
    assert out.read_bytes() == before  # byte-identical
    assert sorted(p.name for p in tmp_path.iterdir()) == names  # no temp, no numbered copy
    with pytest.raises(CalibrationInputError, match=re.escape(str(bad))):
        calibrate([bad], out, TABLE1, draws=3)


def test_bad_parameter_file_exits_2(tmp_path):
    bad = tmp_path / "current.yaml"
    bad.write_text(TABLE1.read_text().replace("mu_s_alpha: 0.12", "mu_s_alpha: 0.05"))
    out = tmp_path / "new.yaml"
    res = runner.invoke(app, ["calibrate", str(EQ21), "--params", str(bad), "--out", str(out),
                              "--quiet"])  # fmt: skip
    assert res.exit_code == 2
    assert "plant.mu_s_alpha" in res.stderr and str(bad) in res.stderr
    assert not out.exists()


# ---------------------------------------------------------------- 4. failure while writing
def _dump_raises(monkeypatch):
    def broken(pf):
        raise RuntimeError("serializer broke")

    monkeypatch.setattr(job, "dump_params", broken)
    return RuntimeError


def _half_written(monkeypatch):
    original = Path.write_text

    def broken(self, data, *args, **kwargs):
        if ".partial" not in self.name:
            return original(self, data, *args, **kwargs)
        original(self, data[: len(data) // 2], *args, **kwargs)  # half the file lands
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_text", broken)
    return OSError


def _rename_fails(monkeypatch):
    def broken(src, dst):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(calib.atomic.os, "replace", broken)
    return OSError


@pytest.mark.parametrize("inject", [_dump_raises, _half_written, _rename_fails])
def test_exception_while_writing_keeps_the_previous_file(tmp_path, monkeypatch, inject):
    out = tmp_path / "joint.yaml"
    before = b"# in use\n" + TABLE1.read_bytes()
    out.write_bytes(before)
    error = inject(monkeypatch)
    with pytest.raises(error):
        calibrate([EQ21], out, TABLE1, draws=3)
    assert out.read_bytes() == before  # the previous file, byte for byte
    assert _leftovers(tmp_path) == []  # no partial file
    # the only other file is the numbered copy taken before the write (the old bytes)
    others = sorted(p.name for p in tmp_path.iterdir() if p != out)
    assert others in ([], ["joint.1.yaml"])
    if others:
        assert (tmp_path / "joint.1.yaml").read_bytes() == before


def test_exception_while_writing_through_the_cli(tmp_path, monkeypatch):
    out = tmp_path / "joint.yaml"
    before = b"# in use\n" + TABLE1.read_bytes()
    out.write_bytes(before)
    _half_written(monkeypatch)
    res = runner.invoke(app, ["calibrate", str(EQ21), "--out", str(out), "--quiet",
                              "--draws", "3"])  # fmt: skip
    assert res.exit_code != 0  # not "written and validated"
    assert out.read_bytes() == before
    assert _leftovers(tmp_path) == []


# ---------------------------------------------------------------- 5. nothing to identify
@pytest.fixture(scope="module")
def still_log(tmp_path_factory) -> Path:
    """The worn joint, no user torque at all for 10 s: it never moves."""
    worn, t1 = load_params(WORN), load_params(TABLE1)
    res = simulate(worn.plant, t1, constant(0.0), 10.0, SimConfig(), seed=21)
    assert np.all(res.truth["theta_dot_true"].to_numpy() == 0.0)  # self-locked, still
    p = tmp_path_factory.mktemp("still") / "still.csv"
    write_run(res.run, p)
    return p


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # means of empty sample sets
def test_still_log_changes_nothing(tmp_path, still_log, table1):
    r = calibrate([still_log], tmp_path / "new.yaml", TABLE1, draws=3)
    assert r.updated == []
    assert r.candidate.plant.as_dict() == table1  # not one value moved


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_still_log_is_not_written_and_says_why(tmp_path, still_log):
    out = tmp_path / "new.yaml"
    res = runner.invoke(app, ["calibrate", str(still_log), "--out", str(out), "--json",
                              "--quiet", "--draws", "3"])  # fmt: skip
    assert res.exit_code == 0  # not an error: the log simply holds no information
    doc = json.loads(res.stdout)
    assert doc["status"] == "nothing_identified"
    assert doc["updated"] == [] and doc["out"] is None
    assert not out.exists()  # nothing written
    assert "identified" in res.stderr and "nothing changed" in res.stderr  # and why:
    assert set(doc["not_identified"]) == set(ESTIMATED)  # a reason for every parameter
    assert all(doc["not_identified"][n] in res.stderr for n in ESTIMATED)


# ---------------------------------------------------------------- 6. validation fails
TINY = 1e-4  # rad, a third of a link-encoder count: no simulated run tracks that well


@pytest.fixture()
def strict_criterion(monkeypatch):
    """Validation with a tracking criterion no run can meet (check_run's max_error)."""

    def strict(res, torque_limit, *args, **kwargs):
        return check_run(res, torque_limit, max_error=TINY)

    monkeypatch.setattr(closed_loop, "check_run", strict)


def test_failed_validation_exits_1_and_writes_nothing(tmp_path, strict_criterion):
    out = tmp_path / "joint.yaml"
    before = b"# in use\n" + TABLE1.read_bytes()
    out.write_bytes(before)
    res = runner.invoke(app, ["calibrate", str(EQ21), "--out", str(out), "--json", "--quiet",
                              "--draws", "3"])  # fmt: skip
    assert res.exit_code == 1
    doc = json.loads(res.stdout)  # --json --quiet: still only the JSON on stdout
    assert doc["status"] == "validation_failed" and doc["out"] is None
    assert doc["validation"]["passed"] is False
    assert doc["validation"]["max_tracking_error_rad"] >= TINY
    # the failing criterion and draw are printed
    err = [ln for ln in res.stderr.splitlines() if ln.startswith("error: ")]
    assert len(err) == 1 and "draw 0" in err[0] and "tracking error" in err[0]
    assert out.read_bytes() == before  # not replaced
    assert sorted(p.name for p in tmp_path.iterdir()) == ["joint.yaml"]  # no copy, no temp


def test_failed_validation_with_force_writes_and_exits_1(tmp_path, strict_criterion):
    out = tmp_path / "joint.yaml"
    before, first = b"# in use\n" + TABLE1.read_bytes(), b"# an older copy\n"
    out.write_bytes(before)
    (tmp_path / "joint.1.yaml").write_bytes(first)
    res = runner.invoke(app, ["calibrate", str(EQ21), "--out", str(out), "--force", "--quiet",
                              "--draws", "3"])  # fmt: skip
    assert res.exit_code == 1  # written, but validation failed: still not a success
    doc = load_params(out, node=None)  # written, loadable
    assert doc.calibration["validation"]["passed"] is False
    assert doc.calibration["validation"]["violations"]  # the reasons are in the file
    assert "FAILED" in res.stdout
    # the replaced file went to the next free number; the older copy is untouched
    assert (tmp_path / "joint.2.yaml").read_bytes() == before
    assert (tmp_path / "joint.1.yaml").read_bytes() == first
    assert _leftovers(tmp_path) == []


# ---------------------------------------------------------------- 7. numbered copy
def test_replacing_out_keeps_the_previous_file_as_a_numbered_copy(lib_run):
    folder, out = lib_run["folder"], lib_run["out"]
    copy = folder / "joint.1.yaml"
    assert lib_run["r"].previous_copy == copy
    assert copy.read_bytes() == lib_run["old"]  # the old bytes, exactly
    assert out.read_bytes() != lib_run["old"]  # and out is the new file
    assert sorted(p.name for p in folder.iterdir()) == ["joint.1.yaml", "joint.yaml"]


def test_written_files_obey_the_ros2_loading_rules(lib_run, cli_run):
    """docs/data.md's ROS 2 loading rules on every file calibrate wrote (new, numbered
    copy, CLI) and the shipped ones: no empty sequence, no null, one type per key."""
    from calib.model.ros2 import ros2_problems, type_conflicts

    files = [lib_run["out"], lib_run["folder"] / "joint.1.yaml", cli_run["folder"] / "new.yaml",
             *sorted((ROOT / "datasets" / "params").glob("*.yaml"))]  # fmt: skip
    texts = {str(p): p.read_text(encoding="utf-8") for p in files}
    for path, text in texts.items():
        assert ros2_problems(text) == [], path
    assert type_conflicts(texts) == []


def test_first_write_makes_no_copy(cli_run):
    assert sorted(p.name for p in cli_run["folder"].iterdir()) == ["new.yaml"]


# ---------------------------------------------------------------- the UTC stamp
def test_created_is_utc_for_any_aware_now(tmp_path):
    now = datetime(2027, 3, 4, 5, 6, 7, tzinfo=timezone(timedelta(hours=2)))
    r = calibrate([EQ21], tmp_path / "new.yaml", TABLE1, draws=3, now=now)
    assert r.candidate.calibration["created"] == "2027-03-04T03:06:07Z"  # 05:06 at +02:00


def test_the_file_holds_the_estimates_covariance_and_validate_draws_from_it(lib_run):
    """Issue 17 item 2: calibrate drew its validation plants from the full covariance
    and the file kept only the std, so ``calib validate FILE`` drew from a diagonal."""
    import numpy as np

    from calib.model.covariance import file_covariance

    r = lib_run["r"]
    pf = load_params(lib_run["out"])
    raw = pf.calibration["covariance"]
    names = raw["names"]
    assert names and set(names) <= set(pf.calibration["std"])
    assert len(raw["values"]) == len(names) * (len(names) + 1) // 2
    cov, order = file_covariance(pf)
    assert order[: len(names)] == names
    # the estimate's own covariance, over the identified values the file holds
    est_names = list(r.estimates["cov_names"])
    ix = [est_names.index(n) for n in names]
    want = np.asarray(r.estimates["cov"])[np.ix_(ix, ix)]
    np.testing.assert_allclose(cov[: len(names), : len(names)], want, rtol=1e-12)
    np.testing.assert_allclose(np.sqrt(np.diag(cov))[: len(names)],
                               [pf.calibration["std"][n] for n in names], rtol=1e-9)  # fmt: skip
    off = cov[: len(names), : len(names)] - np.diag(np.diag(cov[: len(names), : len(names)]))
    assert np.abs(off).max() > 0  # the correlations the std alone loses
