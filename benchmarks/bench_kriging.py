"""Kriging fit per environment set, and the whole S1-S5 run, vs pydacefit.

Goals (issue 2): <= 5 ms median per environment set of 50 points; S1-S5 for
1000 environment sets <= 10 s on a 2-core machine; no slower than pydacefit
(which fixes its jitter and cannot take our [1/x, 1, x, x^2] basis: it
standardises x, so 1/x would cross zero -- it is timed with its quadratic
trend and Gaussian correlation, the nearest it offers).

Usage: python benchmarks/bench_kriging.py [--quick] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from gbe_filters.fit.kriging import basis, fit_kriging
from gbe_filters.fit.training import TrainingConfig, fit_model


def _data(rng: np.random.Generator, n: int = 50) -> tuple[np.ndarray, np.ndarray]:
    x = rng.uniform(5, 44, n)
    y = basis(x) @ np.array([3.5e5, 8e4, 50.0, 60.0])
    return x, y + 0.01 * np.abs(y).max() * rng.standard_normal(n)


def _median_ms(fn, reps: int) -> float:
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * float(np.median(ts))


def run(quick: bool = False) -> dict:
    rng = np.random.default_rng(0)
    sets = [_data(rng) for _ in range(5 if quick else 40)]
    for x, y in sets[:2]:
        fit_kriging(x, y)  # warm-up
    ours = float(
        np.median([_median_ms(lambda x=x, y=y: fit_kriging(x, y), 1 if quick else 3) for x, y in sets])
    )
    rows = [
        {
            "name": "kriging fit, 1 set of 50 points (ours, with nugget MLE)",
            "median_ms": ours,
            "goal": "<= 5 ms",
        }
    ]
    ratio = None
    try:
        from pydacefit.corr import corr_gauss
        from pydacefit.dace import DACE
        from pydacefit.regr import regr_quadratic

        def dace(x, y):
            DACE(
                regr=regr_quadratic,
                corr=corr_gauss,
                theta=np.array([1.0]),
                thetaL=np.array([1e-5]),
                thetaU=np.array([100.0]),
            ).fit(x[:, None], y)

        theirs = float(
            np.median([_median_ms(lambda x=x, y=y: dace(x, y), 1 if quick else 3) for x, y in sets])
        )
        ratio = theirs / ours
        rows.append(
            {"name": "pydacefit DACE fit, same data (quadratic trend, fixed jitter)", "median_ms": theirs}
        )
        rows.append({"name": "kriging fit speed vs pydacefit", "ratio": ratio, "goal": ">= 1 (no slower)"})
    except ImportError:
        rows.append(
            {"name": "kriging fit speed vs pydacefit", "ratio": None, "goal": "pydacefit not installed"}
        )
    n_sets = 50 if quick else 1000
    t = time.perf_counter()
    fit_model(TrainingConfig(n_sets=n_sets))
    total = time.perf_counter() - t
    rows.append(
        {
            "name": f"S1-S5 training, {n_sets} environment sets x 50 points",
            "seconds": total,
            "goal": "<= 10 s for 1000",
        }
    )
    return {
        "benchmark": "kriging",
        "rows": rows,
        "ratio_vs_pydacefit": ratio,
        "ratio_goal": ">= 1 (no slower)",
        "kriging_ms_per_set": ours,
        "training_s": total,
        "training_sets": n_sets,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny size (smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    res = run(args.quick)
    if args.json:
        print(json.dumps(res))
        return
    for r in res["rows"]:
        if "ratio" in r:
            continue
        val = f"{r['median_ms']:.2f} ms" if "median_ms" in r else f"{r['seconds']:.2f} s"
        print(f"{r['name']:<70} {val:>10}  {r.get('goal', '')}")
    if res["ratio_vs_pydacefit"] is not None:
        print(f"ratio pydacefit/ours: {res['ratio_vs_pydacefit']:.2f}x (goal >= 1)")
    else:
        print("pydacefit not installed: no ratio (pip install pydacefit)")


if __name__ == "__main__":
    main()
