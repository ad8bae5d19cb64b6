"""``gbe compare``: run online estimators side by side on a built-in scenario.

Scenarios (see :mod:`gbe_filters.compare`): ``fig6`` (paper Fig. 6, 1% deviation
at T=15 C, m=1130 kg, grade 0, w=5 m/s), ``ageing`` (rolling resistance +10%
over 200,000 segments), ``mass-step`` (+150 kg), ``hvac-drift`` (HVAC +20%).
"""

from __future__ import annotations

import argparse
import json

from .argtypes import fraction_open, noise_fraction, positive_int, seed

SCENARIO_NAMES = ("fig6", "ageing", "mass-step", "hvac-drift")
DEFAULT_ESTIMATORS = "imm,rls,kf,kf-rw"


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
    p = sub.add_parser("compare", help="compare online estimators on a scenario", description=__doc__)
    p.add_argument("--scenario", choices=SCENARIO_NAMES, default="fig6", help="scenario (default fig6)")
    p.add_argument(
        "--estimators",
        default=DEFAULT_ESTIMATORS,
        help=f"comma-separated list of {', '.join(estimator_names())} (default {DEFAULT_ESTIMATORS})",
    )
    p.add_argument("--segments", type=positive_int, help="number of segments (default: the scenario's)")
    p.add_argument("--seed", type=seed, default=0, help="random seed of the segment stream")
    p.add_argument(
        "--noise", type=noise_fraction, help="relative segment noise (default: the scenario's, 0.005)"
    )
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
    from gbe_filters.errors import CommandError
    from gbe_filters.model.greybox import GreyBoxModel

    names = [s.strip() for s in args.estimators.split(",") if s.strip()]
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
        print(json.dumps(out))
    else:
        print(res.table())
        if args.plot:
            print(f"wrote {out['plot']}")
    return 0
