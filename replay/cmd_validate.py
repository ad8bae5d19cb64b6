"""``gbe validate``: grey-box vs its own plant on a fresh test set; Tables VI and VII; plots.

The test set spans the model's own ranges and the truth is the model's own
vehicle and plant (recorded in the model file): the battery-side baseline, or
FASTSim for a model trained with ``--plant fastsim``.  A model learnt online
(``gbe replay --save-model``) is compared with the same plant, and the report
says so: it differs from it by what it learnt from the real car.
"""

from __future__ import annotations

import argparse

from .argtypes import count_between, seed
from .jsonout import dumps


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="validate a model against the physics baseline", description=__doc__)
    p.add_argument("--model", help="model file (default: the model shipped with the package)")
    p.add_argument("--seed", type=seed, default=1, help="seed of the test set")
    p.add_argument(
        "--n-test",
        type=count_between(10, 10_000_000),
        default=None,
        help="number of test points (default 5000; 400 for a FASTSim-trained model)",
    )
    p.add_argument("--plots", metavar="DIR", help="write Fig. 4/5/8-style PNG plots into DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gbe_filters.fit.validation import format_report, validate
    from gbe_filters.model.greybox import GreyBoxModel

    if args.plots:  # before the work: a directory that cannot be one is said at once
        from gbe_filters.files.fileio import check_output_dir

        check_output_dir(args.plots, "--plots")
    model = GreyBoxModel.load(args.model) if args.model else GreyBoxModel.default()
    if args.n_test is None:
        args.n_test = 400 if model.plant == "fastsim" else 5000
    if args.n_test < 10:
        from gbe_filters.errors import CommandError

        raise CommandError(f"--n-test must be >= 10 (got {args.n_test})")
    rep = validate(model, seed=args.seed, n_test=args.n_test)
    out = rep.to_dict()
    note = learnt_note(model)
    if note:
        out["learnt"] = note
    if args.plots:
        from gbe_filters.fit.plots import validation_plots

        out["plots"] = [str(p) for p in validation_plots(model, rep, args.plots)]
    if args.json:
        print(dumps(out))
    else:
        if note:
            print(note["note"])
        print(format_report(rep))
        for p in out.get("plots", []):
            print(f"wrote {p}")
    return 0


def learnt_note(model) -> dict | None:
    """For a model learnt online: what the comparison is, and why it differs from its plant."""
    online = model.metadata.get("online") if isinstance(model.metadata, dict) else None
    if not isinstance(online, dict):
        return None
    n, km = online.get("n_updated"), online.get("distance_km")
    where = f"{n} segments" + (f", {km:.0f} km" if isinstance(km, int | float) else "")
    text = (
        f"This model was learnt online ({online.get('estimator')}, {where}) from logs of the real car. It is "
        f"compared below with the physics plant of its vehicle ({model.vehicle.name}), which the offline fit "
        "started from: the differences are what it learnt from the car (tyres, drag, HVAC, a base power "
        "the plant does not have), not fit errors. To test a learnt model, replay logs it has not seen: "
        "gbe replay LOGS --model MODEL --estimator none."
    )
    return {"estimator": online.get("estimator"), "segments": n, "distance_km": km, "note": text}
