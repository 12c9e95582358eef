"""The property tests of tests/test_properties.py, run longer than in CI (issue 16).

    python benchmarks/fuzz_long.py              # scale 50, writes RESULTS.md
    python benchmarks/fuzz_long.py --scale 5    # shorter

Runs ``pytest tests/test_properties.py`` with ``CALIB_FUZZ_SCALE`` (the example
counts of CI times the scale) and hypothesis' statistics, and records the
examples each test ran and the wall time. The CI run (scale 1) is recorded too.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
ROOT = Path(__file__).resolve().parents[1]


def run(scale: float) -> tuple[float, dict[str, int], str]:
    """Wall s, examples per test, and pytest's summary line."""
    env = {**os.environ, "CALIB_FUZZ_SCALE": str(scale)}
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
         "--hypothesis-show-statistics", "tests/test_properties.py"],
        cwd=ROOT, env=env, capture_output=True, text=True, check=False,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    counts: dict[str, int] = {}
    current = None
    for line in out.stdout.splitlines():
        m = re.match(r"tests/test_properties.py::(\w+):", line.strip())
        if m:
            current = m.group(1)
        m = re.search(r"(\d+) passing, (\d+) failing, and (\d+) invalid", line)
        if m and current:
            counts[current] = counts.get(current, 0) + sum(int(g) for g in m.groups())
    summary = out.stdout.strip().splitlines()[-1] if out.stdout.strip() else out.stderr[-300:]
    if out.returncode != 0:
        print(out.stdout[-5000:], file=sys.stderr)
    return wall, counts, summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=50.0)
    ap.add_argument("--print", action="store_true", help="print only, do not write RESULTS.md")
    args = ap.parse_args()
    results = {scale: run(scale) for scale in (1.0, args.scale)}
    tests = sorted({t for _, counts, _ in results.values() for t in counts})
    lines = ["| test | " + " | ".join(f"examples, scale {s:g}" for s in results) + " |",
             "| --- |" + " --- |" * len(results)]  # fmt: skip
    for t in tests:
        lines.append(f"| {t} | " + " | ".join(str(c.get(t, 0)) for _, c, _ in results.values())
                     + " |")  # fmt: skip
    totals = [sum(c.values()) for _, c, _ in results.values()]
    lines.append("| total | " + " | ".join(str(n) for n in totals) + " |")
    walls = ", ".join(f"scale {s:g}: {w:.0f} s ({summ})" for s, (w, _, summ) in results.items())
    body = (
        "`python benchmarks/fuzz_long.py`: tests/test_properties.py (hypothesis) with "
        "`CALIB_FUZZ_SCALE` = 1 (what `.ci/run` runs) and longer. Examples counted by "
        "hypothesis' statistics (passing + failing + invalid).\n\n"
        + "\n".join(lines)
        + f"\n\nWall time (pytest, whole file): {walls}."
    )
    print(body)
    if not args.print:
        from _results import write_section

        write_section("Property tests (fuzz_long.py)", body)


if __name__ == "__main__":
    main()
