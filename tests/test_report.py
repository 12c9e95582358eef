"""The parameter report (issue 8): sections and images, formats, no address, the browser.

One module fixture calibrates the shipped worn-joint log (``draws=2``, estimator
``both``, the shipped single-worm backlash log and a simulated static test) and
runs one recalibration job for a history database. The reports are built from
those. The browser test renders the HTML in headless Chromium; it is skipped
only when Chromium is missing outside CI (``CI`` set: it fails instead).
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from typer.testing import CliRunner

from calib.cli.main import app
from calib.io import read_run, write_run
from calib.jobs.calibrate import calibrate
from calib.measure.static_sim import static_test
from calib.model.params import PLANT_KEYS, ParameterFile, PlantParams, load_params
from calib.report import (
    SECTIONS,
    ReportInputError,
    build_report,
    fmt,
    report_of_history,
    to_html,
    write_calibration_report,
    write_report,
)
from calib.sim.profiles import eq21
from calib.sim.simulate import simulate
from tests.conftest import DATASETS

PAPER = DATASETS / "params" / "paper-table1.yaml"
WORN_LOG = DATASETS / "logs" / "worn-excite.mcap"
BACKLASH_LOG = DATASETS / "logs" / "single-worm-backlash.csv.gz"
WORN_TRUTH = {"alpha": 0.125, "beta": 0.154}  # mu_d of datasets/params/worn-truth.yaml
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DATA_URI = re.compile(r"data:image/png;base64,([A-Za-z0-9+/=]+)")
#: the sections that carry a plot whenever their data is there
PLOTTED = (
    "model-fit",
    "residuals",
    "data-gate",
    "stribeck",
    "ekf",
    "backlash",
    "static",
    "validation",
    "history",
)
runner = CliRunner()


# ---------------------------------------------------------------------- HTML helpers
class _Page(HTMLParser):
    """Sections (id -> headings, text, img srcs), the parameter table, every src/href."""

    def __init__(self) -> None:
        super().__init__()
        self.sections: dict[str, dict] = {}
        self.current: str | None = None
        self.srcs: list[str] = []
        self.hrefs: list[str] = []
        self.tags: list[str] = []
        self.params: dict[str, dict[str, str]] = {}
        self._row: str | None = None
        self._key: str | None = None
        self._in_h2 = False
        self._in_note = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append(tag)
        if "src" in a:
            self.srcs.append(a["src"] or "")
        if "href" in a:
            self.hrefs.append(a["href"] or "")
        if tag == "section":
            self.current = a.get("id")
            self.sections[self.current] = {"h2": "", "text": "", "imgs": [], "notes": []}
        elif tag == "h2":
            self._in_h2 = True
        elif tag == "img" and self.current:
            self.sections[self.current]["imgs"].append(a.get("src", ""))
        elif tag == "p" and self.current and a.get("class") == "note":
            self.sections[self.current]["notes"].append("")
            self._in_note = True
        elif tag == "tr" and "data-param" in a:
            self._row = a["data-param"]
            self.params[self._row] = {}
        elif tag == "td" and self._row is not None:
            self._key = a.get("data-key")
            self.params[self._row][self._key] = ""

    def handle_endtag(self, tag):
        if tag == "section":
            self.current = None
        elif tag == "h2":
            self._in_h2 = False
        elif tag == "p":
            self._in_note = False
        elif tag == "tr":
            self._row = None
        elif tag == "td":
            self._key = None

    def handle_data(self, data):
        if self.current is None:
            return
        sec = self.sections[self.current]
        if self._in_h2:
            sec["h2"] += data
        sec["text"] += data
        if self._in_note:
            sec["notes"][-1] += data
        if self._row is not None and self._key is not None:
            self.params[self._row][self._key] += data


def parse(html: str) -> _Page:
    p = _Page()
    p.feed(html)
    return p


def decode_pngs(html: str) -> list[bytes]:
    return [base64.b64decode(m.group(1), validate=True) for m in DATA_URI.finditer(html)]


def assert_png(data: bytes, min_bytes: int = 5000) -> np.ndarray:
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > min_bytes
    img = imread(io.BytesIO(data), format="png")
    assert img.shape[0] > 200 and img.shape[1] > 500
    assert float(img[..., :3].std()) > 0.02  # a plot, not a blank canvas
    return img


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def work(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("report")
    static_log = root / "static.csv"
    write_run(static_test(seed=3), static_log)
    result = calibrate(
        [WORN_LOG],
        root / "new.yaml",
        PAPER,
        estimator="both",
        backlash_log=BACKLASH_LOG,
        static_log=static_log,
        draws=2,
    )
    assert result.status == "written", result.message
    # one recalibration job, through the CLI with --report (a history database and its report)
    hist = root / "hist"
    (hist / "logs").mkdir(parents=True)
    shutil.copy(PAPER, hist / "params.yaml")
    shutil.copy(WORN_LOG, hist / "logs")
    db = hist / "history.sqlite"
    res = runner.invoke(
        app,
        [
            "recalibrate",
            "--logs",
            str(hist / "logs"),
            "--params",
            str(hist / "params.yaml"),
            "--db",
            str(db),
            "--draws",
            "2",
            "--quiet",
            "--report",
            str(hist / "report.html"),
        ],
    )
    assert res.exit_code == 0, res.output
    return {
        "root": root,
        "new": root / "new.yaml",
        "static": static_log,
        "result": result,
        "db": db,
        "hist": hist,
    }


@pytest.fixture(scope="module")
def full(work) -> dict:
    """build_report with every input, written as HTML, Markdown and JSON."""
    root = work["root"]
    db_digest = hashlib.sha256(work["db"].read_bytes()).hexdigest()
    report = build_report(
        work["new"],
        previous=PAPER,
        logs=[WORN_LOG],
        db=work["db"],
        backlash=BACKLASH_LOG,
        static=work["static"],
    )
    paths = {k: write_report(report, root / f"full.{k}") for k in ("html", "md", "json")}
    return {
        "report": report,
        "paths": paths,
        "html": paths["html"].read_text(),
        "db_digest": db_digest,
    }


# ---------------------------------------------------------------------- contents
def _assert_every_section_with_images(html: str, expect_absent: tuple[str, ...] = ()) -> _Page:
    page = parse(html)
    for sid, title in SECTIONS:
        assert sid in page.sections, f"section {sid} missing"
        assert page.sections[sid]["h2"].strip() == title
    for sid in PLOTTED:
        sec = page.sections[sid]
        if sid in expect_absent:
            assert sec["notes"] and not sec["imgs"], sid
            continue
        assert sec["imgs"], f"section {sid} has no image"
        assert not sec["notes"], f"section {sid}: {sec['notes']}"
        for src in sec["imgs"]:
            assert src.startswith("data:image/png;base64,")
            assert_png(base64.b64decode(src.split(",", 1)[1], validate=True))
    return page


def test_full_report_has_every_section_and_its_images(full):
    page = _assert_every_section_with_images(full["html"])
    pngs = decode_pngs(full["html"])
    assert len(pngs) == len(full["report"].figures) >= len(PLOTTED) + 1  # torque + replay
    assert sum(len(s["imgs"]) for s in page.sections.values()) == len(pngs)
    summary = page.sections["summary"]["text"]
    assert "Validation: PASSED" in summary
    assert "What changed" in summary and "Warnings" in summary
    assert "J_theta not identified" in summary  # a parameter the log cannot pin down, and why


def test_calibration_reports_from_calibrate_and_recalibrate(work):
    out = work["root"] / "calib.html"
    write_calibration_report(work["result"], out)
    html = out.read_text()
    page = _assert_every_section_with_images(html, expect_absent=("history",))
    assert "No history database given" in page.sections["history"]["notes"][0]
    # the summary states the data gate's own verdict and figures (it read "FAILED ... -"
    # on a passing gate: the record took the gate's dataclass, whose verdict is a property)
    gate = work["result"].validation.data_gate
    assert gate is not None and gate.passed
    summary = page.sections["summary"]["text"]
    assert "data gate PASSED on the held-out data" in summary
    assert "weighted rms residual -" not in summary
    assert "estimator 'ekf' or 'both'" in page.sections["ekf"]["text"]  # the calibration's EKF
    # recalibrate --report: the job's own report, with its history database
    page = _assert_every_section_with_images(
        (work["hist"] / "report.html").read_text(), expect_absent=("backlash", "static")
    )
    assert "Jobs in" in page.sections["history"]["text"]


STAMP = re.compile(r"created \d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ")


def test_a_report_from_the_history_alone_is_the_jobs_report(work, tmp_path):
    """The job keeps its calibration record: next month, from the database alone (no log
    on disk, the database moved), the report is the job's, but for when it was made."""
    hist = work["hist"]
    db = tmp_path / "archived.sqlite"
    shutil.copy(work["db"], db)
    away = tmp_path / "logs-gone"
    shutil.move(hist / "logs", away)
    try:
        html = to_html(report_of_history(db))
    finally:
        shutil.move(away, hist / "logs")
    job = (hist / "report.html").read_text()
    assert STAMP.search(job) and STAMP.search(html)
    assert STAMP.sub("created -", html) == STAMP.sub("created -", job)
    with pytest.raises(ReportInputError, match="no calibration record kept for job 99"):
        report_of_history(db, 99)
    # the same from the command line: calib report --db DB --job N
    import sqlite3
    from contextlib import closing

    with closing(sqlite3.connect(db)) as c:
        (jid,) = c.execute("SELECT max(job_id) FROM records").fetchone()
    out = tmp_path / "again.html"
    res = runner.invoke(app, ["report", "--db", str(db), "--job", str(jid), "--out", str(out),
                              "--quiet"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert STAMP.sub("created -", out.read_text()) == STAMP.sub("created -", job)
    for args, why in ((["--db", str(db), "--job", "99"], "no calibration record kept"),
                      ([], "give --params FILE, or --db DB --job N")):  # fmt: skip
        res = runner.invoke(app, ["report", *args, "--out", str(out), "--quiet"])
        assert res.exit_code == 2 and why in res.output and "Traceback" not in res.output


def test_the_report_package_computes_nothing():
    """calib.report reads records: no jobs, no estimator internals, no simulation."""
    root = Path(__file__).resolve().parents[1] / "calib" / "report"
    for f in root.rglob("*.py"):
        text = f.read_text()
        for bad in (
            "calib.jobs",
            "._prepare",
            "._sigma",
            "calib.sim",
            "DriftEKF",
            "least_squares(",
            "calib.measure",
            "replay_traces",
            "compare(",
        ):
            assert bad not in text, f"{f.name}: {bad}"


def test_the_summary_states_the_whiteness_and_the_slow_friction(full):
    r = full["report"]
    w = r.summary["whiteness"]
    assert w["text"].startswith("residuals ") and "99 % band" in w["text"]
    assert "Whiteness: residuals" in parse(full["html"]).sections["summary"]["text"]
    sec = r.section("stribeck")
    assert all("slow_points" in sec.numbers[w] for w in WORN_TRUTH)


def test_no_address_of_any_kind_in_the_html(full):
    html = full["html"]
    stripped = DATA_URI.sub("data:", html)
    for bad in ("http:", "https:", "//", "ftp:", "file:", "url(", "@import", "www."):
        assert bad not in stripped.lower(), bad
    page = parse(html)
    assert page.srcs and all(s.startswith("data:image/png;base64,") for s in page.srcs)
    assert page.hrefs and all(h.startswith("#") for h in page.hrefs)  # in-page links only
    for tag in ("script", "link", "iframe", "object", "embed", "base"):
        assert tag not in page.tags
    assert html.startswith("<!DOCTYPE html>\n")
    assert "@media print" in html


def test_json_has_the_numbers_of_the_parameter_table(full, work):
    doc = json.loads(full["paths"]["json"].read_text())
    rows = {r["name"]: r for r in doc["parameters"]}
    assert list(rows) == list(PLANT_KEYS)
    new, old = load_params(work["new"]), load_params(PAPER)
    cal = new.calibration
    table = parse(full["html"]).params
    md = full["paths"]["md"].read_text()
    for n, r in rows.items():
        assert r["value"] == getattr(new.plant, n)
        assert r["previous"] == getattr(old.plant, n)
        assert r["std"] == cal["std"].get(n)
        assert r["updated"] == (n in cal["updated"])
        cells = table[n]
        assert cells["value"] == fmt(r["value"])
        assert cells["std"] == fmt(r["std"])
        assert cells["previous"] == fmt(r["previous"])
        assert cells["change_in_std"] == fmt(r["change_in_std"], 3)
        assert cells["status"].startswith(r["status"])
        if r["std"]:
            lo, hi = r["ci95"]
            assert lo < r["value"] < hi
            assert cells["ci95"] == f"[{fmt(lo)}, {fmt(hi)}]"
            assert r["change_in_std"] == pytest.approx((r["value"] - r["previous"]) / r["std"])
        md_row = f"| {n} | {r['unit']} | {fmt(r['value'])} | {fmt(r['std'])} |"
        assert md_row in md
    # the summary and the sections carry the same numbers in every format
    assert [c["name"] for c in doc["summary"]["changed"]] == cal["updated"]
    assert doc["summary"]["verdict"]["passed"] is cal["validation"]["passed"]
    ids = [s["id"] for s in doc["sections"]]
    assert ids == [sid for sid, _ in SECTIONS[2:]]
    assert all(s["present"] for s in doc["sections"])
    assert "data:image" not in full["paths"]["json"].read_text()


def test_stribeck_points_recover_the_worn_friction(full):
    """The apparent friction per speed bin sits on the worn joint's mu_d (the truth)."""
    sec = full["report"].section("stribeck")
    for worm, truth in WORN_TRUTH.items():
        pts = sec.numbers[worm]["points"]
        assert len(pts) >= 5
        fast = [p for p in pts if p["v_mm_s"] > 5.0]
        assert fast
        for p in fast:
            assert p["mu"] == pytest.approx(truth, rel=0.02)
            assert 0 < p["mu_std"] < 0.01


def test_markdown_links_png_files_that_exist(full):
    md_path = full["paths"]["md"]
    md = md_path.read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert len(links) == len(full["report"].figures)
    for link in links:
        assert not link.startswith(("/", "data:")) and "//" not in link
        png = md_path.parent / link
        assert png.is_file(), link
        assert_png(png.read_bytes())
    assert {Path(x).stem for x in links} == {f.name for f in full["report"].figures}
    for _sid, title in SECTIONS:
        assert f"## {title}\n" in md


def test_the_database_is_only_read(full, work):
    assert hashlib.sha256(work["db"].read_bytes()).hexdigest() == full["db_digest"]


# ---------------------------------------------------------------------- absent data, CLI
def test_missing_sections_are_one_line_notes_without_images(work, tmp_path):
    out = tmp_path / "bare.html"
    res = runner.invoke(app, ["report", "--params", str(work["new"]), "--out", str(out)])
    assert res.exit_code == 0, res.output
    page = parse(out.read_text())
    absent = ("model-fit", "residuals", "data-gate", "ekf", "backlash", "static", "history")
    for sid in absent:
        sec = page.sections[sid]
        assert not sec["imgs"], sid
        assert len(sec["notes"]) == 1 and "\n" not in sec["notes"][0].strip(), sid
        assert 10 < len(sec["notes"][0]) < 160
    assert "No motion log given (--logs)" in page.sections["model-fit"]["notes"][0]
    assert "No history database given (--db)" in page.sections["history"]["notes"][0]
    for sid in ("stribeck", "validation"):  # the file alone is enough for these
        assert page.sections[sid]["imgs"] and not page.sections[sid]["notes"]
    assert len(decode_pngs(out.read_text())) == 2
    assert "Left out for lack of data" in page.sections["summary"]["text"]
    # --format overrides the extension
    js = tmp_path / "bare.html.txt"
    res = runner.invoke(
        app, ["report", "--params", str(work["new"]), "--format", "json", "--out", str(js)]
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(js.read_text())
    notes = {s["id"]: s["note"] for s in doc["sections"] if not s["present"]}
    assert set(notes) == set(absent)
    assert all(not s["figures"] for s in doc["sections"] if not s["present"])


def _bad(args: list[str]) -> str:
    res = runner.invoke(app, ["report", *args])
    assert res.exit_code == 2, res.output
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    return lines[0]


def test_bad_input_is_one_line_and_exit_2(work, tmp_path):
    out = tmp_path / "r.html"
    out.write_text("previous report")
    new = str(work["new"])
    assert _bad(["--params", str(tmp_path / "none.yaml"), "--out", str(out)]).startswith(
        f"error: {tmp_path / 'none.yaml'}: "
    )
    broken = tmp_path / "broken.yaml"
    broken.write_text("dual_worm_joint:\n  ros__parameters:\n    plant: {J_theta: -1}\n")
    assert "plant." in _bad(["--params", str(broken), "--out", str(out)])
    notdb = tmp_path / "notes.sqlite"
    notdb.write_text("not a database")
    assert f"{notdb}: " in _bad(["--params", new, "--db", str(notdb), "--out", str(out)])
    assert "no such history database" in _bad(
        ["--params", new, "--db", str(tmp_path / "x.sqlite"), "--out", str(out)]
    )
    assert not (tmp_path / "x.sqlite").exists()  # never created by a report
    assert f"{work['static']}: " in _bad(
        ["--params", new, "--logs", str(work["static"]), "--out", str(out)]
    )
    assert "f_tip" in _bad(["--params", new, "--static", str(WORN_LOG), "--out", str(out)])
    assert "--format" in _bad(["--params", new, "--format", "pdf", "--out", str(out)])
    assert out.read_text() == "previous report"  # nothing replaced on bad input
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    with pytest.raises(ReportInputError, match="not found"):
        build_report(tmp_path / "none.yaml")


def test_a_bad_log_next_to_a_good_one_is_skipped_with_a_warning(work, tmp_path):
    good = tmp_path / "good.csv"
    write_run(simulate(PlantParams(), ParameterFile(), eq21, 6.0, seed=2).run, good)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,theta\n0,0\n0,1\n")
    report = build_report(work["new"], logs=[bad, good])
    assert len(report.inputs["skipped"]) == 1 and str(bad) in report.inputs["skipped"][0]
    assert report.inputs["logs_sha256"] == [read_run(good).sha256]
    assert any(w.startswith(f"log skipped: {bad}") for w in report.summary["warnings"])
    assert report.section("model-fit").present
    with pytest.raises(ReportInputError, match=str(bad)):
        build_report(work["new"], logs=[bad])  # none readable: an error, not a warning


# ---------------------------------------------------------------------- the browser
CONSOLE_LINE = re.compile(r"CONSOLE[:(]\d+|Uncaught|Failed to load resource|net::ERR_")


def console_errors(stderr: str) -> list[str]:
    """Chromium's --enable-logging lines that report the page's console (any message)."""
    return [line for line in stderr.splitlines() if CONSOLE_LINE.search(line)]


def _in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


@pytest.fixture(scope="module")
def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        exe = shutil.which(name)
        if exe:
            return exe
    if _in_ci():
        pytest.fail(
            "CI is set but no Chromium is installed: .ci/run must install it "
            "(apt-get install -y chromium); the browser test is never skipped in CI"
        )
    pytest.skip("Chromium not installed (this test is never skipped when CI is set)")


def render(exe: str, page: Path, shot: Path, profile: Path, size=(1280, 4000)) -> str:
    cmd = [
        exe,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--hide-scrollbars",
        "--no-first-run",
        "--enable-logging=stderr",
        "--v=0",
        f"--user-data-dir={profile}",
        f"--screenshot={shot}",
        f"--window-size={size[0]},{size[1]}",
        page.as_uri(),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert shot.is_file() and shot.stat().st_size > 0, proc.stderr[-2000:]
    return proc.stderr


def test_the_console_error_detector_sees_a_script_error(chromium, tmp_path):
    bad = tmp_path / "bad.html"
    bad.write_text(
        "<!DOCTYPE html><html><body><p>x</p><script>console.error('deliberate');"
        "notAFunction();</script></body></html>"
    )
    errors = console_errors(render(chromium, bad, tmp_path / "bad.png", tmp_path / "p1"))
    assert any("deliberate" in e for e in errors)
    assert any("Uncaught" in e and "notAFunction" in e for e in errors)
    good = tmp_path / "good.html"
    good.write_text("<!DOCTYPE html><html><body><p>fine</p></body></html>")
    assert console_errors(render(chromium, good, tmp_path / "good.png", tmp_path / "p2")) == []


def test_the_report_renders_in_headless_chromium(chromium, full, tmp_path):
    shot = tmp_path / "shot.png"
    stderr = render(chromium, full["paths"]["html"], shot, tmp_path / "profile")
    assert console_errors(stderr) == []
    img = imread(shot)
    assert img.shape[:2] == (4000, 1280)
    gray = img[..., :3].mean(axis=2)
    assert float(gray.std()) > 0.05  # not blank
    assert float(np.mean(gray < 0.9)) > 0.03  # text, tables and plots cover the page
    lower = gray[2000:]  # past the summary and the table: the plots
    assert float(lower.std()) > 0.05
    # the plots' colours (matplotlib lines), not only black text on white
    rgb = img[..., :3]
    colour = (np.ptp(rgb, axis=2) > 0.25).mean()
    assert colour > 0.005
