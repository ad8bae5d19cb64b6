"""Run every benchmark, write benchmarks/results.json and benchmarks/results.md.

Each ``benchmarks/bench_*.py`` exposes ``run(quick: bool) -> dict`` with at
least ``benchmark`` and ``rows`` (a list of dicts with ``name`` and, for a
ratio row, ``ratio`` and ``goal``).  Ratios are measured in the same run
against the library a user would otherwise pick.

Usage: python -m benchmarks [--quick] [--only NAME ...] [--update]

``--update`` keeps the other benchmarks' entries of the existing results file
and replaces only those run (each entry records when it ran, ``ran_at``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def machine() -> dict:
    info = {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": os.cpu_count()}
    try:
        import numpy as np

        info["numpy"] = np.__version__
    except ImportError:  # pragma: no cover
        pass
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info


RUN_LAST = ("bench_fleet",)
"""Benchmarks that start worker processes run last, so their shutdown does not slow the others."""


def discover() -> list[str]:
    names = sorted(p.stem for p in HERE.glob("bench_*.py"))
    return [n for n in names if n not in RUN_LAST] + [n for n in names if n in RUN_LAST]


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return "" if v is None else str(v)


def markdown(results: list[dict], info: dict) -> str:
    lines = [
        "| benchmark | measurement | value | ratio | goal |",
        "|---|---|---|---|---|",
    ]
    for res in results:
        for row in res.get("rows", []):
            nums = [
                k
                for k in row
                if k not in ("name", "ratio", "goal")
                and isinstance(row[k], (int, float))
                and not isinstance(row[k], bool)
            ]
            value = ", ".join(
                f"{k.replace('_per_', '/').replace('_', ' ')} {_fmt(row[k])}" for k in nums[-4:]
            )
            ratio = f"{row['ratio']:.2f}x" if isinstance(row.get("ratio"), (int, float)) else ""
            lines.append(
                f"| {res.get('benchmark', '?')} | {row['name']} | {value} | {ratio} | {row.get('goal', '')} |"
            )
    lines.append("")
    lines.append("Machine: " + ", ".join(f"{k}={v}" for k, v in info.items()))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (smoke test)")
    ap.add_argument("--only", nargs="*", help="benchmark module names (e.g. bench_kriging)")
    ap.add_argument("--out", default=str(HERE / "results.json"))
    ap.add_argument(
        "--update", action="store_true", help="keep the other benchmarks' results in --out, replace those run"
    )
    args = ap.parse_args(argv)
    sys.path.insert(0, str(HERE.parent))
    names = args.only or discover()
    results = []
    for name in names:
        mod = importlib.import_module(f"benchmarks.{name}")
        t = time.perf_counter()
        print(f"[{name}] running{' (quick)' if args.quick else ''} ...", file=sys.stderr, flush=True)
        res = mod.run(quick=args.quick)
        res.setdefault("benchmark", name)
        res["wall_s"] = round(time.perf_counter() - t, 2)
        res["ran_at"] = time.strftime("%Y-%m-%d %H:%M", time.gmtime())
        results.append(res)
    info = machine()
    out = Path(args.out)
    if args.update and out.exists():
        ran = {r["benchmark"]: r for r in results}
        old = json.loads(out.read_text()).get("results", [])
        kept = [ran.pop(r["benchmark"], r) for r in old]
        results = kept + list(ran.values())
    out.write_text(json.dumps({"machine": info, "quick": args.quick, "results": results}, indent=1))
    md = markdown(results, info)
    out.with_suffix(".md").write_text(md + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
