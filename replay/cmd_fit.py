"""``gbe fit``: offline training S1-S5 (paper Fig. 3) into a model file."""

from __future__ import annotations

import argparse
import sys

from .argtypes import count_between, noise_fraction, seed


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit", help="train the grey-box model offline (Kriging S1-S5)", description=__doc__)
    p.add_argument("--sets", type=count_between(2, 100_000), default=400, help="environment sets (Latin hypercube over Table IV)")
    p.add_argument("--points", type=count_between(2, 100_000), default=50, help="speeds per set (Latin hypercube over 5-44 m/s)")
    p.add_argument("--drag-sets", type=count_between(1, 100_000), default=20, help="air-drag data sets for b_31 (S1)")
    p.add_argument("--noise", type=noise_fraction, default=0.01, help="training noise std as a fraction of each set's max output (0 allowed)")
    p.add_argument("--s5", choices=("weighted", "paper"), default="weighted", help="S5: covariance-weighted GLS (default) or the paper's unweighted RLS")
    p.add_argument("--hysteresis", choices=("auto", "mean", "ramp", "none"), default="auto", help="blend in the [-12,-10] band (auto: mean for cubic, none for signed-square)")
    p.add_argument("--tail-basis", choices=("cubic", "signed-square"), default="cubic",
                   help="tail-wind term: the paper's (v+w)^3 (default) or the drag law's v_r|v_r|")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--out", default="model.json", help="model file to write (default model.json)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from gbe_filters.training import TrainingConfig, fit_model

    cfg = TrainingConfig(
        n_sets=args.sets, n_points=args.points, n_drag_sets=args.drag_sets, noise_rel=args.noise,
        seed=args.seed, s5=args.s5, hysteresis=args.hysteresis, tail_basis=args.tail_basis,
    )  # fmt: skip
    try:
        cfg.validate()
    except ValueError as exc:
        from gbe_filters.errors import CommandError

        raise CommandError(str(exc)) from None
    bar = tqdm(total=cfg.n_sets, desc="kriging sets", unit="set", file=sys.stderr, disable=args.quiet)
    model = fit_model(cfg, progress=lambda n, _stage: bar.update(n))
    bar.close()
    model.save(args.out)
    if not args.quiet:
        print(f"wrote {args.out} ({cfg.n_sets} sets x {cfg.n_points} points, s5={cfg.s5}, "
              f"{model.metadata['train_seconds']:.2f} s)", file=sys.stderr)  # fmt: skip
    return 0
