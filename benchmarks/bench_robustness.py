"""Bounded resources on absurd inputs (issue 16): wall time and peak memory of the refusal.

    python benchmarks/bench_robustness.py            # writes RESULTS.md
    python benchmarks/bench_robustness.py --print    # prints only

Cases (shared/audits/fuzz.md): L2 a sparse 1 GiB file of NULs as ``x.csv``; L3 a
valid row then NULs to 1 GiB; L3b a small ``.csv.gz`` that expands to 100 M rows;
P8 a 100 MB parameter file; P9 a FIFO and a symlink to ``/dev/zero`` as the
parameter file (and as a log). Each is read in a fresh Python process
(``calib.io.read_run`` or ``calib.model.params.load_params``), which reports
``resource.getrusage(RUSAGE_SELF).ru_maxrss`` after its imports and after the
read, and the one-line error. This process imports neither numpy nor pandas
(Linux carries ``ru_maxrss`` over fork and exec). Target: each refusal under 5 s
and 500 MB, in one line.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

TARGET_S = 5.0
TARGET_MIB = 500.0

CHILD = r"""
import json, resource, sys, time
from pathlib import Path
from calib.io import LogError, read_run
from calib.model.params import ParameterFileError, load_params
kind, path = sys.argv[1], sys.argv[2]
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
try:
    (read_run if kind == "log" else lambda p: load_params(p, node=None))(path)
    error = None
except (LogError, ParameterFileError) as exc:
    error = str(exc)
dt = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"error": error, "s": dt, "peak_kib": peak, "base_kib": base}))
"""


def _sparse(path: Path, size: int, head: bytes = b"") -> Path:
    path.write_bytes(head)
    with path.open("r+b") as f:
        f.truncate(size)
    return path


def _gzip_bomb(path: Path, rows: int) -> Path:
    block = b"0,0\n" * (1 << 20)
    with gzip.open(path, "wb", compresslevel=9) as gz:
        gz.write(b"t,theta\n")
        for _ in range(rows // (1 << 20)):
            gz.write(block)
    return path


def cases(tmp: Path) -> list[tuple[str, str, str, Path]]:
    """(row, what, kind, path) of every case, files made in ``tmp``."""
    gib = 1 << 30
    shipped = Path(__file__).resolve().parents[1] / "datasets" / "params" / "paper-table1.yaml"
    big = tmp / "big.yaml"
    with big.open("wb") as f:  # in blocks: this process must stay small (module doc)
        f.write(shipped.read_bytes())
        for _ in range(100):
            f.write(b"#" * (1 << 20))
        f.write(b"\n")
    fifo = tmp / "fifo.yaml"
    os.mkfifo(fifo)
    zero = tmp / "zero.yaml"
    zero.symlink_to("/dev/zero")
    zlog = tmp / "zero.csv"
    zlog.symlink_to("/dev/zero")
    return [
        ("L2", "1 GiB of NULs (`truncate -s 1G x.csv`)", "log", _sparse(tmp / "x.csv", gib)),
        ("L3", "a valid row, then NULs to 1 GiB", "log",
         _sparse(tmp / "f.csv", gib, b"t,theta\n0,0\n")),
        ("L3b", "`.csv.gz` expanding to 100 M rows", "log",
         _gzip_bomb(tmp / "bomb.csv.gz", 100 << 20)),
        ("P8", "a 100 MB parameter file", "params", big),
        ("P9", "a FIFO as the parameter file", "params", fifo),
        ("P9", "a symlink to /dev/zero as the parameter file", "params", zero),
        ("P9", "a symlink to /dev/zero as a log", "log", zlog),
    ]  # fmt: skip


def measure(kind: str, path: Path) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, kind, str(path)],
        capture_output=True, text=True, timeout=600, check=True,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--print", action="store_true", help="print only, do not write RESULTS.md")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for row, what, kind, path in cases(Path(tmp)):
            r = measure(kind, path)
            peak = r["peak_kib"] / 1024
            extra = (r["peak_kib"] - r["base_kib"]) / 1024
            size = path.lstat().st_size if not path.is_symlink() else 0
            err = (r["error"] or "accepted (!)").replace(tmp + "/", "")
            ok = r["error"] is not None and r["s"] < TARGET_S and peak < TARGET_MIB
            cells = [row, what, f"{size / 2**20:.1f}", f"{r['s']:.2f}", f"{peak:.0f}",
                     f"{extra:.0f}", str(len(err)), "yes" if ok else "no", err]  # fmt: skip
            rows.append("| " + " | ".join(cells) + " |")
            print(rows[-1], flush=True)
    body = (
        "`python benchmarks/bench_robustness.py`: each absurd input of shared/audits/fuzz.md "
        "read in a fresh process (`read_run` or `load_params`). Peak RSS is `ru_maxrss` "
        'after the read; "above imports" is that minus `ru_maxrss` after the imports.\n'
        f"Target (issue 16): refused in one short line, under {TARGET_S:g} s and "
        f"{TARGET_MIB:g} MB.\n\n"
        "| row | input | file MiB | s | peak RSS MiB | above imports MiB | line chars "
        "| under target | message |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
        + "\n".join(rows)
    )
    if not args.print:
        from _results import write_section

        write_section("Robustness (bench_robustness.py)", body)


if __name__ == "__main__":
    main()
