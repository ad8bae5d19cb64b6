"""``gbe vehicles``: the bundled vehicle presets (``gbe fit --vehicle NAME``), or one vehicle in full."""

from __future__ import annotations

import argparse
import json

from .jsonout import dumps


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("vehicles", help="list the vehicle presets (or show one vehicle)", description=__doc__)
    p.add_argument(
        "vehicle",
        nargs="?",
        default=None,
        metavar="NAME|FILE.toml|fastsim:NAME",
        help="show this vehicle's parameters and ranges",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def _row(v) -> str:
    lo, hi = v.mass_range_kg
    return (
        f"{v.name:16s} {lo:6.0f}-{hi:<6.0f} kg  C_D*A {v.cd * v.area_m2:5.3f} m^2  "
        f"eta {v.eta_traction:.2f}/{v.eta_regen:.2f}  hvac {v.hvac.law:10s} {v.description}"
    )


def run(args: argparse.Namespace) -> int:
    from gbe_filters.model.vehicle_file import load_preset, preset_names, resolve_vehicle

    if args.vehicle is not None:
        v = resolve_vehicle(args.vehicle)
        d = v.to_dict() | {"ranges": {k: list(r) for k, r in v.ranges.items()}}
        print(dumps(d, indent=None if args.json else 1))
        return 0
    vehicles = [load_preset(n) for n in preset_names()]
    if args.json:
        print(
            json.dumps(
                [v.to_dict() | {"ranges": {k: list(r) for k, r in v.ranges.items()}} for v in vehicles]
            )
        )
    else:
        for v in vehicles:
            print(_row(v))
    return 0
