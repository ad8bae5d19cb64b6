"""``gbe demo``: SUMO -> CAN (virtual bus) -> the estimators side by side (imm, RLS, Kalman) -> router, on bundled data."""

from __future__ import annotations

import argparse
import math
import sys

from .argtypes import duration, fraction, positive_int, seed
from .jsonout import dumps


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="end-to-end demo on bundled data (SUMO, live CAN, estimators, router)",
        description=__doc__,
    )
    p.add_argument("--out-dir", default="gbe-demo-out", help="output directory (default ./gbe-demo-out)")
    p.add_argument(
        "--duration",
        type=duration,
        default=None,
        metavar="S",
        help="simulated seconds (default: the whole 34 km route)",
    )
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument(
        "--plant", choices=("physics", "sumo"), default="physics", help="truth plant (default physics)"
    )
    p.add_argument(
        "--ageing",
        type=fraction,
        default=0.002,
        metavar="PER_KM",
        help="physics plant: rolling-resistance growth per km (default 0.002 = +0.2%%/km)",
    )
    p.add_argument(
        "--replan-every",
        type=positive_int,
        default=10,
        metavar="N",
        help="re-plan the route every N segments",
    )
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gbe_filters.errors import CommandError

    from .demo import DemoConfig, format_summary, run_demo

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise CommandError(f"--duration must be a finite number > 0, got {args.duration}")
    if args.replan_every < 1:
        raise CommandError(f"--replan-every must be >= 1, got {args.replan_every}")
    if not (0.0 <= args.ageing < 0.1):
        raise CommandError(f"--ageing must be in [0, 0.1) per km, got {args.ageing}")
    from gbe_filters.files.fileio import check_output_dir

    check_output_dir(args.out_dir, "--out-dir")
    cfg = DemoConfig(
        out_dir=args.out_dir,
        plant=args.plant,
        seed=args.seed,
        duration_s=args.duration,
        ageing_per_km=args.ageing,
        replan_every=args.replan_every,
        progress=not (args.quiet or args.json),
    )
    s = run_demo(cfg)
    if args.json:
        print(dumps(s))
    else:
        print(format_summary(s))
        print(f"wrote {args.out_dir}/: {', '.join(s['files'])}", file=sys.stderr)
    return 0
