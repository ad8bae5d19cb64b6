"""``gbe compare``: run online estimators side by side, on a built-in scenario or on your own logs.

Scenarios (see :mod:`gbe_filters.compare`): ``fig6`` (paper Fig. 6, 1% deviation
at T=15 C, m=1130 kg, grade 0, w=5 m/s), ``ageing`` (rolling resistance +10%
over 200,000 segments), ``mass-step`` (+150 kg), ``hvac-drift`` (HVAC +20%).

Logs (``--logs FILE... --profile P [--vehicle V]``): one car's logs in the order given, every
estimator on the same segments, each segment predicted before its update and each trip before it
starts; one table (segment WAPE, trip-ahead error and bias, median trip error over trips >= 1 kWh,
interval coverage and NIS, updates, time per update) as text, ``--json`` or ``--csv FILE``, and
``--plot PNG`` (:mod:`gbe_filters.replay.compare_logs`).
"""

from __future__ import annotations

import argparse
import os

from gbe_filters.errors import CommandError

from .argtypes import fraction_open, gap_s, link_groups, mass_kg, noise_fraction, positive_int, seed
from .jsonout import dumps

SCENARIO_NAMES = ("fig6", "ageing", "mass-step", "hvac-drift")
DEFAULT_ESTIMATORS = "imm,rls,kf,kf-rw"
DEFAULT_LOG_ESTIMATORS = ("imm", "rls", "kf", "kf-rw", "none")
LOG_ONLY = ("profile", "dbc", "vehicle", "mass", "max_gap", "link_groups", "workers", "csv")
SCENARIO_ONLY = ("scenario", "segments", "seed", "noise")


def estimator_names() -> tuple[str, ...]:
    """What ``--estimators`` accepts: the registered kinds and ``paper`` (the paper-faithful path)."""
    from gbe_filters.filters.registry import estimator_kinds

    return (*estimator_kinds(), "paper")


def _saturation(text: str) -> float | None:
    if text.lower() in ("off", "none"):
        return None
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a fraction or 'off': {text!r}") from None
    if not (0.0 <= x < 10.0):
        raise argparse.ArgumentTypeError(f"saturation must be a fraction >= 0 (got {text})")
    return x


def register(sub: argparse._SubParsersAction) -> None:
    from .pipeline_args import add_segmenter_args

    p = sub.add_parser(
        "compare",
        help="compare online estimators on a scenario or on logs",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", choices=SCENARIO_NAMES, default=None, help="scenario (default fig6)")
    p.add_argument(
        "--estimators",
        default=None,
        help=f"comma-separated list of {', '.join(estimator_names())} (default {DEFAULT_ESTIMATORS}; "
        f"with --logs {','.join(DEFAULT_LOG_ESTIMATORS)}; 'paper' is for scenarios)",
    )
    p.add_argument("--segments", type=positive_int, help="number of segments (default: the scenario's)")
    p.add_argument("--seed", type=seed, default=None, help="random seed of the segment stream (default 0)")
    p.add_argument(
        "--noise", type=noise_fraction, help="relative segment noise (default: the scenario's, 0.005)"
    )
    logs = p.add_argument_group("on logs (instead of a scenario)")
    logs.add_argument("--logs", nargs="+", metavar="FILE", help="one car's logs, replayed in this order")
    logs.add_argument("--profile", help="signal profile of the logs, as gbe replay takes it (default auto)")
    logs.add_argument("--dbc", action="append", default=None, metavar="FILE", help="DBC file (CAN profiles)")
    logs.add_argument("--vehicle", metavar="NAME|FILE.toml", help="the vehicle (gbe vehicles lists presets)")
    logs.add_argument("--mass", type=mass_kg, default=None, metavar="KG", help="mass where the log has none")
    logs.add_argument("--max-gap", type=gap_s, default=None, metavar="S", help="time gaps ending a segment")
    logs.add_argument(
        "--link-groups", type=link_groups, default=None, metavar="LIST|none", help="imm's link groups"
    )
    add_segmenter_args(logs)
    logs.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="processes (default: the cores, at most one per estimator)",
    )
    logs.add_argument("--csv", metavar="FILE", help="write the table as CSV")
    p.add_argument(
        "--saturation", type=_saturation, default=0.1, help="saturation fraction or 'off' (default 0.1)"
    )
    p.add_argument("--forgetting", type=fraction_open, help="forgetting factor lambda (default 0.9999)")
    p.add_argument("--model", help="model file (default: the model shipped with the package)")
    p.add_argument("--plot", metavar="PNG", help="write the error / sub-parameter plot to PNG")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gbe_filters.compare import compare_estimators, reference_model
    from gbe_filters.model.greybox import GreyBoxModel

    if args.logs:
        return run_logs(args)
    given = [f"--{k.replace('_', '-')}" for k in LOG_ONLY if getattr(args, k) not in (None, False)]
    if given:
        raise CommandError(f"{', '.join(given)}: for comparisons on logs (--logs FILE...)")
    args.scenario = args.scenario or "fig6"
    from gbe_filters.files.atomic import check_outputs

    check_outputs({"--plot": args.plot}, [args.model])
    args.seed = 0 if args.seed is None else args.seed
    names = [s.strip() for s in (args.estimators or DEFAULT_ESTIMATORS).split(",") if s.strip()]
    known = estimator_names()
    bad = [s for s in names if s not in known]
    if not names or bad:
        raise CommandError(f"--estimators: unknown {', '.join(bad) or '(empty)'} (use {', '.join(known)})")
    if args.segments is not None and args.segments < 1:
        raise CommandError(f"--segments must be >= 1 (got {args.segments})")
    if args.noise is not None and not (0.0 <= args.noise < 1.0):
        raise CommandError(f"--noise must be a fraction in [0, 1) (got {args.noise})")
    kw = {"saturation": args.saturation}
    if args.forgetting is not None:
        if not (0.0 < args.forgetting <= 1.0):
            raise CommandError(f"--forgetting must be in (0, 1] (got {args.forgetting})")
        kw["forgetting"] = args.forgetting
    model = GreyBoxModel.load(args.model) if args.model else reference_model()
    res = compare_estimators(
        {n: n for n in dict.fromkeys(names)},
        args.scenario,
        model=model,
        n_segments=args.segments,
        seed=args.seed,
        noise=args.noise,
        **kw,
    )
    out = res.to_dict(curves=False)
    if args.plot:
        out["plot"] = str(res.plot(args.plot))
    if args.json:
        print(dumps(out))
    else:
        print(res.table())
        if args.plot:
            print(f"wrote {out['plot']}")
    return 0


def run_logs(args: argparse.Namespace) -> int:
    """``gbe compare --logs``: the estimators on one car's logs (:func:`~gbe_filters.replay.compare_logs.compare_logs`)."""

    from gbe_filters.drivers.can_decode import DecoderConfig
    from gbe_filters.files.atomic import check_outputs, write_atomic
    from gbe_filters.filters.online import OnlineConfig

    from .compare_logs import compare_logs
    from .config import ReplayConfig
    from .pipeline_args import segmenter_config_from_args

    given = [f"--{k}" for k in SCENARIO_ONLY if getattr(args, k) is not None]
    if given:
        raise CommandError(f"{', '.join(given)}: for scenarios, not with --logs")
    from .pipeline_args import resolve_profile

    args.profile = resolve_profile(args.profile or "auto", list(args.logs))
    names = [s.strip() for s in (args.estimators or ",".join(DEFAULT_LOG_ESTIMATORS)).split(",") if s.strip()]
    from gbe_filters.filters.registry import estimator_kinds

    kinds = estimator_kinds()
    bad = [s for s in names if s not in kinds]
    if not names or bad:
        raise CommandError(
            f"--estimators: unknown {', '.join(bad) or '(empty)'} with --logs (use {', '.join(kinds)})"
        )
    if len(set(names)) != len(names):
        raise CommandError("--estimators: an estimator is named twice")
    if args.link_groups is not None and "imm" not in names:
        raise CommandError("--link-groups applies to imm, which is not among --estimators")
    kw: dict = {"saturation": args.saturation}
    if args.forgetting is not None:
        kw["forgetting"] = args.forgetting
    config = ReplayConfig(
        decoder=DecoderConfig(profile=args.profile, dbc=tuple(args.dbc or ())),
        segmenter=segmenter_config_from_args(args),
        online=OnlineConfig(**kw),
        model=args.model,
        vehicle=args.vehicle,
        mass_kg=args.mass,
        max_gap_s=args.max_gap,
    )
    check_outputs({"--csv": args.csv, "--plot": args.plot}, [*args.logs, args.model, args.vehicle])
    estimators = {n: n for n in names}
    workers = args.workers or max(1, min(len(names), os.cpu_count() or 1))
    cfg_links = None if args.link_groups is None else {"link_groups": list(args.link_groups)}
    res = compare_logs(args.logs, estimators, config=config, workers=workers, imm=cfg_links)
    out_d = res.to_dict()
    if args.csv:
        write_atomic(args.csv, res.to_csv())
        out_d["csv"] = args.csv
    if args.plot:
        out_d["plot"] = os.fspath(res.plot(args.plot))
    if args.json:
        print(dumps(out_d))
    else:
        print(res.table())
        for k in ("csv", "plot"):
            if k in out_d:
                print(f"wrote {out_d[k]}")
    return 0
