#!/usr/bin/env python3
"""Eco-router speed on the three real nets: re-weight, search, whole query, against sumolib and scipy.

Per net (Bad Hersfeld, Braunschweig, Monaco; every edge open to passenger cars,
internal junction lanes included), over random origin/destination pairs with a
path, best of ``--best`` passes of the median over the pairs (the machine is
shared: best-of-N takes out other load):

* re-weight: ``update_environment`` (new wind direction: every segment changes);
* search + path: :func:`gbe_filters.router.search.dijkstra_path` on the
  current weights (the router's ``energy_weights()``: the non-negative
  reduced arc weights it keeps from one re-weight to the next and the
  query after it computes, see the whole query);
* whole query = re-weight + ``route`` (search, path, scoring);
* sumolib's ``net.getShortestPath`` on the *same* weights (edge ``getLength``
  patched to the reduced edge cost, each connection's internal lanes to the
  arc's internal cost; cold: sumolib's routing cache is off), checked to find
  the same costs -- goal: whole query >= 5x faster;
* bare scipy ``dijkstra`` on the same reduced arc weights (matrix built
  beforehand) -- goal: our search within 1.5x of it.

Real networks come from ``../shared/realdata/nets`` next to the repository (or
``$GBE_REALDATA_NETS``);
without them the benchmark says so and is skipped.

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
NETS = {
    "bad_hersfeld": "bad_hersfeld.net.xml.gz",
    "brunswick": "brunswick.net.xml.gz",
    "monaco": "monaco_most_3d.net.xml.gz",
}

from scipy.sparse import csr_matrix  # noqa: E402
from scipy.sparse.csgraph import dijkstra  # noqa: E402

from benchmarks.realdata import nets_dir, print_rows  # noqa: E402
from gbe_filters.router import Environment, Network, Router  # noqa: E402
from gbe_filters.router.defaults import physics_model  # noqa: E402
from gbe_filters.router.search import dijkstra_path, reduced_arc_weights, shortest_path  # noqa: E402


def routable_pairs(network: Network, k: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """``k`` random (origin, destination) edge pairs with a path."""
    pairs: list[tuple[int, int]] = []
    reach: dict[int, np.ndarray] = {}
    while len(pairs) < k:
        o, d = (int(x) for x in rng.integers(0, network.n_edges, 2))
        if o not in reach:
            mask = np.zeros(network.n_edges, dtype=bool)
            mask[network.reachable_from(o)] = True
            reach[o] = mask
        if o != d and reach[o][d]:
            pairs.append((o, d))
    return pairs


def _best_median(samples: list[list[float]]) -> float:
    return 1e3 * min(statistics.median(s) for s in samples)


def time_ours(router: Router, pairs: list[tuple[int, int]], rng: np.random.Generator, best: int) -> dict:
    net = router.network
    rw, search, query = [], [], []
    for _ in range(best):
        a, b, c = [], [], []
        for o, d in pairs:
            t0 = time.perf_counter()
            router.update_environment(wind_from=float(rng.uniform(0, 360)))
            t1 = time.perf_counter()
            router.route(o, d)
            w = router.energy_weights()
            t2 = time.perf_counter()
            dijkstra_path(net, w, o, d)
            t3 = time.perf_counter()
            a.append(t1 - t0)
            c.append(t2 - t0)
            b.append(t3 - t2)
        rw.append(a)
        search.append(b)
        query.append(c)
    return {
        "reweight_ms": _best_median(rw),
        "search_ms": _best_median(search),
        "query_ms": _best_median(query),
    }


def time_scipy(router: Router, pairs: list[tuple[int, int]], best: int) -> float:
    net, c = router.network, router.costs
    w = router.energy_weights()
    assert np.array_equal(
        w, reduced_arc_weights(net, c.energy_j, router._potential, c.seg_energy_j[net.n_edges :])
    )
    g = csr_matrix((w, net.succ_indices, net.succ_indptr), shape=(net.n_edges, net.n_edges))
    runs = []
    for _ in range(best):
        ts = []
        for o, _d in pairs:
            t0 = time.perf_counter()
            dijkstra(g, directed=True, indices=o, return_predecessors=True)
            ts.append(time.perf_counter() - t0)
        runs.append(ts)
    return _best_median(runs)


def time_sumolib(router: Router, net_path: Path, pairs: list[tuple[int, int]], best: int) -> dict:
    """sumolib.getShortestPath on the router's reduced weights (see the module docstring)."""
    import sumolib

    net = router.network
    sn = sumolib.net.readNet(str(net_path), withInternal=True, maxcache=0)  # cold: no routing cache
    c = router.costs
    reduced = c.energy_j - router._kappa_ref * net.dz
    if reduced.min() < 0:
        return {"skipped": "negative reduced weights (sumolib's Dijkstra needs >= 0)"}
    for eid, r in zip(net.edge_ids, reduced, strict=True):
        sn.getEdge(eid).getLength = lambda r=float(r): r  # sumolib's cost of an edge
    arc_e = c.arc_energy_j
    for k, (a, b) in enumerate(zip(net.arc_tail, net.succ_indices, strict=True)):
        ea, eb = sn.getEdge(net.edge_ids[a]), sn.getEdge(net.edge_ids[b])
        for conn in ea.getAllowedOutgoing("passenger").get(eb, []):
            lane_id, first = conn.getViaLaneID(), True
            while lane_id:
                lane = sn.getLane(lane_id)
                length = float(arc_e[k]) if first else 0.0
                lane.getLength = lambda x=length: x
                first = False
                out = lane.getOutgoing()
                lane_id = out[0].getViaLaneID() if out else ""
    mismatches, runs = 0, []
    for rep in range(best):
        ts = []
        for o, d in pairs:
            e_o, e_d = sn.getEdge(net.edge_ids[o]), sn.getEdge(net.edge_ids[d])
            t0 = time.perf_counter()
            sp, cost = sn.getShortestPath(e_o, e_d, vClass="passenger")
            ts.append(time.perf_counter() - t0)
            if rep == 0:
                path = shortest_path(net, c.energy_j, o, d, router._potential, c.seg_energy_j[net.n_edges :])
                arcs = net.arc_index(path[:-1], path[1:])
                ours = reduced[path].sum() + arc_e[arcs].sum()
                if sp is None or abs(cost - ours) > 1e-6 * max(1.0, abs(cost)):
                    mismatches += 1
        runs.append(ts)
    return {"sumolib_ms": _best_median(runs), "cost_mismatches": mismatches}


def bench_net(key: str, pairs_n: int, best: int, rng: np.random.Generator) -> dict:
    path = nets_dir() / NETS[key]
    t0 = time.perf_counter()
    network = Network.from_sumo(path)
    load_s = time.perf_counter() - t0
    router = Router(network, physics_model(), Environment.make(-5.0, 1000.0, 10.0, "N"))
    pairs = routable_pairs(network, pairs_n, rng)
    res = {
        "net": path.name,
        "edges": network.n_edges,
        "connections": network.n_connections,
        "load_s": load_s,
        "pairs": len(pairs),
    }
    res.update(time_ours(router, pairs, rng, best))
    res["scipy_dijkstra_ms"] = time_scipy(router, pairs, best)
    res["search_vs_scipy"] = res["search_ms"] / res["scipy_dijkstra_ms"]
    res.update(time_sumolib(router, path, pairs, best))
    if "sumolib_ms" in res:
        res["sumolib_vs_query"] = res["sumolib_ms"] / res["query_ms"]
    return res


def find_netgenerate() -> str | None:
    exe = shutil.which("netgenerate")
    if exe:
        return exe
    cand = Path(sys.executable).parent / "netgenerate"
    return str(cand) if cand.exists() else None


def grid_query_ms(n: int, pairs_n: int, rng: np.random.Generator) -> dict | None:
    """Whole-query time on an n x n netgenerate grid (None without netgenerate)."""
    exe = find_netgenerate()
    if exe is None:
        return None
    with tempfile.TemporaryDirectory() as td:
        out = Path(td) / f"grid{n}.net.xml.gz"
        subprocess.run(
            [
                exe,
                "--grid",
                "--grid.number",
                str(n),
                "--grid.length",
                "150",
                "--default.lanenumber",
                "1",
                "--no-turnarounds",
                "false",
                "-o",
                str(out),
            ],
            check=True,
            capture_output=True,
        )
        network = Network.from_sumo(out)
    router = Router(network, physics_model(), Environment.make(-5.0, 1000.0, 10.0, "N"))
    r = time_ours(router, routable_pairs(network, pairs_n, rng), rng, 1)
    return {"edges": network.n_edges, **r}


def run(quick: bool = False, pairs: int | None = None, best: int | None = None, seed: int = 0) -> dict:
    """All figures as ``{"benchmark", "rows", ...}`` (see ``python -m benchmarks``).

    ``quick`` (the tests' smoke run) times one network, Monaco (the smallest: sumolib reads it in ~3 s
    against ~10 s for the others), with few pairs and one pass.
    """
    pairs = pairs or (10 if quick else 60)
    best = best or (1 if quick else 5)
    nets = ("monaco",) if quick else tuple(NETS)
    rng = np.random.default_rng(seed)
    missing = [k for k, f in NETS.items() if not (nets_dir() / f).exists()]
    if missing:
        msg = f"skipped: {', '.join(missing)} not found in {nets_dir()} (real networks live in ../shared)"
        return {"benchmark": "router", "rows": [{"name": msg}], "skipped": msg}
    rows, out = [], {"benchmark": "router", "rows": None}
    for key in nets:
        r = bench_net(key, pairs, best, rng)
        out[key] = r
        name = f"{r['net']} ({r['edges']} edges)"
        rows += [
            {"name": f"{name}: re-weight all segments", "median_ms": r["reweight_ms"]},
            {"name": f"{name}: query = re-weight + search + path + score", "median_ms": r["query_ms"]},
            {
                "name": f"{name}: our search + path / bare scipy dijkstra",
                "ratio": r["search_vs_scipy"],
                "goal": "<= 1.5x",
                "search_ms": r["search_ms"],
                "scipy_ms": r["scipy_dijkstra_ms"],
            },
        ]
        if "sumolib_ms" in r:
            rows.append(
                {
                    "name": f"{name}: sumolib getShortestPath (cold) / our whole query",
                    "ratio": r["sumolib_vs_query"],
                    "goal": ">= 5x",
                    "sumolib_ms": r["sumolib_ms"],
                    "cost_mismatches": r["cost_mismatches"],
                }
            )
        else:
            rows.append({"name": f"{name}: sumolib comparison {r.get('skipped')}"})
    n = 20 if quick else 100
    g = grid_query_ms(n, max(3, pairs // 4), rng)
    if g is None:
        rows.append({"name": "netgenerate grid: skipped (netgenerate not found; pip install eclipse-sumo)"})
    else:
        out["grid"] = g
        rows.append(
            {
                "name": f"netgenerate grid {n}x{n} ({g['edges']} edges): whole query",
                "median_ms": g["query_ms"],
                "goal": "<= 200 ms at ~40k edges",
            }
        )
    out["rows"] = rows
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: few pairs, one pass")
    ap.add_argument("--pairs", type=int, default=None)
    ap.add_argument("--best", type=int, default=None, help="passes (best of N medians)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print the result dict as JSON")
    args = ap.parse_args()
    res = run(args.quick, args.pairs, args.best, args.seed)
    if args.json:
        print(json.dumps(res))
        return 0
    print_rows(res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
