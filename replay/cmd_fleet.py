"""``gbe fleet LOG_OR_DIR ...``: replay many vehicles' logs in parallel on Dask and build a fleet prior.

Logs are grouped by vehicle (``--vehicle-key REGEX`` on the log name: the
named group ``vehicle``, else group 1, else the whole match; default: one
vehicle per file) and each vehicle's logs are replayed in time order with its
own estimator -- the ``gbe replay`` pipeline, one Dask task per vehicle.
Without ``--scheduler`` a ``LocalCluster`` of ``--workers`` processes runs on
this machine; with it the tasks go to that cluster (its workers need
gbe-filters installed and the logs at the same paths).  Tasks are pure and
retried (``--retries``); a worker that dies has its task rescheduled.

Outputs (``--out DIR``): ``fleet_prior.json`` -- a model file for new vehicles
of the type (``gbe replay --model DIR/fleet_prior.json``), ``vehicles.csv``
and ``vehicles.json`` (per vehicle: totals, errors, theta and covariance,
Mahalanobis distance from the fleet), ``fleet.json`` (the ``--json``
summary) and with ``--segments`` the per-segment CSV of every vehicle.
Needs the ``fleet`` extra: ``pip install gbe-filters[fleet]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from .argtypes import positive_float, positive_int, workers
from .jsonout import dumps
from .pipeline_args import add_pipeline_args

_CLI_ONLY = ("--checkpoint", "--checkpoint-every", "--resume")


def _alpha(text: str) -> float:
    x = positive_float(text)
    if not x < 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1), got {text!r}")
    return x


def _retries(text: str) -> int:
    """argparse type: 0 (no retries) or a positive integer."""
    return 0 if text.strip() == "0" else positive_int(text)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fleet",
        help="replay many vehicles' logs on Dask; fleet prior and outlier report",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("logs", nargs="+", metavar="LOG_OR_DIR", help="CAN logs, or directories searched for them")
    add_pipeline_args(p, link_default="none: the fleet fuses and compares the sub-parameters")
    for a in p._actions:  # gbe replay's checkpoint options do not apply: Dask retries tasks instead
        if any(o in _CLI_ONLY for o in a.option_strings):
            a.help = argparse.SUPPRESS
    p.add_argument(
        "--vehicle-key",
        default=None,
        metavar="REGEX",
        help="regex on the log name giving the vehicle (group 'vehicle' or 1); default: one per file",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Dask scheduler to use (e.g. tcp://host:8786); default: a LocalCluster here",
    )
    p.add_argument(
        "--connect-timeout",
        type=positive_float,
        default=30.0,
        metavar="S",
        help="seconds to wait for --scheduler (default 30)",
    )
    p.add_argument(
        "--workers",
        type=workers,
        default=2,
        help="LocalCluster worker processes (default 2, at most 4 x CPUs)",
    )
    p.add_argument(
        "--sequential", action="store_true", help="no Dask: replay the vehicles one by one in this process"
    )
    p.add_argument("--retries", type=_retries, default=3, help="Dask retries of a failed task (default 3)")
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="write fleet_prior.json, vehicles.csv/.json, fleet.json here",
    )
    p.add_argument(
        "--segments", action="store_true", help="also write DIR/segments/<vehicle>.csv (needs --out)"
    )
    p.add_argument(
        "--spread",
        choices=("dl", "empirical", "none"),
        default="dl",
        help="between-vehicle spread added to the prior: DerSimonian-Laird (default), empirical, none",
    )
    p.add_argument("--alpha", type=_alpha, default=0.01, help="outlier test level (chi-square; default 0.01)")
    p.add_argument(
        "--keep-outliers",
        action="store_true",
        help="keep vehicles flagged as outliers in the fleet prior (default: leave them out)",
    )
    p.add_argument(
        "--min-updates",
        type=positive_int,
        default=1,
        help="segments a vehicle must have updated in a regime to enter its fusion (default 1)",
    )
    p.set_defaults(func=run)


def _text(summary: dict) -> str:
    lines = [
        f"fleet: {summary['vehicles']} vehicles ({summary['vehicles_ok']} ok), {summary['logs']} logs, "
        f"{summary['frames']} frames, {summary['segments']} segments in {summary['elapsed_s']:.2f} s "
        f"({summary['runner']})",
        f"{'vehicle':<24} {'logs':>4} {'segments':>8} {'updated':>7} {'mean|err|':>9} {'d2/df main':>12}  outlier",
    ]
    for r in summary["per_vehicle"]:
        err = r["mean_abs_rel_error"]
        d2 = "" if r["d2_main"] is None else f"{r['d2_main']:.1f}/{r['df_main']}"
        flag = (
            "" if r["outlier_main"] is None else ("YES" if r["outlier_main"] or r["outlier_tail"] else "no")
        )
        lines.append(
            f"{r['vehicle']:<24} {r['logs']:>4} {r['segments'] if r['segments'] is not None else '-':>8} "
            f"{r['segments_updated'] if r['segments_updated'] is not None else '-':>7} "
            f"{'' if err is None else f'{100 * err:.2f}%':>9} {d2:>12}  {flag}"
            + (f"  error: {r['error']}" if r["error"] else "")
        )
    fp = summary["fleet_prior"]
    if fp:
        excl = (fp["metadata"] or {}).get("excluded", {})
        used = ", ".join(
            (f"{r} from {len(v)} vehicles" if v else f"{r} kept from the prior (no vehicle updated it)")
            + (f" (outliers left out: {', '.join(excl[r])})" if excl.get(r) else "")
            for r, v in fp["vehicles_used"].items()
        )
        where = summary.get("outputs", {}).get("fleet_prior.json")
        lines.append(f"fleet prior: {used}" + (f" -> {where}" if where else " (use --out DIR to write it)"))
    return "\n".join(lines)


def _show_progress(futures: list) -> None:
    """Dask's text progress bar, on stderr (it writes to stdout, which is for --json)."""
    import contextlib

    from dask.distributed import progress

    with contextlib.redirect_stdout(sys.stderr):
        progress(futures)
        print(file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from gbe_filters.errors import CommandError

    from .fleet import (
        check_config,
        dask_client,
        fleet_config,
        group_logs,
        run_dask,
        run_sequential,
        summarise,
        summary_dict,
        write_outputs,
    )
    from .pipeline_args import replay_config_from_args

    if args.checkpoint or args.resume:
        raise CommandError(
            "--checkpoint/--resume belong to gbe replay; gbe fleet tasks are retried by Dask instead"
        )
    if args.segments and not args.out:
        raise CommandError("--segments needs --out DIR")
    if args.sequential and args.scheduler:
        raise CommandError("--sequential and --scheduler exclude each other")
    config = fleet_config(replay_config_from_args(args))
    check_config(config)
    if args.out and os.path.isdir(args.out):  # what the fleet writes into --out must not be one of its inputs
        from gbe_filters.files.atomic import check_outputs

        from .cmd_replay import input_paths

        others = input_paths(config)
        names = ("fleet_prior.json", "vehicles.csv", "vehicles.json", "fleet.json")
        check_outputs(
            {f"--out {os.path.join(args.out, n)}": os.path.join(args.out, n) for n in names},
            [*(p for p in args.logs if os.path.isfile(p)), others["profile"], *others["dbc"], others["model"],
             others["vehicle"]],
        )  # fmt: skip
    base_model = config.load_model()
    groups = group_logs(args.logs, args.vehicle_key)
    t0 = time.perf_counter()
    if args.sequential:
        results = run_sequential(groups, config, keep_rows=args.segments)
        runner = "sequential, 1 process"
    else:
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise CommandError(
                "gbe fleet needs Dask: pip install 'gbe-filters[fleet]' (or use --sequential)"
            ) from None
        show = not args.quiet and sys.stderr.isatty()
        with dask_client(args.scheduler, args.workers, timeout_s=args.connect_timeout) as client:
            runner = (
                f"Dask scheduler {args.scheduler}"
                if args.scheduler
                else f"Dask LocalCluster, {args.workers} workers"
            )
            results = run_dask(
                groups,
                config,
                client,
                retries=args.retries,
                keep_rows=args.segments,
                on_submitted=_show_progress if show else None,
            )
    elapsed = time.perf_counter() - t0
    res = summarise(
        results,
        base_model,
        spread=args.spread,
        alpha=args.alpha,
        min_updates=args.min_updates,
        keep_outliers=args.keep_outliers,
        settings=config.settings(),
    )
    summary = summary_dict(
        res, {"elapsed_s": elapsed, "runner": runner, "spread": args.spread, "alpha": args.alpha}
    )
    if args.out:
        try:
            write_outputs(res, args.out, summary)  # sets summary["outputs"]
        except OSError as exc:
            raise CommandError(f"cannot write outputs to {args.out} ({exc.strerror or exc})") from None
    for e in res.errors:
        print(f"gbe fleet: vehicle {e['vehicle']}: {e['error']}", file=sys.stderr)
    if args.json:
        print(dumps(summary, default=float))
    elif not args.quiet:
        print(_text(summary))
    return 0
