#!/usr/bin/env python3
"""Route batches and the compiled network cache on Braunschweig, as a route engineer runs them.

1. One query, a fresh process (``gbe route --net NET --from A --to B --json``), with a cold cache (the
   net read with sumolib) and a warm one (the compiled net from the cache): wall time, median of 3.
   Goal: the second process on the same net reaches its route in <= 1 s.
2. One ``gbe route --od FILE --out FILE.csv`` process over 100 random OD pairs in the largest strongly
   connected part, warm cache: wall time against one single query's (the cold one, what a query cost
   before the cache, and the warm one).  Goal: < 3x one single query's wall time.
3. The batch's rows against 100 single queries (``--json``, in this process): identical objects.
4. The batch's ``--rou`` file driven by SUMO (libsumo, ``-r``): every vehicle keeps its planned edges
   and its driven length (tripinfo ``routeLength``) matches the planned distance.
   Goals: 100 % of the edges, length within 0.2 %.

Real networks: ``../shared/realdata/nets`` or ``$GBE_REALDATA_NETS``; skipped without them.

    python benchmarks/bench_route_batch.py [--quick]
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.realdata import bench_main, nets_dir, skipped  # noqa: E402

NET = "brunswick.net.xml.gz"


def _gbe(argv: list[str], env: dict) -> float:
    """Wall time (s) of one ``gbe`` process."""
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "gbe_filters.replay", *argv], env=env, check=True, capture_output=True
    )
    return time.perf_counter() - t0


def _pairs(net_path: Path, n: int, seed: int = 7) -> list[tuple[str, str]]:
    from scipy.sparse.csgraph import connected_components

    from gbe_filters.router.netcache import load_network

    net = load_network(net_path)
    _, label = connected_components(net.csr(), directed=True, connection="strong")
    big = np.flatnonzero(label == np.argmax(np.bincount(label)))
    rng = np.random.default_rng(seed)
    return [tuple(net.edge_ids[int(k)] for k in rng.choice(big, 2, replace=False)) for _ in range(n)]


def _drive(net_path: Path, rou: Path, tmp: Path) -> dict:
    import libsumo
    import sumolib

    planned = {r.id: r.edges.split() for r in sumolib.xml.parse(str(rou), "route")}
    dist = {
        v.id: float(next(p.value for p in v.param if p.key == "gbe.distance_m"))
        for v in sumolib.xml.parse(str(rou), "vehicle")
    }
    tripinfo = tmp / "tripinfo.xml"
    libsumo.start(["sumo", "-n", str(net_path), "-r", str(rou), "--tripinfo-output", str(tripinfo),
                   "--no-step-log", "--no-warnings", "--time-to-teleport", "-1"])  # fmt: skip
    kept = dict.fromkeys(planned, True)
    try:
        while libsumo.simulation.getMinExpectedNumber() > 0:
            libsumo.simulationStep()
            for v in libsumo.vehicle.getIDList():
                road = libsumo.vehicle.getRoadID(v)
                kept[v] &= list(libsumo.vehicle.getRoute(v)) == planned[v] and (
                    road.startswith(":") or road in planned[v]
                )
    finally:
        libsumo.close()
    trips = {t.id: float(t.routeLength) for t in sumolib.xml.parse(str(tripinfo), "tripinfo")}
    errs = [abs(trips[v] - dist[v]) / dist[v] for v in trips]
    return {
        "vehicles": len(planned),
        "arrived": len(trips),
        "edges_kept_pct": 100.0 * sum(kept[v] for v in trips) / len(planned),
        "max_length_error_pct": 100.0 * max(errs),
    }


def run(quick: bool = False) -> dict:
    net_path = nets_dir() / NET
    if not net_path.exists():
        return skipped("bench_route_batch", nets_dir())
    n = 10 if quick else 100
    with tempfile.TemporaryDirectory(prefix="gbe_bench_route_") as d:
        tmp = Path(d)
        env = {**os.environ, "GBE_CACHE_DIR": str(tmp / "cache"), "MPLBACKEND": "Agg"}
        os.environ["GBE_CACHE_DIR"] = env["GBE_CACHE_DIR"]
        pairs = _pairs(net_path, n)  # warms the cache of this process's load (same key as the CLI's)
        (a, b) = pairs[0]
        single = ["route", "--net", str(net_path), "--from", a, "--to", b, "--json"]
        reps = 1 if quick else 3
        cold = statistics.median(_gbe([*single, "--no-cache"], env) for _ in range(reps))
        warm = statistics.median(_gbe(single, env) for _ in range(reps))
        od = tmp / "od.csv"
        od.write_text("id,from,to\n" + "".join(f"t{k},{o},{t}\n" for k, (o, t) in enumerate(pairs)))
        out, rou = tmp / "out.json", tmp / "trips.rou.xml"
        batch = statistics.median(
            _gbe(
                ["route", "--net", str(net_path), "--od", str(od), "--out", str(out), "--rou", str(rou)], env
            )
            for _ in range(reps)
        )
        rows = {r["id"]: r for r in json.loads(out.read_text())["rows"]}
        from gbe_filters.replay.cli import main

        same = 0
        for k, (o, t) in enumerate(pairs):
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                main(["route", "--net", str(net_path), "--from", o, "--to", t, "--json"])
            row = dict(rows[f"t{k}"])
            row.pop("id")
            same += row == json.loads(buf.getvalue())
        sumo = _drive(net_path, rou, tmp)
    return {
        "benchmark": "bench_route_batch",
        "net": NET,
        "pairs": n,
        "rows": [
            {"name": f"{NET}: one query, fresh process, cold cache (sumolib read)", "wall_s": cold},
            {"name": f"{NET}: one query, fresh process, warm cache (goal <= 1 s)", "wall_s": warm},
            {
                "name": f"{NET}: {n} OD pairs in one --od process vs one warm single query (goal < 3x)",
                "wall_s": batch,
                "ratio": batch / warm,
                "goal": 3.0,
            },
            {"name": f"{NET}: the same vs one cold single query", "ratio": batch / cold},
            {"name": f"{NET}: batch rows identical to single queries", "identical": same, "of": n},
            {
                "name": f"{NET}: --rou of the batch driven by SUMO (goals 100 % edges, length <= 0.2 %)",
                **sumo,
            },
        ],
    }


if __name__ == "__main__":
    bench_main(run, __doc__, "10 pairs, one repetition")
