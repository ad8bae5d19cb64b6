"""``gbe fit``: offline training S1-S5 (paper Fig. 3) into a model file.

``--vehicle`` names a preset (``gbe vehicles`` lists them), a vehicle file
(``.toml``) or ``fastsim:NAME`` (a FASTSim vehicle, NAME as
``fastsim.Vehicle.list_resources()`` prints it); the training ranges and the
plant's vehicle come from it and are recorded in the model file.
``--plant fastsim`` trains from FASTSim cruises instead of the battery-side
baseline (``pip install "gbe-filters[fastsim]"``).
"""

from __future__ import annotations

import argparse
import sys
from typing import Literal

from .argtypes import count_between, noise_fraction, seed


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit", help="train the grey-box model offline (Kriging S1-S5)", description=__doc__)
    p.add_argument(
        "--sets",
        type=count_between(8, 100_000),
        default=None,
        help="environment sets (Latin hypercube over the vehicle's ranges; default 400, fastsim 120)",
    )
    p.add_argument(
        "--points",
        type=count_between(6, 100_000),
        default=None,
        help="speeds per set (Latin hypercube over its speed range; default 50, fastsim 12)",
    )
    p.add_argument(
        "--drag-sets", type=count_between(1, 100_000), default=20, help="air-drag data sets for b_31 (S1)"
    )
    p.add_argument(
        "--noise",
        type=noise_fraction,
        default=0.01,
        help="training noise std as a fraction of each set's max output (0 allowed)",
    )
    p.add_argument(
        "--s5",
        choices=("weighted", "paper"),
        default="weighted",
        help="S5: covariance-weighted GLS (default) or the paper's unweighted RLS",
    )
    p.add_argument(
        "--hysteresis",
        choices=("auto", "mean", "ramp", "none"),
        default="auto",
        help="blend in the [-12,-10] band (auto: mean for cubic, none for signed-square)",
    )
    p.add_argument(
        "--tail-basis",
        choices=("auto", "cubic", "signed-square"),
        default="auto",
        help="tail-wind term: the paper's (v+w)^3 or the drag law's v_r|v_r| (default auto: the cubic for a "
        "lossless vehicle such as the paper's, signed-square behind a drivetrain)",
    )
    p.add_argument(
        "--vehicle",
        default="paper",
        metavar="NAME|FILE.toml|fastsim:NAME",
        help="vehicle preset, vehicle file or FASTSim vehicle (default paper)",
    )
    p.add_argument(
        "--plant",
        choices=("physics", "fastsim"),
        default=None,
        help="training plant: battery-side baseline (default) or FASTSim (default for fastsim: vehicles)",
    )
    p.add_argument(
        "--regen-sets",
        choices=("include", "exclude"),
        default="exclude",
        help="with a drivetrain: fit only sets without regeneration (default: exact in traction) "
        "or all sets (a compromise everywhere)",
    )
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--out", default="model.json", help="model file to write (default model.json)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from gbe_filters.fit.training import DEFAULT_SIZES, TrainingConfig, fit_model
    from gbe_filters.model.vehicle_file import resolve_vehicle

    vehicle = resolve_vehicle(args.vehicle)
    plant: Literal["physics", "fastsim"] = args.plant or (
        "fastsim" if args.vehicle.startswith("fastsim:") else "physics"
    )  # --plant has these choices
    sets, points = DEFAULT_SIZES[plant]
    cfg = TrainingConfig(
        n_sets=sets if args.sets is None else args.sets,
        n_points=points if args.points is None else args.points,
        n_drag_sets=args.drag_sets,
        noise_rel=args.noise,
        seed=args.seed,
        s5=args.s5,
        hysteresis=args.hysteresis,
        tail_basis=args.tail_basis,
        vehicle=vehicle,
        plant=plant,
        regen_sets=args.regen_sets,
    )
    try:
        cfg.validate()
    except ValueError as exc:
        from gbe_filters.errors import CommandError

        raise CommandError(str(exc)) from None
    from gbe_filters.files.atomic import check_outputs

    check_outputs({"--out": args.out}, [args.vehicle])  # refused before the fit, not after it
    bar = tqdm(total=cfg.n_sets, desc="kriging sets", unit="set", file=sys.stderr, disable=args.quiet)
    model = fit_model(cfg, progress=lambda n, _stage: bar.update(n))
    bar.close()
    model.save(args.out)
    if not args.quiet:
        print(
            f"wrote {args.out} (vehicle {vehicle.name}, plant {plant}, {cfg.n_sets} sets x {cfg.n_points} points, "
            f"s5={cfg.s5}, {model.metadata['train_seconds']:.2f} s)",
            file=sys.stderr,
        )
        tv = model.vehicle
        if tv.device is not None:  # what the fit identified beside the sub-parameters (FASTSim)
            print(
                f"identified: traction efficiency {tv.eta_traction:.3f}, regeneration {tv.eta_traction * tv.eta_regen:.3f} "
                f"(wheel to battery); HVAC law around {tv.device.setpoint_c:g} C: "
                f"{float(tv.device.power(-5.0, 0.0)):.0f} W standing / {float(tv.device.power(-5.0, 15.0)):.0f} W at "
                f"15 m/s at -5 C; cabin warm-up {tv.warmup.capacity_j_per_k / 1e3:.1f} kJ/K at "
                f"{tv.warmup.power_w / 1e3:.1f} kW",
                file=sys.stderr,
            )
    return 0
