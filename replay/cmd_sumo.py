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
library's prior; ``sumo`` -- a vehicle far from the paper prior -- runs with
saturation off and a prior that lets each sub-parameter move by 30%.

Outputs (``--can-log``, ``--out``) are written atomically at the end: a run
that fails leaves none of them behind.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

from .can_setup import positive_float, positive_int, saturation_arg

PLANT_DEFAULTS: dict[str, dict[str, Any]] = {
    "physics": {"saturation": 0.1, "prior_rel_std": None},
    "sumo": {"saturation": None, "prior_rel_std": 0.3},
    "fastsim": {"saturation": None, "prior_rel_std": 0.3},
}
"""Estimator settings per plant when not given (None prior_rel_std = the library default)."""


def finite_float(text: str) -> float:
    """argparse type: a finite number."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return x


def nonneg_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    x = finite_float(text)
    if x < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return x


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sumo", help="SUMO co-simulation (libsumo) with online estimation",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    g = p.add_argument_group("simulation")
    g.add_argument("--net", default=None, help="SUMO network (.net.xml[.gz]); default: the bundled gbe town")
    g.add_argument("--route", default=None, metavar="EDGES", help="edge ids to drive, comma separated")
    g.add_argument(
        "--from", dest="from_edge", default=None, metavar="EDGE", help="start edge (shortest path to --to)"
    )
    g.add_argument("--to", dest="to_edge", default=None, metavar="EDGE", help="destination edge")
    g.add_argument(
        "--plant", choices=("physics", "sumo", "fastsim"), default="physics",
        help="truth plant (default physics; fastsim needs the [fastsim] extra)",
    )
    g.add_argument("--sumo-vehicle", choices=("paper", "default"), default="paper",
                   help="sumo plant: vehicle configured from the paper preset (default) or SUMO's default one")  # fmt: skip
    g.add_argument(
        "--temp", type=finite_float, default=15.0, metavar="C", help="ambient temperature (default 15)"
    )
    g.add_argument(
        "--mass", type=positive_float, default=1000.0, metavar="KG", help="vehicle mass (default 1000)"
    )
    g.add_argument(
        "--wind", type=nonneg_float, default=0.0, metavar="MS", help="wind speed in m/s (default 0)"
    )
    g.add_argument("--wind-from", default="N", metavar="DIR",
                   help="direction the wind blows from: N, NE, ENE ... or degrees (default N)")  # fmt: skip
    g.add_argument("--steps", type=positive_int, default=None, metavar="N", help="stop after N steps")
    g.add_argument(
        "--step", type=positive_float, default=0.2, metavar="S", help="SUMO step length (default 0.2 s)"
    )
    g.add_argument("--seed", type=int, default=0, help="seed of SUMO, plant noise and traffic (default 0)")
    g.add_argument("--noise", type=nonneg_float, default=200.0, metavar="W",
                   help="physics plant: std of the zero-mean power noise per step (default 200 W)")  # fmt: skip
    g.add_argument("--ageing", type=nonneg_float, default=0.0, metavar="PER_KM",
                   help="physics plant: rolling-resistance growth per km (e.g. 0.001)")  # fmt: skip
    g.add_argument("--traffic", type=nonneg_float, default=0.0, metavar="VPH",
                   help="background vehicles per hour on random routes (default 0)")  # fmt: skip
    e = p.add_argument_group("estimation")
    e.add_argument("--model", default=None, help="model file (default: the bundled trained model)")
    e.add_argument(
        "--estimator", choices=("rls", "kf", "kf-rw"), default="rls", help="online estimator (default rls)"
    )
    e.add_argument(
        "--forgetting", type=positive_float, default=None, help="forgetting factor (default 0.9999)"
    )
    e.add_argument("--saturation", type=saturation_arg, default=argparse.SUPPRESS,
                   help="+-fraction each sub-parameter may move, or 'off' (default: 0.1 physics, off sumo)")  # fmt: skip
    e.add_argument("--prior-rel-std", type=nonneg_float, default=None, metavar="X",
                   help="prior uncertainty as a fraction of each sub-parameter (default: library's; 0.3 sumo)")  # fmt: skip
    e.add_argument(
        "--segment-m", type=positive_float, default=500.0, help="segment length in m (default 500)"
    )
    e.add_argument("--max-speed-range", type=positive_float, default=0.6,
                   help="segments with (v_max - v_min) / v_mean above this are unsteady (default 0.6)")  # fmt: skip
    e.add_argument("--unsteady", choices=("flag", "drop"), default="flag",
                   help="flag unsteady segments (predicted, not used to update) or drop them")  # fmt: skip
    o = p.add_argument_group("output")
    o.add_argument(
        "--can-log", default=None, metavar="FILE", help="also write a candump -l log (.gz compresses)"
    )
    o.add_argument("--can-interface", default=None, metavar="NAME",
                   help="also send the frames onto a python-can bus (socketcan, virtual ...)")  # fmt: skip
    o.add_argument("--can-channel", default="vcan0", metavar="CH", help="channel of --can-interface (default vcan0)")
    o.add_argument("--realtime", type=nonneg_float, default=0.0, metavar="X",
                   help="pace bus frames at X times real time (default 0: as fast as possible)")  # fmt: skip
    o.add_argument(
        "--via-can", action="store_true", help="estimate from the decoded CAN frames (gbe-sim profile)"
    )
    o.add_argument("--out", default=None, metavar="CSV", help="per-segment estimates CSV")
    o.add_argument("--json", action="store_true", help="print one JSON summary object on stdout")
    o.add_argument("--quiet", action="store_true", help="no summary text")
    p.set_defaults(func=run)


def build_config(args: argparse.Namespace):
    """The :class:`gbe_filters.drivers.sumo.SumoConfig` of parsed options."""
    from gbe_filters.drivers.sumo import SumoConfig
    from gbe_filters.drivers.sumo_net import parse_edge_list

    from gbe_filters.environment import Environment
    from gbe_filters.wind import parse_direction

    env = Environment(temperature_c=args.temp, mass_kg=args.mass, wind_speed_ms=args.wind,
                      wind_from_deg=parse_direction(args.wind_from))  # fmt: skip
    route = None if args.route is None else parse_edge_list(args.route)
    return SumoConfig(net=args.net, route=route, from_edge=args.from_edge, to_edge=args.to_edge, plant=args.plant,
                      env=env, step_s=args.step, max_steps=args.steps, seed=args.seed, noise_w=args.noise,
                      ageing_per_km=args.ageing, background_vph=args.traffic,
                      sumo_vehicle=args.sumo_vehicle)  # fmt: skip


def build_online(args: argparse.Namespace):
    """The online model of parsed options, with the plant's defaults filled in."""
    from gbe_filters.online import OnlineModel

    from .can_setup import load_model_arg

    defaults = PLANT_DEFAULTS[args.plant]
    kw: dict[str, Any] = {"saturation": getattr(args, "saturation", defaults["saturation"])}
    prior = args.prior_rel_std if args.prior_rel_std is not None else defaults["prior_rel_std"]
    if prior is not None:
        kw["prior_rel_std"] = prior
    if args.forgetting is not None:
        kw["forgetting"] = args.forgetting
    return OnlineModel(load_model_arg(args.model), estimator=args.estimator, **kw)


class CanLoop:
    """SUMO telemetry -> CAN frames -> (log writer, bus) -> decoded telemetry (for --via-can)."""

    def __init__(self, writer, decode: bool, bus=None, realtime: float = 0.0) -> None:
        from gbe_filters.drivers.can_encode import TelemetryEncoder

        self.encoder = TelemetryEncoder()
        self.writer = writer
        self.bus = bus
        self.realtime = realtime
        self.t0_wall = time.monotonic()
        self.frames = 0
        self.decoder = None
        if decode:
            from gbe_filters.drivers.can_decode import CanDecoder
            from gbe_filters.drivers.can_profile import load_dbcs, load_profile, resolve_dbc_paths

            profile = load_profile("gbe-sim")
            self.decoder = CanDecoder(profile, load_dbcs(resolve_dbc_paths(profile, None)))

    def feed(self, tel, trace):
        n = len(tel)
        frames = self.encoder.encode(tel, trace.accel_ms2[-n:], trace.heading_deg[-n:], trace.odometer_m[-n:])
        self.frames += len(frames)
        if self.writer is not None:
            self.writer.write_frames(frames)
        if self.bus is not None:
            from gbe_filters.drivers.can_encode import send_frames

            send_frames(frames, self.bus, self.realtime, self.t0_wall)
        return tel if self.decoder is None else self.decoder.decode(frames)


def open_bus(interface: str, channel: str):
    """A python-can bus, or a one-line :class:`CanEncodeError`."""
    import can

    from gbe_filters.errors import CanEncodeError

    try:
        return can.Bus(interface=interface, channel=channel)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        raise CanEncodeError(f"cannot open CAN bus {interface}:{channel} ({exc})") from None


def summarize(segmenter, tracker, sim, online, extra: dict[str, Any]) -> dict[str, Any]:
    """The ``--json`` summary: the estimation keys of ``gbe replay`` plus the simulation's."""
    tot = segmenter.totals
    sc = segmenter.counts
    rejected_by = {**sc.rejected, **{f"estimator_{k}": v for k, v in online.skipped.items()}}
    rejected_by["estimator_rejected"] = tracker.status.get("rejected", 0)
    model = online.current_model()
    out: dict[str, Any] = {
        "segments": sc.segments,
        "segments_steady": sc.steady,
        "segments_rejected": int(sum(rejected_by.values())),
        "segments_updated": tracker.status.get("updated", 0),
        "distance_m": tot["distance_m"],
        "energy_out_j": tot["energy_out_j"],
        "regen_j": tot["regen_j"],
        "duration_s": tot["duration_s"],
        "theta": model.theta_dict("main"),
        "theta_tail": model.theta_dict("tail"),
    }
    out.update(tracker.errors())
    st = sim.stats
    out.update({
        "segments_rejected_by": rejected_by,
        "partial_segment": segmenter.partial(),
        "estimator": online.estimator,
        "saturation": online.config["saturation"],
        "prior_rel_std": online.config["prior_rel_std"],
        "segment_m": segmenter.config.segment_m,
        "net": str(sim.net_path),
        "route_edges": len(sim.route),
        "steps": st["steps"],
        "sim_time_s": st["sim_time_s"],
        "arrived": st["arrived"],
        "stopped_at_step_limit": st["stopped_at_step_limit"],
        "background_inserted": st["background_inserted"],
        "background_teleports": st["background_teleports"],
    })  # fmt: skip
    out.update(extra)
    return out


def run(args: argparse.Namespace) -> int:
    import contextlib

    from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig
    from gbe_filters.drivers.sumo import SumoCosim

    from gbe_filters.atomic import write_atomic

    from .pipeline import OnlineTracker, format_rows

    config = build_config(args)
    online = build_online(args)
    tracker = OnlineTracker(online)
    segmenter = Segmenter(SegmenterConfig(segment_m=args.segment_m, max_speed_range=args.max_speed_range,
                                          unsteady=args.unsteady))  # fmt: skip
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
            else stack.enter_context(open_bus(args.can_interface, args.can_channel))
        )
        loop = CanLoop(writer, args.via_can, bus, args.realtime) if (writer or bus or args.via_can) else None
        for tel in sim.telemetry():
            feed = tel if loop is None else loop.feed(tel, sim.last_trace)
            rows.extend(tracker.process(s) for s in segmenter.push(feed))
        if args.out is not None:
            write_atomic(args.out, format_rows(rows, header=True))
        # the CAN log is committed when the with-block ends without an exception
    elapsed = time.perf_counter() - t0
    extra: dict[str, Any] = {"plant": args.plant, "sumo_vehicle": args.sumo_vehicle, "environment": {
        "temperature_c": args.temp, "mass_kg": args.mass, "wind_ms": args.wind,
        "wind_from_deg": config.env.wind_from_deg}, "seed": args.seed, "step_s": args.step,
        "via_can": bool(args.via_can), "elapsed_s": elapsed}  # fmt: skip
    if loop is not None:
        extra["can_frames"] = loop.frames
    if args.can_log is not None:
        extra["can_log"] = args.can_log
    summary = summarize(segmenter, tracker, sim, online, extra)
    if args.json:
        print(json.dumps(summary))
    elif not args.quiet:
        print(text_summary(summary))
    return 0


def text_summary(s: dict[str, Any]) -> str:
    """Human-readable summary lines."""
    err, erw = s.get("mean_abs_rel_error"), s.get("mean_abs_rel_error_after_warmup")

    def pct(x: float | None) -> str:
        return "n/a" if x is None else f"{100 * x:.2f}%"

    return "\n".join([
        f"plant {s['plant']}, {s['route_edges']} edges, {s['sim_time_s']:.0f} s simulated in {s['steps']} steps"
        + ("" if s["arrived"] else " (stopped before the end of the route)"),
        f"distance {s['distance_m'] / 1000:.3f} km, net battery energy {s['energy_out_j'] / 3.6e6:.4f} kWh "
        f"(regen {s['regen_j'] / 3.6e6:.4f} kWh)",
        f"segments {s['segments']} (steady {s['segments_steady']}, updated {s['segments_updated']}, "
        f"rejected {s['segments_rejected']})",
        f"mean |rel error| {pct(err)}, after warm-up {pct(erw)}",
    ])  # fmt: skip
