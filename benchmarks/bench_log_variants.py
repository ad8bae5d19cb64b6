"""Logs as they come: the shared real logs rewritten as other logger versions write them, read again.

For every shared LeafSpy log and BMW i3 trip the distance (trapezoid of speed) and net energy (of
power) read from the file are compared with those read from variants of it (goal: every variant within
0.5 % of the original, issue 24):

* ``appended``: from half the rows on, three more unnamed fields per row (an app update, no new header);
* ``new header``: the same with a header line naming them, halfway (the app restarted);
* ``header-less``: no header line (LeafSpy only: its columns are by position);
* ``header-less 165``: no header, every row padded to 165 fields;
* ``reordered header`` (i3): halfway, a header with the columns in reverse order and the rows to match.

Skipped without ``../shared/realdata``.

Usage: python benchmarks/bench_log_variants.py [--quick] [--json]
"""

from __future__ import annotations

import gzip
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benchmarks.realdata import bench_main, drives_dir, skipped


def totals(path: Path, profile: str) -> tuple[float, float, int]:
    from gbe_filters.drivers.csv_log import read_csv_log

    tel, r = read_csv_log(path, profile)
    dt = np.diff(tel.t)
    ok = dt <= 30.0  # the segmenter's gap limit: distance across a longer gap is unknown
    d = float(np.sum((0.5 * (tel.speed_ms[1:] + tel.speed_ms[:-1]) * dt)[ok]))
    e = float(np.sum((0.5 * (tel.power_w[1:] + tel.power_w[:-1]) * dt)[ok]))
    return d, e, r.stats.total


def leaf_variants(lines: list[str]) -> dict[str, list[str]]:
    if not lines[0].startswith("Date/Time"):  # a log without its header (two shared ones): rows only
        rows = [ln for ln in lines if ln.strip()]
        return {"header-less 165": [r + ",0" * max(165 - len(r.split(",")), 0) for r in rows]}
    head, rows = lines[0], [ln for ln in lines[1:] if ln.strip()]
    half = len(rows) // 2
    extra = ",".join(f"New{k}" for k in range(3))
    width = max(len(r.split(",")) for r in rows)
    return {
        "appended": [head, *rows[:half], *(r + ",0,0,0" for r in rows[half:])],
        "new header": [head, *rows[:half], f"{head},{extra}", *(r + ",0,0,0" for r in rows[half:])],
        "header-less": rows,
        "header-less 165": [r + ",0" * max(165 - len(r.split(",")), 0) for r in rows]
        if width <= 165
        else rows,
    }


def i3_variants(lines: list[str]) -> dict[str, list[str]]:
    head, rows = lines[0], [ln for ln in lines[1:] if ln.strip()]
    half = len(rows) // 2

    def rev(line: str) -> str:
        return ";".join(reversed(line.split(";")))

    return {
        "appended": [head, *rows[:half], *(r + ";0;0;0" for r in rows[half:])],
        "new header": [head, *rows[:half], head + ";New0;New1;New2", *(r + ";0;0;0" for r in rows[half:])],
        "reordered header": [head, *rows[:half], rev(head), *(rev(r) for r in rows[half:])],
    }


def run(quick: bool = False) -> dict:
    drives = drives_dir()
    if not drives.is_dir():
        return skipped("log_variants", drives)
    t0 = time.perf_counter()
    rows: list[dict] = []
    sets = {}
    for name, profile, glob, make, enc in (
        ("leaf-leafspy-cr", "leafspy", "Log_*.csv.gz", leaf_variants, "latin-1"),
        ("bmw-i3-tum", "tum-i3", "Trip*.csv.gz", i3_variants, "latin-1"),
    ):
        files = sorted((drives / name).glob(glob))[: 3 if quick else None]
        worst: dict[str, float] = {}
        lost: dict[str, int] = {}
        with tempfile.TemporaryDirectory() as tmp:
            for f in files:
                d0, e0, _ = totals(f, profile)
                lines = gzip.decompress(f.read_bytes()).decode(enc).splitlines()
                for kind, text in make(lines).items():
                    if kind.startswith("_"):
                        continue
                    p = Path(tmp) / "v.csv.gz"
                    p.write_bytes(gzip.compress(("\n".join(text) + "\n").encode(enc), 1))
                    d, e, bad = totals(p, profile)
                    rel = max(abs(d / d0 - 1) if d0 else abs(d), abs(e / e0 - 1) if e0 else abs(e))
                    worst[kind] = max(worst.get(kind, 0.0), rel)
                    lost[kind] = lost.get(kind, 0) + bad
        sets[name] = {"files": len(files), "worst_rel": worst, "rows_skipped": lost}
        for kind, w in worst.items():
            rows.append(
                {
                    "name": f"{name}: {kind}, {len(files)} files: worst relative distance/energy difference",
                    "worst_pct": round(100 * w, 4),
                    "goal": "<= 0.5%",
                    "met": w <= 5e-3,
                }
            )
    return {"benchmark": "log_variants", "rows": rows, "sets": sets, "seconds": time.perf_counter() - t0}


def main() -> None:
    bench_main(run, __doc__, "three files per set")


if __name__ == "__main__":
    main()
