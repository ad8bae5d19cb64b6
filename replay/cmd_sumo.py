"""``gbe sumo``: drive a route in SUMO (libsumo) and update the model online from the telemetry.

One ego vehicle drives the route; SUMO's car-following and traffic lights shape
its speed.  A truth plant gives battery power: ``physics`` (the paper's
baseline eq 5 plus kinetic energy, noise and optional ageing) or ``sumo``
(SUMO's own Energy model, configured from the paper preset where SUMO has the
same parameter).  The telemetry is cut into segments and fed to the online
estimator (prediction before each update, like ``gbe replay``).

With no arguments: the bundled "gbe town" network and its 33 km default loop
(>= 65 segments of 500 m).  ``--can-log FILE`` also writes the telemetry as a
candump ``-l`` log with the project's DBC (``--profile gbe-sim`` decodes it);
``--via-can`` feeds the estimator from the decoded frames instead of the
telemetry (SUMO -> CAN -> decode -> estimator in one process).

Defaults per plant: ``physics`` keeps the paper's +-10% saturation and the
library's prior; ``sumo`` -- a vehicle far from the paper prior (47% above it
at 30 m/s) whose energy model has another structure than eq (5) -- runs with
saturation off and a prior that lets each sub-parameter move by 30%; for the
``imm`` estimator also group priors of 50% and a change mode of 10% per
500 m entered with probability 0.1 (its residuals along the route are
correlated: the "change" is frequent there).

Outputs (``--can-log``, ``--out``) are written atomically at the end: a run
that fails leaves none of them behind.
"""

from __future__ import annotations

import argparse
import time
from typing import Any, cast

from .argtypes import (
    accept_dash_values,
    edge_id,
    edge_list,
    float_between,
    fraction,
    mass_kg,
    noise_fraction,
    playback_speed,
    positive_int,
    power_w,
    seed,
    step_s,
    temperature_c,
    wind_speed,
)
from .jsonout import dumps
from .pipeline_args import add_estimator_args, add_segmenter_args

PLANT_DEFAULTS: dict[str, dict[str, Any]] = {
    "physics": {"saturation": 0.1, "prior_rel_std": None, "imm": None},
    "sumo": {
        "saturation": None,
        "prior_rel_std": 0.3,
        "imm": {"prior_std": 0.5, "change_std": 0.1, "p_enter_change": 0.1},
    },
    "fastsim": {"saturation": None, "prior_rel_std": 0.3, "imm": None},
}
"""Estimator settings per plant when not given (None prior_rel_std = the library default; None imm = its defaults)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sumo",
        help="SUMO co-simulation (libsumo) with online estimation",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    g = p.add_argument_group("simulation")
    g.add_argument("--net", default=None, help="SUMO network (.net.xml[.gz]); default: the bundled gbe town")
    g.add_argument(
        "--route",
        type=edge_list,
        default=None,
        metavar="EDGES",
        help="edge ids to drive, comma separated (ids may start with '-')",
    )
    g.add_argument(
        "--from",
        dest="from_edge",
        type=edge_id,
        default=None,
        metavar="EDGE",
        help="start edge (shortest path to --to)",
    )
    g.add_argument(
        "--to", dest="to_edge", type=edge_id, default=None, metavar="EDGE", help="destination edge"
    )
    g.add_argument(
        "--plant",
        choices=("physics", "sumo", "fastsim"),
        default="physics",
        help="truth plant (default physics; fastsim needs the [fastsim] extra)",
    )
    g.add_argument(
        "--sumo-vehicle",
        choices=("paper", "default"),
        default="paper",
        help="sumo plant: vehicle configured from the paper preset (default) or SUMO's default one",
    )
    g.add_argument(
        "--temp", type=temperature_c, default=15.0, metavar="C", help="ambient temperature (default 15)"
    )
    g.add_argument(
        "--vehicle",
        metavar="NAME|FILE.toml|fastsim:NAME",
        help="drive this vehicle (gbe vehicles lists presets): the physics plant is its physics, the sumo "
        "plant a vType from its file, the fastsim plant its FASTSim record; its model is fitted first "
        "(cached) unless --model is given, which must then be of this vehicle",
    )
    g.add_argument(
        "--mass",
        type=mass_kg,
        default=None,
        metavar="KG",
        help="vehicle mass (default: --vehicle's driving mass, else 1000)",
    )
    g.add_argument("--wind", type=wind_speed, default=0.0, metavar="MS", help="wind speed in m/s (default 0)")
    g.add_argument(
        "--wind-from",
        default="N",
        metavar="DIR",
        help="direction the wind blows from: N, NE, ENE ... or degrees (default N)",
    )
    g.add_argument("--steps", type=positive_int, default=None, metavar="N", help="stop after N steps")
    g.add_argument("--step", type=step_s, default=0.2, metavar="S", help="SUMO step length (default 0.2 s)")
    g.add_argument("--seed", type=seed, default=0, help="seed of SUMO, plant noise and traffic (default 0)")
    g.add_argument(
        "--noise",
        type=power_w,
        default=200.0,
        metavar="W",
        help="physics plant: std of the zero-mean power noise per step (default 200 W)",
    )
    g.add_argument(
        "--ageing",
        type=fraction,
        default=0.0,
        metavar="PER_KM",
        help="physics plant: rolling-resistance growth per km (e.g. 0.001)",
    )
    g.add_argument(
        "--traffic",
        type=float_between(0.0, 20_000.0, "vehicles/h"),
        default=0.0,
        metavar="VPH",
        help="background vehicles per hour on random routes (default 0)",
    )
    e = p.add_argument_group("estimation")
    add_estimator_args(e, saturation_default=argparse.SUPPRESS)  # default per plant: 0.1 physics, off sumo
    e.add_argument(
        "--prior-rel-std",
        type=noise_fraction,
        default=None,
        metavar="X",
        help="prior uncertainty as a fraction of each sub-parameter (default: library's; 0.3 sumo)",
    )
    add_segmenter_args(e)
    o = p.add_argument_group("output")
    o.add_argument(
        "--can-log", default=None, metavar="FILE", help="also write a candump -l log (.gz compresses)"
    )
    o.add_argument(
        "--can-interface",
        default=None,
        metavar="NAME",
        help="also send the frames onto a python-can bus (socketcan, virtual ...)",
    )
    o.add_argument(
        "--can-channel", default="vcan0", metavar="CH", help="channel of --can-interface (default vcan0)"
    )
    o.add_argument(
        "--realtime",
        type=playback_speed,
        default=0.0,
        metavar="X",
        help="pace bus frames at X times real time (default 0: as fast as possible)",
    )
    o.add_argument(
        "--via-can", action="store_true", help="estimate from the decoded CAN frames (gbe-sim profile)"
    )
    o.add_argument("--out", default=None, metavar="CSV", help="per-segment estimates CSV")
    o.add_argument("--json", action="store_true", help="print one JSON summary object on stdout")
    o.add_argument("--quiet", action="store_true", help="no summary text")
    p.set_defaults(func=run)
    accept_dash_values(p)


def build_config(args: argparse.Namespace):
    """The :class:`gbe_filters.drivers.sumo.SumoConfig` of parsed options."""
    from gbe_filters.drivers.sumo import SumoConfig
    from gbe_filters.drivers.sumo_net import parse_edge_list
    from gbe_filters.model.environment import Environment
    from gbe_filters.model.wind import parse_direction

    spec = _vehicle_spec(args)
    env = Environment(
        temperature_c=args.temp,
        mass_kg=_mass(args, spec),
        wind_speed_ms=args.wind,
        wind_from_deg=parse_direction(args.wind_from),
    )
    route = None if args.route is None else parse_edge_list(args.route)
    return SumoConfig(
        net=args.net,
        route=route,
        from_edge=args.from_edge,
        to_edge=args.to_edge,
        plant=args.plant,
        env=env,
        step_s=args.step,
        max_steps=args.steps,
        seed=args.seed,
        noise_w=args.noise,
        ageing_per_km=args.ageing,
        background_vph=args.traffic,
        sumo_vehicle=args.sumo_vehicle,
        **_vehicle_config(args, spec),
    )


def _vehicle_spec(args: argparse.Namespace):
    """The :class:`~gbe_filters.model.vehicle.Vehicle` of ``--vehicle`` (None without)."""
    if getattr(args, "vehicle", None) is None:
        return None
    from .config import vehicle_model_spec

    return vehicle_model_spec(args.vehicle)


def _mass(args: argparse.Namespace, spec) -> float:
    if args.mass is not None:
        return float(args.mass)
    return float(spec.driving_mass_kg) if spec is not None else 1000.0


def _vehicle_config(args: argparse.Namespace, spec) -> dict[str, Any]:
    """SumoConfig fields of ``--vehicle``: its physics for the physics plant, its vType for the sumo plant,
    its FASTSim record for the fastsim plant."""
    from gbe_filters.errors import CommandError

    if spec is None:
        return {}
    out: dict[str, Any] = {"params": spec.params, "vehicle": spec}
    if args.plant == "fastsim":
        if not args.vehicle.startswith("fastsim:"):
            raise CommandError(
                f"--plant fastsim drives a FASTSim vehicle: give --vehicle fastsim:NAME, not {args.vehicle!r}"
            )
        out["fastsim_vehicle"] = args.vehicle.split(":", 1)[1]
    if args.plant == "sumo" and args.sumo_vehicle == "default":
        raise CommandError(
            "--sumo-vehicle default is SUMO's own car; with --vehicle the vType is the vehicle's"
        )
    return out


def build_online(args: argparse.Namespace):
    """The online model of parsed options, with the plant's defaults filled in."""
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.model.greybox import GreyBoxModel

    from .pipeline_args import online_config_from_args

    defaults = PLANT_DEFAULTS[args.plant]
    kw: dict[str, Any] = {} if hasattr(args, "saturation") else {"saturation": defaults["saturation"]}
    prior = args.prior_rel_std if args.prior_rel_std is not None else defaults["prior_rel_std"]
    if prior is not None:
        kw["prior_rel_std"] = prior
    if defaults["imm"] is not None:
        kw["imm"] = defaults["imm"]
    vehicle = getattr(args, "vehicle", None)
    if args.model:
        model = GreyBoxModel.load(args.model)
        if vehicle is not None:
            from .config import check_model_vehicle

            check_model_vehicle(model, vehicle, args.model)
    elif vehicle is not None:
        from .config import fitted_vehicle_model

        model = fitted_vehicle_model(vehicle)
    else:
        model = GreyBoxModel.default()
    return OnlineModel(model, online_config_from_args(args, **kw))


def run(args: argparse.Namespace) -> int:
    import contextlib

    from gbe_filters.drivers.bus import open_bus
    from gbe_filters.drivers.segmenter import Segmenter
    from gbe_filters.drivers.sumo import SumoCosim
    from gbe_filters.files.atomic import check_outputs, write_atomic
    from gbe_filters.model.trace import TraceModel

    from .canloop import CanLoop
    from .pipeline import summarize
    from .pipeline_args import segmenter_config_from_args
    from .tracker import OnlineTracker, format_rows

    check_outputs(  # never onto an input, never two outputs on one file
        {"--out": args.out, "--can-log": args.can_log},
        [args.model, args.net, getattr(args, "sumo_vehicle", None), getattr(args, "vehicle", None)],
    )
    config = build_config(args)
    online = build_online(args)
    tracker = OnlineTracker(online)
    segmenter = Segmenter(segmenter_config_from_args(args), TraceModel.from_model(online.model))
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        sim = stack.enter_context(SumoCosim(config))
        writer = None
        if args.can_log is not None:
            from gbe_filters.drivers.candump import CandumpWriter

            writer = stack.enter_context(CandumpWriter(args.can_log))
        bus = (
            None
            if args.can_interface is None
            else stack.enter_context(open_bus(args.can_interface, args.can_channel))  # noqa: SIM115
        )
        loop = CanLoop(writer, args.via_can, bus, args.realtime) if (writer or bus or args.via_can) else None
        for tel in sim.telemetry():
            feed = tel if loop is None else loop.feed(tel, sim.last_trace)
            # the tracker keeps rows (keep_rows is left True): none is None
            rows.extend(cast("list[dict[str, Any]]", tracker.process_many(segmenter.push(feed))))
        if args.out is not None:
            write_atomic(args.out, format_rows(rows, header=True))
        # the CAN log is committed when the with-block ends without an exception
    elapsed = time.perf_counter() - t0
    extra: dict[str, Any] = {
        "plant": args.plant,
        "sumo_vehicle": args.sumo_vehicle,
        "vehicle": online.model.vehicle.name,
        "environment": {
            "temperature_c": args.temp,
            "mass_kg": config.env.mass_kg,
            "wind_ms": args.wind,
            "wind_from_deg": config.env.wind_from_deg,
        },
        "seed": args.seed,
        "step_s": args.step,
        "via_can": bool(args.via_can),
        "elapsed_s": elapsed,
    }
    if loop is not None:
        extra["can_frames"] = loop.frames
    if args.can_log is not None:
        extra["can_log"] = args.can_log
    st = sim.stats
    summary = {
        **summarize(segmenter, tracker),
        "net": str(sim.net_path),
        "route_edges": len(sim.route),
        **{
            k: st[k]
            for k in (
                "steps",
                "sim_time_s",
                "arrived",
                "stopped_at_step_limit",
                "background_inserted",
                "background_teleports",
            )
        },
        "background_refused": st.get("background_refused", 0),
        **extra,
    }
    if args.json:
        print(dumps(summary))
    elif not args.quiet:
        print(text_summary(summary))
    return 0


def text_summary(s: dict[str, Any]) -> str:
    """Human-readable summary lines: the simulation, then the estimation (:func:`~.pipeline.text_summary`)."""
    from .pipeline import text_summary as estimation_lines

    head = (
        f"plant {s['plant']}, {s['route_edges']} edges, {s['sim_time_s']:.0f} s simulated in {s['steps']} steps"
        + ("" if s["arrived"] else " (stopped before the end of the route)")
    )
    return head + "\n" + estimation_lines(s)
