"""``gbe route``: energy-optimal route and speeds on a SUMO network (paper Section V.C).

Plans the grey-box route (per-edge speeds v* in [0.6, 1] x limit, at least the
model's 5 m/s where the limit allows) and the "simple model" route (eq 21 at
the speed limits), scores both with the grey-box model and reports the saving
-- the Table VIII analogue::

    gbe route --temp -5 --mass 1000 --wind 10 --wind-from N --json
    gbe route --net brunswick.net.xml.gz --from -7990940#3 --to 4747575#1
    gbe route --net brunswick.net.xml.gz --from-lonlat 10.4722,52.3052 --to-lonlat 10.5168,52.3099 --geojson r.json

Ends are edge ids (``--from``/``--to``; ids starting with ``-`` work after a
space) or places snapped to the nearest edge open to cars: ``--from-xy X,Y``
in network coordinates or ``--from-lonlat LON,LAT`` on nets with a projection
(``--snap-radius``).  Lengths, times and energies include the internal
junction lanes.  The saving is reported in kJ and in % of the simple route's
energy without its gravity term (rolling, air drag, HVAC: never zero).

Without ``--net`` the bundled "gbe town" network and its diagonal trip are
used.  ``--time-budget`` adds an arrival-time constraint (route and speeds
together; the comparison route is the simple model's best under the same
budget), ``--regen-*`` bound regeneration (default: the model's vehicle, lossless for the
paper's car; a lossy link also prices every speed change, :mod:`gbe_filters.router.kinetic`),
``--closed-loop`` drives both routes in SUMO with the physics plant,
``--plot`` writes a PNG zoomed to the routes, ``--geojson`` every route of
the query (eco, simple, fastest, budget, Pareto points) with both ends in
lon/lat, ``--rou`` the routes as a SUMO route file.

Batches: ``--od trips.csv`` routes every row of an origin-destination file
(edge ids, x/y or lon/lat per end, optional per-row ``time_budget_s`` and
``depart_s``) with the network and the model loaded once, and ``--out``
writes the per-trip table (CSV or JSON); ``--geojson`` and ``--rou`` then
hold every trip's routes.  A compiled copy of each network is kept in the
user's cache, so the next command on the same net starts in well under a
second (``--no-cache`` reads it afresh)::

    gbe route --net brunswick.net.xml.gz --od trips.csv --out trips.csv --rou trips.rou.xml

Traffic lights: the search books each light's expected wait (a car arriving
at a random time of its cycle).  ``--depart S`` also drives the chosen
routes against the lights' programs for a departure at S s of the net's
simulation clock; the reported times, waits and energies are then that
departure's (``departure`` in the JSON: per light the arrival, the wait and
whether the car stops), and ``--closed-loop`` departs at S::

    gbe route --net brunswick.net.xml.gz --from -7990940#3 --to 4747575#1 --depart 0 --closed-loop
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import TYPE_CHECKING

from .argtypes import (
    accept_dash_values,
    coordinate_pair,
    count_between,
    depart_s,
    distance_m,
    edge_id,
    float_between,
    fraction,
    mass_kg,
    power_w,
    speed_ms,
    temperature_c,
    time_budget,
    wind_speed,
)
from .jsonout import dumps

if TYPE_CHECKING:  # pragma: no cover
    from gbe_filters.router import Route, Router

if TYPE_CHECKING:  # pragma: no cover
    pass


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "route",
        help="energy-optimal route and speeds on a SUMO network",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--net", help="SUMO .net.xml[.gz] (default: the bundled gbe town network)")
    g = p.add_argument_group("trip ends (an edge id or a place for each end)")
    g.add_argument("--from", dest="origin", type=edge_id, metavar="EDGE", help="origin edge id")
    g.add_argument("--to", dest="destination", type=edge_id, metavar="EDGE", help="destination edge id")
    g.add_argument(
        "--from-xy", type=coordinate_pair, metavar="X,Y", help="origin place, network coordinates (m)"
    )
    g.add_argument(
        "--to-xy", type=coordinate_pair, metavar="X,Y", help="destination place, network coordinates (m)"
    )
    g.add_argument(
        "--from-lonlat", type=coordinate_pair, metavar="LON,LAT", help="origin place, WGS84 degrees"
    )
    g.add_argument(
        "--to-lonlat", type=coordinate_pair, metavar="LON,LAT", help="destination place, WGS84 degrees"
    )
    g.add_argument(
        "--snap-radius",
        type=distance_m,
        default=200.0,
        metavar="M",
        help="largest distance of a place from its edge (default 200 m)",
    )
    p.add_argument("--model", help="model file (default: the shipped model, or --vehicle's)")
    p.add_argument(
        "--vehicle",
        metavar="NAME|FILE.toml",
        help="route for this vehicle (gbe vehicles lists presets): its model is fitted first (a few s, cached) unless "
        "--model is given, which must then be of this vehicle; the default mass is its driving mass",
    )
    p.add_argument("--temp", type=temperature_c, default=20.0, help="ambient temperature, deg C (default 20)")
    p.add_argument(
        "--mass",
        type=mass_kg,
        default=None,
        help="vehicle mass, kg (default: the low end of the model's mass range, 1000 for the paper's car)",
    )
    p.add_argument("--wind", type=wind_speed, default=0.0, metavar="MS", help="wind speed, m/s (default 0)")
    p.add_argument(
        "--wind-from", default="N", metavar="DIR", help="where the wind blows from: N, NE ... or degrees"
    )
    p.add_argument(
        "--local-radius",
        type=float_between(1e-3, 1e7, "m"),
        metavar="M",
        help="apply temp/wind only within M metres of the origin edge (paper: 2000); defaults elsewhere",
    )
    p.add_argument("--time-budget", type=time_budget, metavar="S", help="arrival-time budget, s")
    p.add_argument(
        "--depart",
        type=depart_s,
        metavar="S",
        help="departure time, s on the net's simulation clock (SUMO's, lights from 0): the routes "
        "are also driven against the traffic-light programs for it; time, waits and energy "
        "are then that departure's (default: each light's expected wait)",
    )
    p.add_argument(
        "--timing-drift",
        type=float_between(0.0, 0.5),
        default=None,
        metavar="X",
        help="with --depart: how far a real drive's pace may be off the plan's, as a fraction of the time "
        "driven (default 0.02; SUMO's own car keeps to about 0.003); plans whose time moves > 5 s within it "
        "are flagged knife_edge",
    )
    p.add_argument(
        "--speed-range",
        type=float_between(0.01, 2.0),
        nargs=2,
        default=(0.6, 1.0),
        metavar=("LO", "HI"),
        help="speed range as fractions of each edge's limit (default 0.6 1.0)",
    )
    p.add_argument(
        "--simple",
        choices=("eq21", "fastest"),
        default="eq21",
        help="comparison route: eq 21 energy at the limits (default) or the fastest route",
    )
    r = p.add_argument_group(
        "regeneration (default: the model's vehicle; lossless for the paper's car; "
        "a lossy link also prices speed changes: stops, turns, slow junctions)"
    )
    r.add_argument(
        "--regen-efficiency",
        type=fraction,
        default=None,
        metavar="X",
        help="fraction of negative road-load energy returned to the battery (0..1)",
    )
    r.add_argument("--regen-max-power", type=power_w, default=None, metavar="W", help="regen power limit, W")
    r.add_argument(
        "--regen-cutoff",
        type=speed_ms,
        default=None,
        metavar="MS",
        help="no regeneration below this speed, m/s",
    )
    p.add_argument("--flat", action="store_true", help="ignore elevations (grade 0, as in Table VIII)")
    p.add_argument("--allow-extrapolation", action="store_true", help="accept conditions outside Table IV")
    p.add_argument(
        "--pareto",
        type=count_between(0, 1000),
        default=0,
        metavar="N",
        help="also report up to N energy-time trade-off points (a sweep of N time prices; dominated points and "
        "repeats left out; listed in the text and in --json's pareto_front)",
    )
    p.add_argument("--closed-loop", action="store_true", help="drive both routes in SUMO (physics plant)")
    p.add_argument("--plot", metavar="FILE", help="write a PNG of the routes")
    p.add_argument(
        "--geojson", metavar="FILE", help="write the route as GeoJSON (lon/lat, per-edge speed, energy)"
    )
    p.add_argument(
        "--rou",
        metavar="FILE.rou.xml",
        help="write the planned routes as a SUMO route file (planned speeds as vehicle params)",
    )
    b = p.add_argument_group("batches (the network and the model loaded once)")
    b.add_argument(
        "--od",
        metavar="FILE.csv",
        help="route every trip of an OD file (columns id, from/to edge ids, from_x/from_y ..., "
        "from_lon/from_lat ..., time_budget_s, depart_s; see docs/router.md)",
    )
    b.add_argument("--out", metavar="FILE", help="--od: write the per-trip table, CSV (.csv) or JSON (.json)")
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="read the net (and fit --vehicle) afresh, without the compiled cache (~/.cache/gbe-filters)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    accept_dash_values(p)


def _end(args: argparse.Namespace, which: str, default: str | None):
    """The edge id or Place of one trip end (exactly one way of giving it)."""
    from gbe_filters.errors import CommandError
    from gbe_filters.router import Place

    edge = getattr(args, "origin" if which == "from" else "destination")
    xy, ll = getattr(args, f"{which}_xy"), getattr(args, f"{which}_lonlat")
    given = [x for x in (edge, xy, ll) if x is not None]
    if len(given) > 1:
        raise CommandError(f"give the {which} end once: --{which}, --{which}-xy or --{which}-lonlat")
    if xy is not None:
        return Place.xy(*xy)
    if ll is not None:
        return Place.lonlat(*ll)
    return edge if edge is not None else default


def _net_path(args: argparse.Namespace) -> str:
    if args.net is not None:
        return args.net
    from gbe_filters.drivers.sumo_net import bundled_net_path

    return str(bundled_net_path())


def _single_ends(args: argparse.Namespace):
    from gbe_filters.errors import CommandError

    od: dict = {}
    if args.net is None:
        from gbe_filters.drivers.sumo_net import bundled_routes

        od = bundled_routes().get("od_pairs", {}).get("diagonal", {})
    origin, destination = _end(args, "from", od.get("from")), _end(args, "to", od.get("to"))
    if origin is None or destination is None:
        raise CommandError(
            "give both trip ends with --net: --from/--from-xy/--from-lonlat and --to/..., or a file of them with --od"
        )
    return origin, destination


def _model(args: argparse.Namespace):
    """The model to route with and where it came from (--model, --vehicle's fit, or the shipped one)."""
    from gbe_filters.model.greybox import GreyBoxModel
    from gbe_filters.router.defaults import default_model

    vehicle = getattr(args, "vehicle", None)
    if args.model:
        model, source = GreyBoxModel.load(args.model), args.model
        if vehicle is not None:
            from .config import check_model_vehicle

            check_model_vehicle(model, vehicle, args.model)
        return model, source
    if vehicle is not None:
        from .config import fitted_vehicle_model

        return fitted_vehicle_model(vehicle, use_cache=not args.no_cache), f"vehicle {vehicle} (fitted)"
    return default_model()


def _router(args: argparse.Namespace, network, model, origin):
    from gbe_filters.errors import CommandError
    from gbe_filters.router import Environment, Router

    if args.mass is not None:
        mass = args.mass
    elif getattr(args, "vehicle", None) is not None:  # the car with its driver, inside the model's range
        lo, hi = model.ranges["mass_kg"]
        mass = min(max(model.vehicle.driving_mass_kg, lo), hi)
    else:
        mass = model.ranges["mass_kg"][0]
    env = Environment.make(args.temp, mass, args.wind, args.wind_from)
    if args.regen_efficiency is not None and not args.regen_efficiency <= 1.0:
        raise CommandError(f"--regen-efficiency must be in [0, 1], got {args.regen_efficiency}")
    given = {
        "efficiency": args.regen_efficiency,
        "max_power_w": args.regen_max_power or None,
        "cutoff_speed_ms": args.regen_cutoff,
    }
    given = {k: v for k, v in given.items() if v is not None}
    regen = dataclasses.replace(model.regen, **given) if given else None  # None: the model's own link
    lo_f, hi_f = args.speed_range
    if lo_f > hi_f:
        raise CommandError(f"--speed-range LO HI: LO must not exceed HI, got {lo_f:g} {hi_f:g}")
    kw = {
        "speed_fraction": tuple(args.speed_range),
        "allow_extrapolation": args.allow_extrapolation,
        "regen": regen,
        "snap_radius_m": args.snap_radius,
    }
    if getattr(args, "timing_drift", None) is not None:
        kw["timing_drift"] = args.timing_drift
    if args.local_radius is None:
        return Router(network, model, env, **kw), env
    router = Router(network, model, Environment(mass_kg=mass), **kw)
    router.update_environment(env, center=origin, radius_m=args.local_radius)
    return router, env


@dataclasses.dataclass
class _Query:
    """One query's JSON object and the routes it computed (for the GeoJSON, the plot, the route file)."""

    out: dict
    routes: dict[str, Route]  # (budget,) eco, simple, fastest, pareto-1 ...
    snaps: dict
    router: Router
    best: Route  # the planned route: the budget's when a budget is given, else the eco route
    simple: Route


def _query(args, network, model, source, origin, destination, *, budget_s, depart_s, router=None) -> _Query:
    """Everything one trip's query computes: the JSON object of ``gbe route --json`` and its routes."""
    from gbe_filters.router import SAVING_BASIS, Place
    from gbe_filters.router.router import saving_pct

    snaps: dict = {}
    if isinstance(origin, Place) or isinstance(destination, Place):
        from gbe_filters.router.places import snap_ends

        o_end = origin if isinstance(origin, Place) else network.index(origin)
        d_end = destination if isinstance(destination, Place) else network.index(destination)
        oi, di, snaps = snap_ends(network, o_end, d_end, args.snap_radius)
        o, d = network.edge_ids[oi], network.edge_ids[di]
    else:
        o, d = origin, destination
    if router is None:
        router, env = _router(args, network, model, o)
    else:
        env = router.environment
    cmp = router.compare(o, d, args.simple, depart_s)
    best, budget, simple = cmp.greybox, None, cmp.simple
    fastest = cmp.simple if args.simple == "fastest" else router.simple_route(o, d, "fastest", depart_s)
    if budget_s is not None:
        budget = router.route_with_budget(o, d, budget_s)
        best = budget.route if depart_s is None else router.timed(budget.route, depart_s)
        sb = router.simple_route_with_budget(o, d, budget_s, args.simple)
        simple = sb.route if depart_s is None else router.timed(sb.route, depart_s)
    out = {
        "network": network.name,
        "model": source,
        "vehicle": router.model.vehicle.name,
        "environment": {
            "temperature_c": env.temperature_c,
            "mass_kg": env.mass_kg,
            "wind_speed_ms": env.wind_speed_ms,
            "wind_from_deg": env.wind_from_deg,
            "local_radius_m": args.local_radius,
        },
        "regen": router.regen.to_dict(),
        "from": o,
        "to": d,
        **{f"{k}_snap": s.to_dict() for k, s in snaps.items()},
        **best.to_dict(),
        "simple_route": {
            **simple.to_dict(),
            "mode": args.simple,
            "improvement_pct": saving_pct(simple, best),
            "saving_kj": (simple.energy_j - best.energy_j) / 1e3,
            "saving_basis": SAVING_BASIS,
        },
        "simple_route_at_eco_speeds_energy_j": cmp.simple_at_eco_speeds.energy_j,
        "fastest_route": fastest.to_dict(),
    }
    routes = {"eco": best, "simple": simple}
    if args.simple != "fastest":
        routes["fastest"] = fastest
    if budget is not None:
        out["budget"] = {k: v for k, v in budget.to_dict().items() if k not in best.to_dict()}
        out["unconstrained_energy_j"] = cmp.greybox.energy_j
        out["unconstrained_route"] = cmp.greybox.to_dict()  # the eco route without the budget
        out["simple_route"].update({"over_budget": sb.over_budget, "budget_constrained": sb.constrained})
        if depart_s is not None:  # the budget was planned with expected waits; this departure's times
            out["budget"]["meets_budget_at_departure"] = bool(best.time_s <= budget_s)
            out["simple_route"]["meets_budget_at_departure"] = bool(simple.time_s <= budget_s)
            # its binding, bound and gap are the expected-wait plan's (budget.route), not this drive's
            out["budget"]["planned_time_s"] = budget.route.time_s
            out["budget"]["planned_energy_j"] = budget.route.energy_j
            out["budget"]["bound_of"] = (
                "the plan with the lights' expected waits (planned_time_s, planned_energy_j)"
            )
        routes = {"budget": best, "eco": cmp.greybox, **{k: v for k, v in routes.items() if k != "eco"}}
    if args.pareto > 0:
        front = router.pareto_front(o, d, args.pareto)
        out["pareto_front"] = [p.to_dict() for p in front]
        routes |= {f"pareto-{k}": p.route for k, p in enumerate(front, 1) if p.route is not None}
    return _Query(out, routes, snaps, router, best, simple)


def run(args: argparse.Namespace) -> int:
    from gbe_filters.errors import CommandError
    from gbe_filters.files.atomic import check_outputs

    net_path = _net_path(args)
    outputs = {"--geojson": args.geojson, "--plot": args.plot, "--rou": args.rou, "--out": args.out}
    check_outputs(outputs, [args.model, net_path, args.vehicle, args.od])
    if args.od is None and args.out is not None:
        raise CommandError("--out writes the table of an --od batch; a single query prints (--json) instead")
    if args.od is not None:
        from .odfile import read_od

        rows = read_od(args.od)  # refused before the net is read
        single = {
            "--plot": args.plot,
            "--closed-loop": args.closed_loop or None,
            "--from": args.origin,
            "--to": args.destination,
            "--from-xy": args.from_xy,
            "--to-xy": args.to_xy,
            "--from-lonlat": args.from_lonlat,
            "--to-lonlat": args.to_lonlat,
        }
        for opt, v in single.items():
            if v is not None:
                raise CommandError(f"{opt} is for one query; with --od the trips come from the file")
    else:
        origin, destination = _single_ends(args)
        if args.timing_drift is not None and args.depart is None:
            raise CommandError("--timing-drift is the pace error of a timed plan: give --depart too")
    from gbe_filters.router.netcache import load_network

    network = load_network(net_path, flat=args.flat, use_cache=not args.no_cache)
    if args.geojson and network.geo is None:
        from gbe_filters.errors import PlaceError

        raise PlaceError(
            f"{network.name} has no geo projection: --geojson needs lon/lat (use --plot or --rou)"
        )
    model, source = _model(args)
    if args.od is not None:
        return _batch(args, network, model, source, rows)
    q = _query(
        args, network, model, source, origin, destination, budget_s=args.time_budget, depart_s=args.depart
    )
    out = q.out
    if args.geojson:
        from gbe_filters.router.geojson import routes_geojson, write_geojson

        write_geojson(args.geojson, routes_geojson(network, q.routes, {"network": network.name}, q.snaps))
    if args.rou:
        from gbe_filters.router.rou import write_routes

        write_routes(
            args.rou,
            list(q.routes.items()),
            mass_kg=out["environment"]["mass_kg"],
            depart_s=args.depart or 0.0,
            comment=f"gbe route on {network.name}: {out['from']} -> {out['to']}",
        )
    if args.closed_loop:
        from gbe_filters.replay.closedloop import drive_routes

        res = drive_routes(q.router, {"greybox": q.best, "simple": q.simple}, net_path)
        out["closed_loop"] = {k: r.to_dict() for k, r in res.items()}
    if args.plot:
        from gbe_filters.router.geojson import end_points
        from gbe_filters.router.plot import plot_routes

        plot_routes(
            network,
            {"grey-box": q.best, f"simple ({args.simple})": q.simple},
            args.plot,
            wind=(out["environment"]["wind_speed_ms"], out["environment"]["wind_from_deg"]),
            ends=end_points(network, q.best, q.snaps),
        )
    if args.json:
        print(dumps(out))
    else:
        _print(out)
    return 0


def _batch(args: argparse.Namespace, network, model, source, trips) -> int:
    """``--od``: every trip routed (:mod:`.routebatch`), the outputs written, the table printed."""
    import sys

    from gbe_filters.files.atomic import write_atomic

    from .routebatch import csv_table, route_batch, table_lines

    res = route_batch(args, network, model, source, trips, _query, _router)
    doc, rows = res.doc, res.doc["rows"]
    if res.failed:
        first = "; ".join(f"{i}: {m}" for i, m in res.failed[:3])
        print(
            f"gbe route: {len(res.failed)} of {len(rows)} trips not routed (kept with their error): {first}"
            + (" ..." if len(res.failed) > 3 else ""),
            file=sys.stderr,
        )
    if args.geojson:
        from gbe_filters.router.geojson import write_geojson

        write_geojson(args.geojson, {"type": "FeatureCollection", "features": res.features})
    if args.rou:
        from gbe_filters.router.rou import write_routes

        mass = next(r["environment"]["mass_kg"] for r in rows if "error" not in r)
        write_routes(
            args.rou,
            res.vehicles,
            mass_kg=mass,
            depart_s=args.depart or 0.0,
            comment=f"gbe route, OD file {args.od}",
        )
    if args.out:
        text = dumps(doc) + "\n" if str(args.out).lower().endswith(".json") else csv_table(rows)
        write_atomic(args.out, text)
    if args.json:
        print(dumps(doc))
    elif args.out:
        print(
            f"{network.name}: {doc['routed']} of {doc['trips']} trips routed in {doc['seconds']:.2f} s -> {args.out}"
        )
    else:
        print("\n".join(table_lines(rows)))
    return 0


def _print(out: dict) -> None:
    def line(name: str, r: dict) -> str:
        return (
            f"{name:<8} {r['energy_j'] / 1e3:10.1f} kJ +- {r['energy_std_j'] / 1e3:.1f}  "
            f"{r['time_s']:7.0f} s  {r['distance_m'] / 1e3:6.2f} km  {len(r['edges'])} edges"
        )

    for k in ("from", "to"):
        if f"{k}_snap" in out:
            s = out[f"{k}_snap"]
            print(f"{k} {s['place']} -> edge {s['edge']} ({s['distance_m']:.1f} m away)")
    print(f"{out['network']}: {out['from']} -> {out['to']} (model {out['model']})")
    print(line("greybox", out))
    sr = out["simple_route"]
    print(
        line("simple", sr)
        + f"  (grey-box saves {sr['saving_kj']:.1f} kJ, {sr['improvement_pct']:.2f} %)"
        + ("  [simple route over budget]" if sr.get("over_budget") else "")
    )
    if sr.get("mode") != "fastest":
        print(line("fastest", out["fastest_route"]))
    if out.get("speed_change_energy_j", 0.0) > 0.0:
        print(
            f"speed changes (lossy drivetrain): {out['speed_change_energy_j'] / 1e3:.1f} kJ grey-box, "
            f"{sr.get('speed_change_energy_j', 0.0) / 1e3:.1f} kJ simple (in the energies above)"
        )
    if "departure" in out:
        dep = out["departure"]
        lo, hi = dep.get("time_range_s", (out["time_s"], out["time_s"]))
        n = dep["stops"]
        print(
            f"departing at {dep['depart_s']:g} s: {n} stop{'' if n == 1 else 's'} at {len(dep['lights'])} traffic lights, "
            f"{dep['signal_wait_s']:.0f} s waiting"
            + (
                f"; KNIFE EDGE: a light turns as the car arrives, {lo:.0f}-{hi:.0f} s and "
                f"{dep['energy_range_j'][0] / 1e3:.1f}-{dep['energy_range_j'][1] / 1e3:.1f} kJ "
                f"arriving up to {dep['timing_uncertainty_s']:.1f} s earlier or later"
                if dep.get("knife_edge")
                else ""
            )
        )
    if out["edges_below_model_speed"]:
        print(f"note: {len(out['edges_below_model_speed'])} edges have limits below the model's 5 m/s floor")
    if "budget" in out:
        b = out["budget"]
        timed = (
            f"; planned with the lights' expected waits ({b['planned_time_s']:.0f} s, "
            f"{b['planned_energy_j'] / 1e3:.1f} kJ), at the departure "
            + ("within" if b["meets_budget_at_departure"] else "over")
            + " the budget"
            if "planned_time_s" in b
            else ""
        )
        print(
            f"budget   {b['budget_s']:.0f} s ({'binding' if b['budget_binding'] else 'not binding'}): "
            + (
                f"at most {b['gap_upper_bound_j']:.1f} J ({b['gap_upper_bound_pct']:.3f} %) above the optimum"
                if b["gap_upper_bound_j"] is not None
                else "no optimality bound (a lossy drivetrain's speed changes couple the segments)"
            )
            + timed
        )
    for i, p in enumerate(out.get("pareto_front", [])):
        print(
            f"pareto-{i + 1:<3}{p['energy_j'] / 1e3:9.1f} kJ  {p['time_s']:7.0f} s  (time price {p['mu_j_per_s']:.3g} J/s)"
        )
    for k, r in out.get("closed_loop", {}).items():
        print(
            f"SUMO {k:<8} measured {r['measured_energy_j'] / 1e3:10.1f} kJ  {r['measured_time_s']:7.0f} s  "
            f"{r['distance_m'] / 1e3:6.2f} km"
        )
