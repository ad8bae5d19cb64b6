#!/usr/bin/env python3
"""Real trips through ``gbe route``: refusals on sumolib-routable pairs, closed-loop distance and energy.

1. Refusals: per net (Bad Hersfeld, Braunschweig, Monaco), random pairs of
   passenger edges that sumolib's ``getShortestPath(vClass="passenger")``
   routes; each is asked of the CLI exactly as a user types it,
   ``gbe route --net NET --from ID --to ID --json`` with the *space* form of the
   ids (many start with ``-``).  The network file is read once per net (the
   command's ``Network.from_sumo`` is memoised for the run; parsing, routing,
   comparison and output are the command's own).  Goal: 0 refusals.
2. Closed loop (Braunschweig, Bad Hersfeld, flat, 20 C, 1000 kg, no wind,
   physics plant): random 2.5-5 km trips planned by the router for a
   departure at 0 s (``Router.route(o, d, depart_s=0)``: the route driven
   against the lights' programs, :mod:`gbe_filters.router.timing`) and driven
   in SUMO departing then (``gbe_filters.replay.closedloop``).  Goals: driven
   distance within 1 % of planned, measured energy within 3 % of planned.
   The same trips against the departure-free plan (each light's expected
   wait) are reported beside it, how many plans sit on a light's switch
   (knife edges: their time moves > 5 s within 1.5 s + 0.5 % of the drive,
   ``Route.departure_range``), and of the plans the drive misses by > 5 s how
   many were flagged and how many lie within the plan's time range (1.5 s +
   2 % of the drive, the default ``--timing-drift``).
3. The same closed loop with a lossy drivetrain (a model fitted for the
   ``leaf-ze1-62`` preset in the run, 1800 kg): measured energy against the
   plan for the departure, the departure-free plan and the steady-state
   energies alone (what the router booked before speed changes had a cost).

Real networks: ``../shared/realdata/nets`` or ``$GBE_REALDATA_NETS``; skipped without them.

    python benchmarks/bench_router_trips.py [--quick]
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.realdata import nets_dir, print_rows  # noqa: E402
from gbe_filters.replay.cli import main as gbe  # noqa: E402
from gbe_filters.router import Environment, Network, Router  # noqa: E402
from gbe_filters.router.defaults import physics_model  # noqa: E402

NETS = {
    "bad_hersfeld": "bad_hersfeld.net.xml.gz",
    "brunswick": "brunswick.net.xml.gz",
    "monaco": "monaco_most_3d.net.xml.gz",
}
FLAT_NETS = ("brunswick", "bad_hersfeld")


def sumolib_pairs(path: Path, k: int, rng: np.random.Generator) -> list[tuple[str, str]]:
    """``k`` random (from, to) passenger edge ids that sumolib routes."""
    import sumolib

    net = sumolib.net.readNet(str(path), maxcache=0)
    edges = [e for e in net.getEdges(withInternal=False) if e.getFunction() == "" and e.allows("passenger")]
    pairs: list[tuple[str, str]] = []
    while len(pairs) < k:
        a, b = (edges[int(i)] for i in rng.choice(len(edges), 2, replace=False))
        if net.getShortestPath(a, b, vClass="passenger")[0] is not None:
            pairs.append((a.getID(), b.getID()))
    return pairs


def refusals(key: str, k: int, rng: np.random.Generator) -> dict:
    path = nets_dir() / NETS[key]
    pairs = sumolib_pairs(path, k, rng)
    refused, examples, dash = 0, [], 0
    load = functools.lru_cache(maxsize=2)(Network.from_sumo.__func__)
    orig = Network.from_sumo
    Network.from_sumo = classmethod(lambda cls, p, **kw: load(cls, str(p), **kw))  # type: ignore[method-assign]
    try:
        for o, d in pairs:
            dash += o.startswith("-") or d.startswith("-")
            out, err = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                rc = gbe(["route", "--net", str(path), "--from", o, "--to", d, "--json"])
            if rc != 0 or json.loads(out.getvalue())["edges"][0] != o:
                refused += 1
                examples.append(err.getvalue().strip()[:200])
    finally:
        Network.from_sumo = orig  # type: ignore[method-assign]
    return {
        "net": path.name,
        "pairs": len(pairs),
        "pairs_with_dash_ids": dash,
        "refused": refused,
        "examples": examples[:3],
    }


def trip_pairs(net: Network, k: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """``k`` random (from, to) edges 2.5-5 km apart with a path between them."""
    pairs: list[tuple[int, int]] = []
    while len(pairs) < k:
        o, d = (int(x) for x in rng.integers(0, net.n_edges, 2))
        if 2500 < float(np.hypot(*(net.midpoint_xy[o] - net.midpoint_xy[d]))) < 5000 and d in set(
            net.reachable_from(o).tolist()
        ):
            pairs.append((o, d))
    return pairs


@functools.lru_cache(maxsize=2)
def flat_network(key: str) -> Network:
    """The flat network of ``key``, read once for both closed loops (the routers do not change it)."""
    return Network.from_sumo(nets_dir() / NETS[key], flat=True)


def closed_loop(key: str, k: int, rng: np.random.Generator) -> dict:
    from gbe_filters.replay.closedloop import drive_route

    path = nets_dir() / NETS[key]
    net = flat_network(key)
    router = Router(net, physics_model(), Environment.make(20.0, 1000.0, 0.0, "N"))
    trips = []
    for o, d in trip_pairs(net, k, rng):
        expected = router.route(o, d)
        route = router.timed(expected, 0.0)
        res = drive_route(router, route, path)
        trips.append(
            {
                "from": net.edge_ids[o],
                "to": net.edge_ids[d],
                "planned_m": route.distance_m,
                "internal_m": route.internal_distance_m,
                "driven_m": res.distance_m,
                "distance_error": res.distance_error,
                "planned_j": route.energy_j,
                "measured_j": res.measured_energy_j,
                "energy_error": res.energy_error,
                "planned_s": route.time_s,
                "measured_s": res.measured_time_s,
                "arrived": res.arrived,
                "lights": int(route.departure.light_arcs.size),
                "stops": int(route.departure.stopped.sum()),
                "planned_range_s": list(route.departure_range[:2]),
                "planned_range_j": list(route.departure_range[2:4]),
                "knife_edge": bool(route.departure_range.knife_edge),
                "expected_plan_j": expected.energy_j,
                "expected_plan_s": expected.time_s,
                "expected_plan_energy_error": res.measured_energy_j / expected.energy_j - 1.0,
            }
        )
    de = np.array([t["distance_error"] for t in trips])
    ee = np.array([t["energy_error"] for t in trips])
    xe = np.array([t["expected_plan_energy_error"] for t in trips])
    total = sum(t["measured_j"] for t in trips) / sum(t["planned_j"] for t in trips) - 1.0
    return {
        "net": path.name,
        "trips": trips,
        "max_abs_distance_error": float(np.abs(de).max()),
        "max_abs_energy_error": float(np.abs(ee).max()),
        "median_abs_energy_error": float(np.median(np.abs(ee))),
        "within_3pct": int(np.count_nonzero(np.abs(ee) <= 0.03)),
        "total_energy_error": float(total),
        "max_abs_time_error_s": float(max(abs(t["measured_s"] - t["planned_s"]) for t in trips)),
        "knife_edge_trips": int(sum(t["knife_edge"] for t in trips)),
        **_misses(trips),
        "max_abs_energy_error_not_knife_edge": float(
            max([abs(t["energy_error"]) for t in trips if not t["knife_edge"]], default=float("nan"))
        ),
        "expected_plan_max_abs_energy_error": float(np.abs(xe).max()),
        "expected_plan_within_3pct": int(np.count_nonzero(np.abs(xe) <= 0.03)),
    }


MISS_S = 5.0
"""A timed plan misses when the drive's time is more than this off the plan's."""


def _misses(trips: list[dict]) -> dict:
    """Timed plans against the drive: misses (> MISS_S off), how many of them their plan flagged as knife
    edges and held within its time range (+-2 s), and how many other plans were flagged."""
    miss = [t for t in trips if abs(t["measured_s"] - t["planned_s"]) > MISS_S]
    rest = [t for t in trips if abs(t["measured_s"] - t["planned_s"]) <= MISS_S]
    return {
        "misses": len(miss),
        "misses_flagged": sum(t["knife_edge"] for t in miss),
        "misses_within_range": sum(
            t["planned_range_s"][0] - 2.0 <= t["measured_s"] <= t["planned_range_s"][1] + 2.0 for t in miss
        ),
        "others_flagged": sum(t["knife_edge"] for t in rest),
        "others": len(rest),
    }


LOSSY_VEHICLE = "leaf-ze1-62"


def lossy_closed_loop(key: str, k: int, rng: np.random.Generator) -> dict:
    """Closed loop with a lossy drivetrain: a model fitted for ``LOSSY_VEHICLE`` (20 C, 1800 kg)."""
    from gbe_filters.fit.training import TrainingConfig, fit_model
    from gbe_filters.model.vehicle_file import load_preset
    from gbe_filters.replay.closedloop import drive_route

    path = nets_dir() / NETS[key]
    net = flat_network(key)
    model = fit_model(TrainingConfig(vehicle=load_preset(LOSSY_VEHICLE), n_sets=200, n_points=30, seed=1))
    router = Router(net, model, Environment.make(20.0, 1800.0, 0.0, "N"))
    trips = []
    for o, d in trip_pairs(net, k, rng):
        expected = router.route(o, d)
        timed = router.timed(expected, 0.0)
        res = drive_route(router, timed, path)
        kin0, kin_arcs = router.costs.route_kinetic(
            net, expected.index, expected.arcs, expected.speeds_ms, expected.internal_speeds_ms
        )
        steady = expected.energy_j - kin0 - float(kin_arcs.sum())
        trips.append(
            {
                "from": net.edge_ids[o],
                "to": net.edge_ids[d],
                "planned_s": timed.time_s,
                "measured_s": res.measured_time_s,
                "planned_range_s": list(timed.departure_range[:2]),
                "knife_edge": bool(timed.departure_range.knife_edge),
                "measured_j": res.measured_energy_j,
                "timed_j": timed.energy_j,
                "expected_j": expected.energy_j,
                "steady_j": steady,
                "timed_error": res.energy_error,
                "expected_error": res.measured_energy_j / expected.energy_j - 1,
                "steady_error": res.measured_energy_j / steady - 1,
            }
        )

    def span(key: str) -> list[float]:
        x = [100 * t[key] for t in trips]
        return [min(x), max(x)]

    return {
        "net": path.name,
        "vehicle": LOSSY_VEHICLE,
        "trips": trips,
        "timed_pct": span("timed_error"),
        **_misses(trips),
        "expected_pct": span("expected_error"),
        "steady_pct": span("steady_error"),
    }


def _miss_row(c: dict, what: str) -> dict:
    return {
        "name": f"{c['net']}: {what} missing the drive by > {MISS_S:g} s: flagged knife edge, within the "
        "plan's time range at 2 % pace error (goal: all)",
        "misses": c["misses"],
        "flagged": c["misses_flagged"],
        "within_range": c["misses_within_range"],
        "others_flagged": c["others_flagged"],
        "others": c["others"],
    }


def run(quick: bool = False, pairs: int | None = None, trips: int | None = None, seed: int = 0) -> dict:
    """All figures as ``{"benchmark", "rows", ...}`` (see ``python -m benchmarks``).

    ``quick`` (the smoke run of the tests) uses Monaco (the smallest) for the refusals and Braunschweig
    for the closed loops: reading a real network with sumolib takes 3-10 s, and the full run reads each
    of the three several times.
    """
    pairs = pairs or (10 if quick else 200)
    trips = trips or (1 if quick else 8)
    nets = ("monaco",) if quick else tuple(NETS)
    flat_nets = ("brunswick",) if quick else FLAT_NETS
    missing = [k for k, f in NETS.items() if not (nets_dir() / f).exists()]
    if missing:
        msg = f"skipped: {', '.join(missing)} not found in {nets_dir()} (real networks live in ../shared)"
        return {"benchmark": "router_trips", "rows": [{"name": msg}], "skipped": msg}
    rng = np.random.default_rng(seed)
    rows, out = [], {"benchmark": "router_trips"}
    for key in nets:
        r = refusals(key, pairs, rng)
        out[f"refusals_{key}"] = r
        rows.append(
            {
                "name": f"{r['net']}: gbe route refusals on sumolib-routable pairs (space-form ids)",
                "pairs": r["pairs"],
                "with_dash_ids": r["pairs_with_dash_ids"],
                "refused": r["refused"],
                "goal": "0 refused",
            }
        )
    for key in flat_nets:
        c = closed_loop(key, trips, rng)
        out[f"closed_loop_{key}"] = c
        rows.append(
            {
                "name": f"{c['net']}: closed loop, max |driven - planned| / planned distance",
                "max_abs_pct": 100 * c["max_abs_distance_error"],
                "goal": "<= 1 %",
            }
        )
        rows.append(
            {
                "name": f"{c['net']}: closed loop energy vs planned for the departure ({len(c['trips'])} trips)",
                "max_abs_pct": 100 * c["max_abs_energy_error"],
                "within_3pct": c["within_3pct"],
                "total_pct": 100 * c["total_energy_error"],
                "max_abs_time_error_s": c["max_abs_time_error_s"],
                "goal": "<= 3 %",
            }
        )
        rows.append(
            {
                "name": f"{c['net']}: knife-edge plans (time moves > 5 s within 1.5 s + 0.5 % of the drive)",
                "trips": c["knife_edge_trips"],
                "max_abs_pct_of_the_others": 100 * c["max_abs_energy_error_not_knife_edge"],
            }
        )
        rows.append(_miss_row(c, "timed plans"))
        rows.append(
            {
                "name": f"{c['net']}: the same trips vs the departure-free plan (expected waits)",
                "max_abs_pct": 100 * c["expected_plan_max_abs_energy_error"],
                "within_3pct": c["expected_plan_within_3pct"],
            }
        )
    for key in flat_nets:
        c = lossy_closed_loop(key, max(1 if quick else 2, trips * 3 // 4), rng)
        out[f"lossy_closed_loop_{key}"] = c
        rows.append(
            {
                "name": f"{c['net']}: lossy car ({c['vehicle']}), closed loop energy vs plan for the departure, "
                f"{len(c['trips'])} trips",
                "min_pct": c["timed_pct"][0],
                "max_pct": c["timed_pct"][1],
            }
        )
        rows.append(_miss_row(c, "lossy car, timed plans"))
        rows.append(
            {
                "name": f"{c['net']}: lossy car, vs the departure-free plan (expected speed changes)",
                "min_pct": c["expected_pct"][0],
                "max_pct": c["expected_pct"][1],
            }
        )
        rows.append(
            {
                "name": f"{c['net']}: lossy car, vs the steady-state energies alone (no speed changes)",
                "min_pct": c["steady_pct"][0],
                "max_pct": c["steady_pct"][1],
            }
        )
    out["rows"] = rows
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--pairs", type=int, default=None)
    ap.add_argument("--trips", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    res = run(args.quick, args.pairs, args.trips, args.seed)
    if args.json:
        print(json.dumps(res))
        return 0
    print_rows(res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
