"""Every vehicle preset: ``gbe fit --vehicle P`` (its defaults, physics plant) then ``gbe validate`` (issue 12).

Per preset: the training time (goal <= 5 s at gbe fit's default sizes) and the validation
figures against the preset's own battery-side baseline (5000 test points,
seed 1): exact region (traction, w >= -10, v + w >= 0) max and mean, all
points p99 and mean, the regeneration region and all points but it.  Goals
(issue 12): exact-region max <= 1.5%, p99 <= 2.5%, mean <= 0.3%.

Usage: python benchmarks/bench_vehicles.py [--quick] [--json]
"""

from __future__ import annotations

import time

from gbe_filters.fit.training import DEFAULT_SIZES, TrainingConfig, fit_model
from gbe_filters.fit.validation import validate
from gbe_filters.model.vehicle_file import preset_names, resolve_vehicle


def run(quick: bool = False) -> dict:
    rows = []
    for name in preset_names()[: 2 if quick else None]:
        n_sets, n_points = (80, 20) if quick else DEFAULT_SIZES["physics"]  # gbe fit's own
        cfg = TrainingConfig(vehicle=resolve_vehicle(name), n_sets=n_sets, n_points=n_points)
        t0 = time.perf_counter()
        model = fit_model(cfg)
        fit_s = time.perf_counter() - t0
        s = validate(model, seed=1, n_test=500 if quick else 5000).summary
        pct = {
            k: 100 * s[k]
            for k in (
                "max_rel_error_exact_region",
                "mean_rel_error_exact_region",
                "p99_rel_error",
                "mean_rel_error",
                "p99_rel_error_regen",
                "mean_rel_error_regen",
                "p99_rel_error_no_regen",
                "mean_rel_error_no_regen",
            )
            if s[k] == s[k]
        }
        rows.append(
            {
                "name": f"{name}: gbe fit ({cfg.n_sets} sets) + gbe validate",
                "n_regen_region": s["n_regen_region"],
                **{f"{k}_pct": v for k, v in pct.items()},
                "fit_s": fit_s,
                "goal": "fit <= 5 s; exact max <= 1.5%, p99 <= 2.5%, mean <= 0.3%",
            }
        )
    return {"benchmark": "bench_vehicles", "rows": rows}


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks import script_main

    script_main(run, __doc__)
