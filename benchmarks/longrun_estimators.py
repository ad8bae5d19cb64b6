"""Long-run numerical health of the estimators on poorly exciting data (issue 7).

10^6 updates (``--quick``: 10^4) with lambda = 0.9999 for RLS and the equivalent
Kalman filter, and the random-walk Kalman filter, on stretches of constant
speed and environment (see :mod:`gbe_filters.filters.health`): P must stay
symmetric positive definite and within its variance bound, theta finite and
inside the saturation band, and the estimator must converge after the final
change.  Prints a table (or ``--json``).

Usage: ``python benchmarks/longrun_estimators.py [--quick] [--updates N] [--json]``
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gbe_filters.compare import reference_model  # noqa: E402
from gbe_filters.filters import RLS, KalmanEstimator  # noqa: E402
from gbe_filters.filters.health import longrun_health  # noqa: E402
from gbe_filters.filters.settings import DEFAULT_PROCESS_NOISE_REL  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="10^4 updates (smoke test)")
    ap.add_argument("--updates", type=int, help="number of updates (default 10^6)")
    ap.add_argument(
        "--stretches",
        type=int,
        help="stretches of constant speed/environment (default: one per 50,000 updates, >= 2)",
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    n = args.updates or (10_000 if args.quick else 1_000_000)
    stretches = args.stretches or max(2, n // 50_000)
    model = reference_model()
    makers = {
        "rls": lambda: RLS.from_model(model, forgetting=0.9999, saturation=0.1),
        "kf": lambda: KalmanEstimator.from_model(model, forgetting=0.9999, saturation=0.1),
        "kf-rw": lambda: KalmanEstimator.from_model(
            model, process_noise_rel=DEFAULT_PROCESS_NOISE_REL, saturation=0.1
        ),
    }
    theta_true = model.theta["main"] * 1.005
    out = {}
    for name, make in makers.items():
        rep = longrun_health(
            make(), theta_true, n_updates=n, n_stretches=stretches, check_every=max(1, n // 1000)
        )
        out[name] = rep.to_dict()
        if not args.json:
            d = out[name]
            print(
                f"{name:6s} {n} updates in {d['seconds']:.1f} s: healthy {d['healthy']} "
                f"(checks {d['n_checks']}, not SPD {d['n_not_spd']}, over bound {d['n_over_bound']}, "
                f"outside band {d['n_outside_band']}, non-finite {d['n_nonfinite_theta']}); "
                f"rejected {d['n_rejected']}, bounded {d['n_bounded']}, saturated {d['n_saturated']}; "
                f"max var/prior {d['max_var_ratio']:.3f}, min eig P_s {d['min_eig_scaled']:.2e}, "
                f"max cond {d['max_cond_scaled']:.2e}, error after the change {100 * d['final_rel_error']:.4f}%"
            )
    if args.json:
        print(json.dumps(out))
    return 0 if all(d["healthy"] for d in out.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
