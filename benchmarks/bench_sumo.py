"""SUMO plant check (issue 4): how far SUMO's vehicle is from the paper prior, and how well it is learnt.

1. Steady-state energy per 500 m at 13 and 30 m/s (1000 kg, 15 C, flat, no
   wind) of SUMO's default Energy vehicle, of the SUMO vehicle configured from
   the paper preset (what ``gbe sumo --plant sumo`` drives), and of the prior
   (the bundled trained model).  Measured in SUMO by holding the ego's speed
   on the straight ring road of the bundled network.
2. ``gbe sumo --plant sumo`` with its defaults (bundled network, default
   route, the default estimator ``imm``): ``mean_abs_rel_error_after_warmup``
   -- goal <= 5%, and no worse than the paper's estimators' 2.41% (issue 13)
   -- next to the same run with ``rls``, with the prior frozen (``--estimator
   none``), with ``rls`` and the paper's +-10% saturation, and against SUMO's
   default vehicle.

Usage: python benchmarks/bench_sumo.py [--quick] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json

import numpy as np

RING_EAST = ["a0b0", "b0c0", "c0d0", "d0e0", "e0f0"]


def steady_energy_kj(speed_ms: float, vehicle: str) -> float:
    """SUMO plant energy per 500 m at a held speed on the flat straight ring road (kJ)."""
    import libsumo

    from gbe_filters.drivers.sumo import EGO_ID, SumoConfig, run_cosim

    def hold(sim, t):
        libsumo.vehicle.setSpeedMode(EGO_ID, 0)
        libsumo.vehicle.setSpeed(EGO_ID, speed_ms)

    cfg = SumoConfig(route=RING_EAST, plant="sumo", sumo_vehicle=vehicle, driver_sigma=0.0)
    _, tr, _ = run_cosim(cfg, hooks=[hold])
    ok = (np.abs(tr.speed_ms - speed_ms) < 1e-6) & (np.abs(tr.accel_ms2) < 1e-9)
    return float(np.median(tr.sumo_w[ok])) * 500.0 / speed_ms / 1e3


def gbe_sumo(*argv: str) -> dict:
    """Run ``gbe sumo ... --json`` in-process and return its summary."""
    from gbe_filters.replay.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["sumo", *argv, "--json"])
    if code != 0:
        raise RuntimeError(f"gbe sumo {' '.join(argv)} failed with exit code {code}")
    return json.loads(buf.getvalue())


def run(quick: bool = False) -> dict:
    from gbe_filters.model.greybox import GreyBoxModel

    rows: list[dict] = []
    prior = GreyBoxModel.default().energy(np.array([13.0, 30.0]), 15.0, 1000.0, 0.0, 0.0) / 1e3
    for vehicle, label in (
        ("default", "SUMO default Energy vehicle"),
        ("paper", "SUMO vehicle from the paper preset"),
    ):
        for k, v in enumerate((13.0, 30.0)):
            e = steady_energy_kj(v, vehicle)
            rows.append(
                {
                    "name": f"{label}, 500 m at {v:.0f} m/s",
                    "energy_kJ": e,
                    "prior_rel_diff": float(prior[k] / e - 1.0),
                    "goal": "issue: 101 / 306 kJ" if vehicle == "default" else "",
                }
            )
    for k, v in enumerate((13.0, 30.0)):
        rows.append({"name": f"prior (bundled model), 500 m at {v:.0f} m/s", "energy_kJ": float(prior[k])})
    limit = ("--steps", "3000") if quick else ()
    runs = [
        ("gbe sumo --plant sumo (defaults: imm)", ("--plant", "sumo"), "<= 0.05; issue 13: <= 0.0241"),
        ("same, --estimator rls (saturation off)", ("--plant", "sumo", "--estimator", "rls"), ""),
        ("same, prior frozen (--estimator none)", ("--plant", "sumo", "--estimator", "none"), ""),
        (
            "same, rls with the paper's +-10% saturation",
            ("--plant", "sumo", "--estimator", "rls", "--saturation", "0.1"),
            "",
        ),
        ("same, SUMO default vehicle", ("--plant", "sumo", "--sumo-vehicle", "default"), ""),
        ("gbe sumo --plant physics (defaults)", ("--plant", "physics"), ""),
    ]
    for name, argv, goal in runs:
        s = gbe_sumo(*argv, *limit)
        rows.append(
            {
                "name": name,
                "segments": s["segments"],
                "segments_after_warmup": s["segments_after_warmup"],
                "mean_abs_rel_error": s["mean_abs_rel_error"],
                "after_warmup_rel_error": s["mean_abs_rel_error_after_warmup"],
                "goal": goal,
            }
        )
    return {"benchmark": "sumo", "quick": quick, "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    res = run(args.quick)
    if args.json:
        print(json.dumps(res))
        return
    for r in res["rows"]:
        vals = ", ".join(
            f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items() if k != "name"
        )
        print(f"{r['name']}: {vals}")


if __name__ == "__main__":
    main()
