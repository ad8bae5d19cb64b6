#!/usr/bin/env python3
"""Eco-router speed: re-weight, query, and the ratio against sumolib's own search.

Figures (issue 5):

* re-weight all edges (``update_environment``) on Bad Hersfeld: goal <= 20 ms median;
* one query = re-weight + search + path (``update_environment`` + ``route``): goal <= 50 ms;
* sumolib's ``net.getShortestPath`` on the same (non-negative, reduced) edge
  weights, same origin/destination pairs: ratio sumolib / ours, goal >= 5x
  (both the full query and the search alone are compared);
* a ~40k-edge grid built with eclipse-sumo's ``netgenerate``: query <= 200 ms
  (skipped with a message when netgenerate is not installed).

Real networks come from ``../shared/realdata/nets`` (next to the repository);
without it the script says so and exits 0.  ``--quick`` is a smoke run (few
repeats, a small grid).

    python benchmarks/bench_router.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SHARED_NETS = ROOT.parent / "shared" / "realdata" / "nets"

from gbe_filters.router import Environment, Network, Router  # noqa: E402
from gbe_filters.router.search import shortest_path  # noqa: E402


def _median_ms(samples: list[float]) -> float:
    return 1e3 * statistics.median(samples)


def time_queries(router: Router, pairs: list[tuple[int, int]], rng: np.random.Generator) -> dict:
    """Median re-weight, search(+path) and full query times over ``pairs``."""
    rw, search, query = [], [], []
    for o, d in pairs:
        t0 = time.perf_counter()
        router.update_environment(wind_from=float(rng.uniform(0, 360)))
        t1 = time.perf_counter()
        router.route(o, d)
        t2 = time.perf_counter()
        rw.append(t1 - t0)
        search.append(t2 - t1)
        query.append(t2 - t0)
    return {"reweight_ms": _median_ms(rw), "search_ms": _median_ms(search), "query_ms": _median_ms(query)}


def sumolib_ratio(router: Router, net_path: Path, pairs: list[tuple[int, int]]) -> dict:
    """sumolib.getShortestPath on the router's reduced edge weights; checks both find equal costs."""
    import sumolib

    net = sumolib.net.readNet(str(net_path))
    c = router.costs
    reduced = c.energy_j - router._kappa_ref * router.network.dz  # per-edge reduced cost (see search.py)
    if reduced.min() < 0:
        return {"skipped": "negative reduced weights (sumolib's Dijkstra needs >= 0)"}
    for eid, r in zip(router.network.edge_ids, reduced, strict=True):
        net.getEdge(eid).getLength = (lambda r=float(r): r)  # sumolib's cost of an edge
    ours, theirs, mismatches = [], [], 0
    for o, d in pairs:
        t0 = time.perf_counter()
        path = shortest_path(router.network, c.energy_j, o, d, router._potential)
        t1 = time.perf_counter()
        e_o, e_d = net.getEdge(router.network.edge_ids[o]), net.getEdge(router.network.edge_ids[d])
        sp, cost = net.getShortestPath(e_o, e_d, vClass="passenger")
        t2 = time.perf_counter()
        ours.append(t1 - t0)
        theirs.append(t2 - t1)
        if sp is None or abs(cost - reduced[path].sum()) > 1e-6 * max(1.0, abs(cost)):
            mismatches += 1
    return {
        "sumolib_ms": _median_ms(theirs),
        "our_search_ms": _median_ms(ours),
        "ratio_vs_search": statistics.median(theirs) / statistics.median(ours),
        "cost_mismatches": mismatches,
    }


def random_pairs(n_edges: int, k: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    return [(int(a), int(b)) for a, b in rng.integers(0, n_edges, size=(k, 2))]


def bench_net(path: Path, repeats: int, rng: np.random.Generator, with_sumolib: bool) -> dict:
    t0 = time.perf_counter()
    network = Network.from_sumo(path)
    load_s = time.perf_counter() - t0
    router = Router(network, environment=Environment.make(-5.0, 1000.0, 10.0, "N"))
    pairs = random_pairs(network.n_edges, repeats, rng)
    res = {"net": path.name, "edges": network.n_edges, "connections": network.n_connections, "load_s": load_s}
    res.update(time_queries(router, pairs, rng))
    if with_sumolib:
        res.update(sumolib_ratio(router, path, pairs))
        if "sumolib_ms" in res:
            res["ratio_vs_query"] = res["sumolib_ms"] / res["query_ms"]
    return res


def find_netgenerate() -> str | None:
    exe = shutil.which("netgenerate")
    if exe:
        return exe
    cand = Path(sys.executable).parent / "netgenerate"
    return str(cand) if cand.exists() else None


def build_grid(n: int, out: Path) -> Path | None:
    exe = find_netgenerate()
    if exe is None:
        return None
    cmd = [exe, "--grid", "--grid.number", str(n), "--grid.length", "150", "--default.lanenumber", "1",
           "--no-turnarounds", "false", "-o", str(out)]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True)
    return out


def run(quick: bool = False, repeats: int | None = None, seed: int = 0) -> dict:
    """All figures as ``{"benchmark", "rows", ...}`` (see ``python -m benchmarks``)."""
    repeats = repeats or (5 if quick else 40)
    rng = np.random.default_rng(seed)
    hersfeld = SHARED_NETS / "bad_hersfeld.net.xml.gz"
    if not hersfeld.exists():
        msg = f"skipped: {hersfeld} not found (real networks live in ../shared next to the repository)"
        return {"benchmark": "router", "rows": [{"name": msg}], "skipped": msg}
    r = bench_net(hersfeld, repeats, rng, with_sumolib=True)
    name = f"{r['net']} ({r['edges']} edges)"
    rows = [
        {"name": f"{name}: re-weight all edges", "median_ms": r["reweight_ms"], "goal": "<= 20 ms"},
        {"name": f"{name}: search + path", "median_ms": r["search_ms"]},
        {"name": f"{name}: query = re-weight + search + path", "median_ms": r["query_ms"], "goal": "<= 50 ms"},
    ]
    if "sumolib_ms" in r:
        rows += [
            {"name": f"{name}: sumolib getShortestPath, same weights", "median_ms": r["sumolib_ms"],
             "cost_mismatches": r["cost_mismatches"]},
            {"name": "sumolib search / our search", "ratio": r["ratio_vs_search"], "goal": ">= 5x"},
            {"name": "sumolib search / our whole query (incl. re-weight)", "ratio": r["ratio_vs_query"]},
        ]  # fmt: skip
    else:
        rows.append({"name": f"sumolib comparison {r.get('skipped')}"})
    out = {"benchmark": "router", "rows": rows, "bad_hersfeld": r}
    n = 20 if quick else 100
    with tempfile.TemporaryDirectory() as td:
        grid = build_grid(n, Path(td) / f"grid{n}.net.xml.gz")
        if grid is None:
            rows.append({"name": "netgenerate grid: skipped (netgenerate not found; pip install eclipse-sumo)"})
            return out
        g = bench_net(grid, max(3, repeats // 4), rng, with_sumolib=False)
    rows.append({"name": f"netgenerate grid {n}x{n} ({g['edges']} edges): query", "median_ms": g["query_ms"],
                 "goal": "<= 200 ms at ~40k edges"})  # fmt: skip
    out["grid"] = g
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: few repeats, small grid")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print the result dict as JSON")
    args = ap.parse_args()
    res = run(args.quick, args.repeats, args.seed)
    if args.json:
        print(json.dumps(res))
        return 0
    for row in res["rows"]:
        vals = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                         for k, v in row.items() if k != "name")  # fmt: skip
        print(f"{row['name']}{': ' + vals if vals else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
