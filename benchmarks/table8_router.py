#!/usr/bin/env python3
"""Table VIII analogue on a real network: grey-box route vs simple-model route.

Paper (Section V.C, Graz): T = -5 C, m = 1000 kg, grade 0, wind 10 m/s from
north; the grey-box route used 5.27 % less energy than the simple model's,
both scored by the grey-box model, on one ~5 km trip.

Here, on Braunschweig (default) or Monaco (every edge open to cars,
``--flat`` by default as the paper's grade 0), for random trips
whose ends are 3.5-5.5 km apart (straight line):

* the grey-box route with per-edge speeds v* in [0.6, 1] x limit;
* the simple route: ``eq21`` = the eq (21) energy at the speed limits (no wind,
  no HVAC, fixed f_r), and ``fastest`` = the fastest route (what the paper
  says the simple model ended up choosing), both driven at the limits;

and reports the saving ``(E_simple - E_greybox) / E_simple``, both energies
from the grey-box model.  ``--local-radius 2000`` applies the wind only within
2 km of the origin (the paper's local update).  ``--closed-loop`` drives the
example trip's routes in SUMO with the physics plant.

    python benchmarks/table8_router.py [--net monaco] [--quick] [--closed-loop]
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
NETS = {"brunswick": "brunswick.net.xml.gz", "monaco": "monaco_most_3d.net.xml.gz"}

from benchmarks.realdata import nets_dir  # noqa: E402
from gbe_filters.router import Environment, Network, Router  # noqa: E402
from gbe_filters.router.router import saving_pct  # noqa: E402


def pick_pairs(
    network: Network, k: int, rng: np.random.Generator, lo_m: float, hi_m: float
) -> list[tuple[int, int]]:
    mid = network.midpoint_xy
    pairs: list[tuple[int, int]] = []
    for _ in range(200 * k):
        if len(pairs) == k:
            break
        o, d = (int(x) for x in rng.integers(0, network.n_edges, 2))
        if lo_m <= float(np.hypot(*(mid[o] - mid[d]))) <= hi_m and d in set(
            network.reachable_from(o).tolist()
        ):
            pairs.append((o, d))  # every component is kept: only pairs with a path
    return pairs


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--net", choices=sorted(NETS), default="brunswick")
    ap.add_argument("--pairs", type=int, default=None, help="random trips (default 60; 8 with --quick)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--with-elevation", action="store_true", help="use the net's elevations (Monaco)")
    ap.add_argument("--local-radius", type=float, default=None, metavar="M")
    ap.add_argument("--closed-loop", action="store_true", help="drive the example trip in SUMO")
    ap.add_argument("--plot", metavar="FILE", help="PNG of the example trip (Fig. 9 analogue)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    path = nets_dir() / NETS[args.net]
    if not path.exists():
        print(f"skip: {path} not found (real networks live in ../shared next to the repository)")
        return 0
    k = args.pairs or (8 if args.quick else 60)
    network = Network.from_sumo(path, flat=not args.with_elevation)
    rep = network.report
    print(
        f"{network.name}: {rep.edges_kept} passenger edges in {rep.components} strongly connected components "
        f"(largest {rep.largest_component_edges}), {rep.edges_not_for_vclass} not for cars"
    )
    env = Environment.make(-5.0, 1000.0, 10.0, "N")
    if args.local_radius is None:
        router = Router(network, environment=env)
    else:
        router = Router(network, environment=env.updated(wind_speed_ms=0.0))
    pairs = pick_pairs(network, k, np.random.default_rng(args.seed), 3500.0, 5500.0)
    print(
        f"T = -5 C, m = 1000 kg, grade 0{' (elevations on)' if args.with_elevation else ''}, "
        f"wind 10 m/s from N{'' if args.local_radius is None else f' within {args.local_radius:g} m of the origin'}; "
        f"{len(pairs)} trips 3.5-5.5 km apart"
    )
    results: dict[str, list] = {"eq21": [], "fastest": []}
    for o, d in pairs:
        if args.local_radius is not None:
            router.update_environment(env, center=o, radius_m=args.local_radius)
        for mode in results:
            results[mode].append(router.compare(o, d, mode))
    for mode, cs in results.items():
        imp = np.array([c.improvement_pct for c in cs])
        differ = np.array([c.greybox.edges != c.simple.edges for c in cs])
        route_only = np.array([saving_pct(c.simple_at_eco_speeds, c.greybox) for c in cs])
        print(
            f"simple={mode:<8} saving mean {imp.mean():5.2f} %, median {np.median(imp):5.2f} %, "
            f"max {imp.max():5.2f} %; routes differ on {differ.sum()}/{len(cs)} trips "
            f"(mean saving there {imp[differ].mean() if differ.any() else 0:5.2f} %); "
            f"route choice alone (same v*) {route_only.mean():5.2f} %"
        )
    # the example: the trip whose fastest-mode routes differ with distance closest to the paper's 5.2 km
    cs = results["fastest"]
    cand = [i for i, c in enumerate(cs) if c.greybox.edges != c.simple.edges] or list(range(len(cs)))
    i = min(cand, key=lambda j: abs(cs[j].greybox.distance_m - 5230.0))
    c = cs[i]
    print("example trip (cf. Table VIII):")
    print(f"  {'':10} {'time':>7} {'distance':>9} {'energy':>10} {'improve':>8}")
    for name, r, imp in (("grey-box", c.greybox, c.improvement_pct), ("simple", c.simple, 0.0)):
        print(
            f"  {name:10} {r.time_s:6.0f}s {r.distance_m / 1e3:8.2f}km {r.energy_j / 1e3:8.1f}kJ {imp:7.2f}%"
        )
    print("  paper:     grey-box 546 s 5.23 km 4.31 'kJ' 5.27 %; simple 497 s 5.14 km 4.55 'kJ'")
    print(f"  (simple = fastest route at the limits; from {c.greybox.edges[0]} to {c.greybox.edges[-1]})")
    if args.plot:
        from gbe_filters.router.plot import plot_routes

        plot_routes(
            network, {"grey-box": c.greybox, "simple (fastest)": c.simple}, args.plot, wind=(10.0, 0.0)
        )
        print(f"  wrote {args.plot}")
    if args.closed_loop:
        from gbe_filters.replay.closedloop import drive_routes

        if args.local_radius is not None:
            router.update_environment(env)
        # both routes planned for the closed loop's departure at 0 s (the lights' phases, router.timed)
        timed = {"grey-box": router.timed(c.greybox, 0.0), "simple": router.timed(c.simple, 0.0)}
        res = drive_routes(router, timed, path)
        for name, r in res.items():
            print(
                f"  SUMO {name:8}: measured {r.measured_energy_j / 1e3:8.1f} kJ in {r.measured_time_s:5.0f} s "
                f"(planned for the departure {r.planned_energy_j / 1e3:8.1f} kJ, {r.planned_time_s:5.0f} s; "
                f"error {100 * r.energy_error:+.2f} %), arrived {r.arrived}"
            )
        g, s = res["grey-box"].measured_energy_j, res["simple"].measured_energy_j
        basis = timed["simple"].non_gravity_energy_j
        planned = timed["simple"].energy_j - timed["grey-box"].energy_j
        print(
            f"  saving planned for the departure {planned / 1e3:.1f} kJ ({100 * planned / basis:.2f} %), "
            f"measured in SUMO {(s - g) / 1e3:.1f} kJ ({100 * (s - g) / basis:.2f} %) "
            "of the simple route's planned non-gravity energy"
        )
    print(
        f"median query time is in bench_router.py; {statistics.mean([len(c.greybox.edges) for c in cs]):.0f} "
        "edges per grey-box route on average"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
