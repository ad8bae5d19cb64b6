"""``gbe model curve MODEL``: a model's consumption in Wh/km against steady speed, per ambient temperature.

A model file from ``gbe fit`` (the offline fit) or ``gbe replay --save-model`` (learnt from your logs):
its energy at steady speeds on a flat road without wind, with the std of the model's own uncertainty
(its sub-parameters' covariance), as a table, ``--json`` or ``--plot PNG``
(:mod:`gbe_filters.model.curve`).
"""

from __future__ import annotations

import argparse

from .argtypes import float_between, mass_kg, temperature_c
from .jsonout import dumps


def _numbers(text: str, each=None) -> list[float]:
    """A comma-separated list of numbers, each checked by ``each`` (an :mod:`.argtypes` type) if given."""
    parts = [x.strip() for x in text.split(",") if x.strip()]
    if not parts:
        raise argparse.ArgumentTypeError("an empty list")
    if each is not None:
        return [each(x) for x in parts]
    try:
        return [float(x) for x in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of numbers: {text!r}") from None


speed_kmh = float_between(1.0, 540.0, "km/h")
"""A steady speed in km/h (1 .. 540: the model has a 1/v term; at most 150 m/s)."""


def _temperatures(text: str) -> list[float]:
    return _numbers(text, temperature_c)


def _speeds_kmh(text: str) -> list[float]:
    return _numbers(text, speed_kmh)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("model", help="what a model file says (gbe model curve MODEL)", description=__doc__)
    s = p.add_subparsers(dest="what", metavar="curve", required=True)
    c = s.add_parser(
        "curve",
        help="consumption (Wh/km) against speed per temperature",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c.add_argument("model", metavar="MODEL.json", help="model file (gbe fit --out, gbe replay --save-model)")
    c.add_argument(
        "--temperature",
        type=_temperatures,
        default=None,
        metavar="C,C,...",
        help="ambient temperatures in C, e.g. --temperature=-10,20 (default -10,0,10,20,30)",
    )
    c.add_argument(
        "--speeds",
        type=_speeds_kmh,
        default=None,
        metavar="KMH,...",
        help="steady speeds in km/h (default 20..130)",
    )
    c.add_argument("--mass", type=mass_kg, default=None, metavar="KG", help="mass (default: the vehicle's)")
    c.add_argument("--plot", metavar="PNG", help="write the curves with their +-1 std bands")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gbe_filters.files.atomic import save_figure
    from gbe_filters.model.curve import DEFAULT_SPEEDS_KMH, DEFAULT_TEMPERATURES_C, consumption_curve
    from gbe_filters.model.greybox import GreyBoxModel

    model = GreyBoxModel.load(args.model)
    curve = consumption_curve(
        model,
        speeds_kmh=args.speeds or DEFAULT_SPEEDS_KMH,
        temperatures_c=args.temperature or DEFAULT_TEMPERATURES_C,
        mass_kg=args.mass,
    )
    out = curve.to_dict()
    if args.plot:
        out["plot"] = str(save_figure(curve.figure(), args.plot, inputs=[args.model]))
    if args.json:
        print(dumps(out))
        return 0
    if curve.learnt:
        km = curve.learnt.get("distance_km")
        print(
            f"learnt online ({curve.learnt.get('estimator')}, {curve.learnt.get('n_updated')} segments"
            + (f", {km:.0f} km" if isinstance(km, int | float) else "")
            + ")"
        )
    print(curve.table())
    if args.plot:
        print(f"wrote {out['plot']}")
    return 0
