"""docs/model.md and docs/data.md against the code.

Every number, name, unit and range those pages quote is parsed from the markdown
and compared with what the code computes or defines; and no file of the project
points at the shared folder beside it, which a clone does not have. Modules that
are slow to import (the report, the validation) are read with ``ast`` instead.
"""

from __future__ import annotations

import ast
import copy
import dataclasses
import inspect
import math
import re
import subprocess
from decimal import Decimal
from pathlib import Path

import pytest
import yaml

from calib.io import mcap_json, mcap_ros2
from calib.io._mcap_common import GAP_PERIODS
from calib.io.mapping import UNITS as MAP_UNITS
from calib.io.run import CHANNEL_UNITS, Run
from calib.model import mechanics as m
from calib.model.params import (
    CONTROLLER_KEYS,
    DEFAULT_NODE,
    PLANT_KEYS,
    ControllerParams,
    Gains,
    ParameterFileError,
    PlantParams,
    load_params,
    params_from_yaml_dict,
)
from calib.model.ros2 import ros2_problems
from calib.sim.config import ControlExtras, SimConfig

ROOT = Path(__file__).resolve().parents[1]
MODEL = (ROOT / "docs" / "model.md").read_text(encoding="utf-8")
DATA = (ROOT / "docs" / "data.md").read_text(encoding="utf-8")
SHIPPED = ROOT / "calib" / "data" / "paper-table1.yaml"
P = PlantParams()
C = ControllerParams()
V_CHECK = 0.010  # m/s of worm surface speed, where model.md tabulates its check values


# --------------------------------------------------------------------------- helpers


def tol(printed: str) -> float:
    """Half a unit in the last digit printed."""
    return 0.5 * 10.0 ** Decimal(printed).as_tuple().exponent


def close(printed: str, value: float) -> bool:
    """``value`` rounds to the ``printed`` number (to its last digit)."""
    return abs(float(printed) - value) <= tol(printed) * (1 + 1e-9)


def find(pattern: str, text: str) -> str:
    """The first group of ``pattern`` in ``text`` (whitespace in the pattern matches any)."""
    found = re.search(pattern.replace(" ", r"\s+"), text)
    assert found is not None, f"not in the docs: {pattern!r}"
    return found.group(1)


def table(text: str, *header: str) -> list[list[str]]:
    """Body rows (cells stripped, backticks removed) of the table with this header."""
    lines = text.splitlines()
    want = [h.lower() for h in header]
    for i, line in enumerate(lines):
        cells = [c.strip().lower() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells == want:
            rows = []
            for row in lines[i + 2 :]:
                if not row.startswith("|"):
                    break
                rows.append([c.strip().replace("`", "") for c in row.strip().strip("|").split("|")])
            return rows
    raise AssertionError(f"no table with header {header}")


def code_constant(relpath: str, name: str):
    """A module-level literal of a module, read without importing it."""
    tree = ast.parse((ROOT / relpath).read_text(encoding="utf-8"))
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
        if any(isinstance(t, ast.Name) and t.id == name for t in targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f"{relpath}: no constant {name}")


def unit(text: str) -> str:
    return text.replace("²", "^2").strip()


def link_speed(v: float) -> float:
    return v * math.tan(P.gamma) / P.r_theta


def shipped_doc() -> dict:
    return yaml.safe_load(SHIPPED.read_text(encoding="utf-8"))


# --------------------------------------------------------------------------- model.md


def test_reduction_ratio_and_speeds():
    assert close(find(r"N = ([0-9.]+) \(both worms", MODEL), P.N)
    assert close(find(r"N = ([0-9.]+) \(both worms", MODEL), P.N_beta)
    xdot = float(m.worm_speed(1.0, P.r_theta, P.gamma))
    assert close(find(r"`xdot = r_theta thetadot / tan\(gamma\)`, ([0-9.]+) m/s", MODEL), xdot)
    v_s = find(r"`v_s = xdot / cos\(gamma\)`, ([0-9.]+) m/s per rad/s", MODEL)
    assert close(v_s, xdot / math.cos(P.gamma))
    # the Stribeck speed and the self-locking margin quoted with them
    assert close(find(r"far above `epsilon` = ([0-9.]+) mm/s", MODEL), P.epsilon * 1e3)
    assert close(find(r"`mu > tan\(gamma\)`, ([0-9.]+) with Table 1", MODEL), math.tan(P.gamma))


def test_check_values_table():
    rows = {r[0]: r[1:] for r in table(MODEL, "quantity", "moving + (s = +1)", "moving - (s = -1)")}
    assert set(rows) == {"1/Delta_a", "1/Delta_b", "J_T (kg m^2)", "C_T (N m s/rad)"}
    for k, s in enumerate((+1.0, -1.0)):
        thd = s * link_speed(V_CHECK)
        da, db = m.deltas_of(P, thd)
        assert close(rows["1/Delta_a"][k], 1.0 / da)
        assert close(rows["1/Delta_b"][k], 1.0 / db)
        assert close(rows["J_T (kg m^2)"][k], m.J_T_of(P, thd))
        assert close(rows["C_T (N m s/rad)"][k], m.C_T_of(P, thd))
    assert close(find(r"10 mm/s of worm surface speed is ([0-9.]+) rad/s", MODEL), link_speed(0.01))
    # "J_theta is 0.5 % to 1.6 % of |J_T|"
    lo, hi = (find(p, MODEL) for p in (r"`J_theta` is ([0-9.]+) % to", r"% to ([0-9.]+) % of"))
    shares = sorted(100 * P.J_theta / abs(m.J_T_of(P, s * link_speed(V_CHECK))) for s in (1, -1))
    assert close(lo, shares[0]) and close(hi, shares[1])


def test_table1_is_the_code_and_the_shipped_file():
    rows = table(MODEL, "key", "paper", "value", "unit")
    keys = [r[0] for r in rows]
    table1 = [k for k in PLANT_KEYS if k not in ("backlash", "end_float_compliance",
                                                   "link_compliance")]  # fmt: skip
    assert keys == table1
    shipped = load_params(SHIPPED).plant
    units = code_constant("calib/model/params.py", "PLANT_UNITS")
    for key, _paper, value, u in rows:
        assert float(value) == getattr(P, key), key  # the paper's digits, exactly
        assert float(value) == getattr(shipped, key), key
        assert u == unit(units[key]), key


def test_table2_gains_and_K_u():
    rows = {r[0]: r[2] for r in table(MODEL, "gain", "paper", "value")}
    assert list(rows) == [f.name for f in dataclasses.fields(Gains)]
    shipped = load_params(SHIPPED).controller
    for gain, value in rows.items():
        for g in (Gains(), C.alpha_unwinding, C.beta_unwinding,
                  shipped.alpha_unwinding, shipped.beta_unwinding):  # fmt: skip
            assert float(value) == getattr(g, gain), gain
    k_u = find(r"`K_u` = ([0-9.]+) rad/\(s N m\)", MODEL)
    assert float(k_u) == C.K_u == shipped.K_u


def test_hardware_and_results_tables():
    hw = {r[0]: r[1] for r in table(MODEL, "item", "value")}
    cfg = SimConfig()
    assert float(find(r"^(\d+) Hz", hw["control loop"])) == C.rate_hz
    counts = find(r"^([0-9 ]+) counts/rev", hw["link encoder"]).replace(" ", "")
    assert int(counts) == cfg.link_counts
    assert close(find(r"\(([0-9.]+) rad/count\)", hw["link encoder"]), cfg.res_link)
    assert int(find(r"^(\d+)-bit", hw["analogue I/O"])) == cfg.adc_bits
    assert float(find(r"([0-9.]+) N m at the gearbox", hw["motors"])) == C.torque_limit
    lever = code_constant("calib/measure/static.py", "DEFAULT_LEVER_M")
    assert float(find(r"^([0-9.]+) m$", hw["link length to the tool tip"])) == lever

    res = {r[0]: r[1] for r in table(MODEL, "result", "value")}
    paper_error = code_constant("calib/validation/criteria.py", "PAPER_ERROR")
    bound = find(r"below \+-([0-9.]+) rad", res["dual worm: tracking error while moving"])
    assert float(bound) == paper_error
    assert float(find(r"paper's tracking bound, ([0-9.e-]+) rad", MODEL)) == paper_error
    table3 = code_constant("calib/report/inputs.py", "TABLE3")
    for force, total, end_float, link in table3:
        key = f"static tip deflection at {lever:g} m, {force:g} N: total, end-float, link/shaft"
        printed = [float(x) * 1e-3 for x in res[key].removesuffix(" mm").split(", ")]
        assert printed == pytest.approx([total, end_float, link], rel=1e-12)


def test_simulation_facts():
    cfg = SimConfig()
    count = cfg.res_link * C.rate_hz  # rad/s of one count per period
    assert close(find(r"at 600 Hz is a ([0-9.]+) rad/s", MODEL), count)
    assert close(find(r"`Kd = 100` turns it into ([0-9.]+) rad/s\^2", MODEL), C.alpha_unwinding.Kd
                 * count)  # fmt: skip
    finer = cfg.res_link / (cfg.res_worm / P.N)
    assert close(find(r"these are ([0-9.]+) times finer", MODEL), finer)
    per = find(r"([0-9.]+) rad/s\^2 per 0.05 N m", MODEL)
    assert close(per, 0.05 / (P.J_alpha * P.N))
    assert float(find(r"about ([0-9.]+) N m \(the shipped", MODEL)) == (
        load_params(SHIPPED).controller.follower_torque
    )
    one = find(r"One link count \(([0-9.e-]+) rad\)", MODEL)
    assert close(one, cfg.res_link)
    step = find(r"times `Kp = 5000` is a ([0-9.]+) rad/s\^2", MODEL)
    assert close(step, cfg.res_link * C.alpha_unwinding.Kp)
    extras = ControlExtras()
    assert float(find(r"low-passes at (\d+) Hz", MODEL)) == extras.velocity_cutoff_hz
    assert extras.velocity_source == "worm"
    tooth = find(r"`SimConfig.k_tooth`, ([0-9.e]+) N m/rad", MODEL)
    assert float(tooth) == cfg.k_tooth


def test_mechanics_functions_named_in_model_md():
    """model.md names every public function of calib.model.mechanics, and only real ones."""
    quoted = set(re.findall(r"`(\w+)`", MODEL))
    public = {n for n, f in inspect.getmembers(m, inspect.isfunction)
              if f.__module__ == m.__name__ and not n.startswith("_")}  # fmt: skip
    assert sorted(public - quoted) == []
    named = {n for n in quoted if n.endswith(("_of", "_factor")) or n.startswith("breakaway_")}
    assert sorted(n for n in named if n not in public) == []


# --------------------------------------------------------------------------- data.md


def test_canonical_channels_and_units():
    rows = table(DATA, "channel", "unit", "needed for", "meaning")
    assert [r[0] for r in rows] == list(CHANNEL_UNITS)
    assert {r[0]: r[1] for r in rows} == CHANNEL_UNITS


def test_json_topics_and_ros2_topics():
    rows = table(DATA, "topic", "keys")
    doc = {r[0]: [k.strip() for k in r[1].replace("optional", "").split(",")] for r in rows}
    assert doc == {topic: list(keys) for topic, (_, keys) in mcap_json.TOPICS.items()}
    for topic, types in mcap_ros2.TOPIC_TYPES.items():
        assert f"`{topic}`, `{types[0]}`" in DATA, topic
    for joint in (mcap_ros2.JOINT_NAME, *mcap_ros2.WORMS):
        assert f"`{joint}`" in DATA, joint
    assert f"`{mcap_ros2.DEFAULT_SOURCES['tau_u'][2]}` = `tau_u`" in DATA
    record = code_constant("calib/io/_mcap_common.py", "METADATA_NAME")
    assert f"MCAP metadata record named `{record}`" in " ".join(DATA.split())


def test_gap_tolerance_and_mapping_units():
    gap = float(find(r"longer than (\d+) sample periods", DATA))
    assert gap == GAP_PERIODS
    assert gap == inspect.signature(Run.segments).parameters["tolerance_periods"].default
    assert float(find(r"fewer than one sample per (\d+) theta", DATA)) == GAP_PERIODS
    units = find(r"Units \(`calib/io/mapping.py`, `UNITS`\):((?s:.*?)) A unit of the", DATA)
    groups = re.findall(r"`([^`]+)`", units)
    assert groups == [" ".join(v) for v in MAP_UNITS.values()]


def _parameter_rows() -> dict[str, tuple[str, str]]:
    return {r[0]: (r[1], r[2]) for r in table(DATA, "key", "unit", "range")}


def test_parameter_keys_and_units():
    rows = _parameter_rows()
    expected = [f"plant.{k}" for k in PLANT_KEYS]
    for k in CONTROLLER_KEYS:
        if k.endswith("_unwinding"):
            expected += [f"controller.{k}.{g.name}" for g in dataclasses.fields(Gains)]
        else:
            expected.append(f"controller.{k}")
    assert sorted(rows) == sorted(expected)
    units = code_constant("calib/model/params.py", "PLANT_UNITS")
    for key in PLANT_KEYS:
        assert rows[f"plant.{key}"][0] == unit(units[key]), key
    assert find(r"its name defaults to `(\w+)`", DATA) == DEFAULT_NODE


def _with(doc: dict, dotted: str, value) -> dict:
    out = copy.deepcopy(doc)
    node = out[DEFAULT_NODE]["ros__parameters"]
    *parents, last = dotted.split(".")
    for part in parents:
        node = node[part]
    if value is _MISSING:
        del node[last]
    else:
        node[last] = value
    return out


_MISSING = object()


def _accepted(doc: dict) -> bool:
    try:
        params_from_yaml_dict(Path("doc.yaml"), doc)
    except ParameterFileError:
        return False
    return True


def _bound(text: str, doc: dict) -> float:
    node = doc[DEFAULT_NODE]["ros__parameters"]
    if text == "pi/4":
        return math.pi / 4
    if text in ("torque_limit",):
        return node["controller"][text]
    if text.startswith("mu_"):
        return node["plant"][text]
    return float(text)


@pytest.mark.parametrize("key", sorted(_parameter_rows()))
def test_parameter_range_is_what_load_params_enforces(key: str):
    """Each documented range: its edges accepted or refused as written, the key required."""
    base = _with(_with(shipped_doc(), "controller.follower_torque", 0.0),
                 "controller.hold_torque", 0.0)  # fmt: skip
    assert _accepted(base)
    assert not _accepted(_with(base, key, _MISSING))  # required
    assert not _accepted(_with(base, key, "1.0"))  # numeric
    spec = _parameter_rows()[key][1]
    eps = 1e-9
    if spec.startswith((">", "<")):
        op, edge = spec.split()
        lo, hi, lo_closed, hi_closed = _bound(edge, base), None, op == ">=", False
    else:
        found = re.fullmatch(r"([\[(])(.+), (.+)([\])])", spec)
        assert found is not None, spec
        lo, hi = _bound(found.group(2), base), _bound(found.group(3), base)
        lo_closed, hi_closed = found.group(1) == "[", found.group(4) == "]"
    assert _accepted(_with(base, key, lo)) == lo_closed, (key, lo)
    assert not _accepted(_with(base, key, lo - eps * max(1.0, abs(lo)))), (key, lo)
    assert _accepted(_with(base, key, lo + eps * max(1.0, abs(lo)))), (key, lo)
    if hi is not None:
        assert _accepted(_with(base, key, hi)) == hi_closed, (key, hi)
        assert not _accepted(_with(base, key, hi + eps)), (key, hi)
        assert _accepted(_with(base, key, hi - eps)), (key, hi)


def test_example_file_is_the_shipped_file():
    found = re.search(r"```yaml\n(dual_worm_joint:\n.*?)```", DATA, re.S)
    assert found is not None
    text = found.group(1)
    assert yaml.safe_load(text) == shipped_doc()
    assert ros2_problems(text) == []
    assert params_from_yaml_dict(Path("example"), yaml.safe_load(text)).node == DEFAULT_NODE


def test_optional_controller_keys():
    from calib.model.params import OPTIONAL_CONTROLLER

    rows = table(DATA, "key", "default", "unit", "range", "meaning")
    fields = {f.name: f.default for f in dataclasses.fields(ControlExtras)}
    assert [r[0] for r in rows] == list(fields)
    assert list(OPTIONAL_CONTROLLER) == list(fields)
    for key, default, _unit, spec, _meaning in rows:
        expected = fields[key]
        assert (float(default) if isinstance(expected, float) else default) == expected, key
        checked = OPTIONAL_CONTROLLER[key]
        text = ", ".join(checked) if isinstance(checked, tuple) else checked.text()
        assert spec == text, key  # issue 16, P3: the documented range is the one enforced


# --------------------------------------------------------------------------- links


def _project_files() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
            cwd=ROOT, capture_output=True, text=True, check=True, timeout=30,
        ).stdout.split("\n")  # fmt: skip
        files = [ROOT / f for f in out if f]
    except (OSError, subprocess.SubprocessError):
        skip = {".git", ".venv", "__pycache__", "out", "build", "dist"}
        files = [p for p in ROOT.rglob("*") if not skip & set(p.relative_to(ROOT).parts)]
    binary = (".mcap", ".gz", ".png", ".db3", ".sqlite", ".pyc")
    return [f for f in files if f.is_file() and not f.name.lower().endswith(binary)]


def test_no_file_points_at_the_shared_folder():
    """A clone has no ../shared: nothing may link it, nor name its MODEL/DATA pages."""
    needles = ["../" + "shared/", "shared/" + "docs", "MODEL" + ".md", "DATA" + ".md"]
    files = _project_files()
    assert any(f.name == "README.md" for f in files) and len(files) > 50
    hits = []
    for f in files:
        text = f.read_text(encoding="utf-8", errors="replace")
        hits += [f"{f.relative_to(ROOT)}: {n}" for n in needles if n in text]
    assert not hits


def _anchors(page: Path) -> set[str]:
    """GitHub's anchors of a page's headings (lower case, punctuation dropped, spaces to -)."""
    text = re.sub(r"^```.*?^```", "", page.read_text(encoding="utf-8"), flags=re.M | re.S)
    heads = re.findall(r"^#+ (.+)$", text, re.M)
    return {re.sub(r"[^\w\- ]", "", h.lower()).replace(" ", "-") for h in heads}


def test_relative_links_in_readme_and_docs_resolve():
    """Every relative link of the README and docs/ names a file, and a heading there."""
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    assert ROOT / "docs" / "model.md" in pages and ROOT / "docs" / "data.md" in pages
    broken = []
    for page in pages:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text(encoding="utf-8")):
            path, _, anchor = target.partition("#")
            if "://" in target:
                continue
            dest = page.parent / path if path else page
            if not dest.exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                broken.append(f"{page.relative_to(ROOT)}: {target} (no such heading)")
    assert not broken
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "(docs/model.md)" in readme and "(docs/data.md)" in readme


def test_numbers_are_floats_in_the_ranges():
    """The ranges table uses numbers the parser reads as such (guards _bound)."""
    for key, (_, spec) in _parameter_rows().items():
        assert re.fullmatch(r"(>=?|<=?) -?[0-9.]+|[\[(][^,]+, [^\])]+[\])]", spec), key


def test_no_merge_conflict_markers_in_the_repo():
    """A merge left half-done shows as <<<<<<< / >>>>>>> lines; none may be committed."""
    out = subprocess.run(["git", "grep", "-nE", "^(<<<<<<<|>>>>>>>) "], cwd=ROOT,
                         capture_output=True, text=True, check=False)  # fmt: skip
    assert out.stdout == ""
