"""``gbe route``: energy-optimal route and speeds on a SUMO network (paper Section V.C).

Plans the grey-box route (per-edge speeds v* in [0.6, 1] x limit) and the
"simple model" route (eq 21 at the speed limits), scores both with the
grey-box model and reports the saving -- the Table VIII analogue::

    gbe route --temp -5 --mass 1000 --wind 10 --wind-from N --json

Without ``--net`` the bundled "gbe town" network and its diagonal trip are used.
``--time-budget`` adds an arrival-time constraint (route and speeds chosen
together, with the Lagrangian duality gap), ``--closed-loop`` drives both
routes in SUMO with the physics plant, ``--plot`` writes a PNG.
"""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("route", help="energy-optimal route and speeds on a SUMO network", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--net", help="SUMO .net.xml[.gz] (default: the bundled gbe town network)")
    p.add_argument("--from", dest="origin", metavar="EDGE", help="origin edge id")
    p.add_argument("--to", dest="destination", metavar="EDGE", help="destination edge id")
    p.add_argument("--model", help="model file (default: the shipped model)")
    p.add_argument("--temp", type=float, default=20.0, help="ambient temperature, deg C (default 20)")
    p.add_argument("--mass", type=float, default=1000.0, help="vehicle mass, kg (default 1000)")
    p.add_argument("--wind", type=float, default=0.0, metavar="MS", help="wind speed, m/s (default 0)")
    p.add_argument("--wind-from", default="N", metavar="DIR", help="where the wind blows from: N, NE ... or degrees")
    p.add_argument("--local-radius", type=float, metavar="M",
                   help="apply temp/wind only within M metres of the origin edge (paper: 2000); defaults elsewhere")  # fmt: skip
    p.add_argument("--time-budget", type=float, metavar="S", help="arrival-time budget, s")
    p.add_argument("--speed-range", type=float, nargs=2, default=(0.6, 1.0), metavar=("LO", "HI"),
                   help="speed range as fractions of each edge's limit (default 0.6 1.0)")  # fmt: skip
    p.add_argument("--simple", choices=("eq21", "fastest"), default="eq21",
                   help="comparison route: eq 21 energy at the limits (default) or the fastest route")  # fmt: skip
    p.add_argument("--flat", action="store_true", help="ignore elevations (grade 0, as in Table VIII)")
    p.add_argument("--allow-extrapolation", action="store_true", help="accept conditions outside Table IV")
    p.add_argument("--pareto", type=int, default=0, metavar="N", help="also report N energy-time trade-off points")
    p.add_argument("--closed-loop", action="store_true", help="drive both routes in SUMO (physics plant)")
    p.add_argument("--plot", metavar="FILE", help="write a PNG of the routes")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _inputs(args: argparse.Namespace):
    from gbe_filters.errors import CommandError

    if args.net is None:
        from gbe_filters.drivers.sumo_net import bundled_net_path, bundled_routes

        net_path = bundled_net_path()
        od = bundled_routes().get("od_pairs", {}).get("diagonal", {})
        origin = args.origin or od.get("from")
        destination = args.destination or od.get("to")
    else:
        net_path, origin, destination = args.net, args.origin, args.destination
    if not origin or not destination:
        raise CommandError("--from and --to are required with --net")
    return net_path, origin, destination


def run(args: argparse.Namespace) -> int:
    from gbe_filters.greybox import GreyBoxModel
    from gbe_filters.router import Environment, Network, Router
    from gbe_filters.router.defaults import default_model
    from gbe_filters.router.router import saving_pct

    net_path, origin, destination = _inputs(args)
    network = Network.from_sumo(net_path, flat=args.flat)
    if args.model:
        model, source = GreyBoxModel.load(args.model), args.model
    else:
        model, source = default_model()
    env = Environment.make(args.temp, args.mass, args.wind, args.wind_from)
    if args.local_radius is None:
        router = Router(network, model, env, speed_fraction=tuple(args.speed_range),
                        allow_extrapolation=args.allow_extrapolation)  # fmt: skip
    else:
        router = Router(network, model, Environment(mass_kg=args.mass), speed_fraction=tuple(args.speed_range),
                        allow_extrapolation=args.allow_extrapolation)  # fmt: skip
        router.update_environment(env, center=origin, radius_m=args.local_radius)
    cmp = router.compare(origin, destination, args.simple)
    best, budget = cmp.greybox, None
    if args.time_budget is not None:
        budget = router.route_with_budget(origin, destination, args.time_budget)
        best = budget.route
    simple = cmp.simple
    imp = saving_pct(simple.energy_j, best.energy_j)
    out = {
        "network": network.name,
        "model": source,
        "environment": {"temperature_c": env.temperature_c, "mass_kg": env.mass_kg, "wind_speed_ms": env.wind_speed_ms,
                        "wind_from_deg": env.wind_from_deg, "local_radius_m": args.local_radius},  # fmt: skip
        "from": origin,
        "to": destination,
        **best.to_dict(),
        "simple_route": {**simple.to_dict(), "mode": args.simple, "improvement_pct": imp},
        "simple_route_at_eco_speeds_energy_j": cmp.simple_at_eco_speeds.energy_j,
    }
    if budget is not None:
        out["budget"] = {k: v for k, v in budget.to_dict().items() if k not in best.to_dict()}
        out["unconstrained_energy_j"] = cmp.greybox.energy_j
    if args.pareto > 0:
        out["pareto_front"] = [p.to_dict() for p in router.pareto_front(origin, destination, args.pareto)]
    if args.closed_loop:
        from gbe_filters.replay.closedloop import drive_routes

        res = drive_routes(router, {"greybox": best, "simple": simple}, net_path)
        out["closed_loop"] = {k: r.to_dict() for k, r in res.items()}
    if args.plot:
        from gbe_filters.router.plot import plot_routes

        plot_routes(network, {"grey-box": best, f"simple ({args.simple})": simple}, args.plot,
                    wind=(env.wind_speed_ms, env.wind_from_deg))  # fmt: skip
    if args.json:
        print(json.dumps(out))
    else:
        _print(out)
    return 0


def _print(out: dict) -> None:
    def line(name: str, r: dict) -> str:
        return (f"{name:<8} {r['energy_j'] / 1e3:10.1f} kJ +- {r['energy_std_j'] / 1e3:.1f}  "
                f"{r['time_s']:7.0f} s  {r['distance_m'] / 1e3:6.2f} km  {len(r['edges'])} edges")  # fmt: skip

    print(f"{out['network']}: {out['from']} -> {out['to']} (model {out['model']})")
    print(line("greybox", out))
    print(line("simple", out["simple_route"]) + f"  (grey-box saves {out['simple_route']['improvement_pct']:.2f} %)")
    if "budget" in out:
        b = out["budget"]
        print(f"budget   {b['budget_s']:.0f} s: duality gap {b['duality_gap_j']:.1f} J ({b['duality_gap_pct']:.3f} %)")
    for k, r in out.get("closed_loop", {}).items():
        print(f"SUMO {k:<8} measured {r['measured_energy_j'] / 1e3:10.1f} kJ  {r['measured_time_s']:7.0f} s")
