"""FASTSim thermal vehicles as the plant: grey-box trained from FASTSim vs FASTSim (issues 12, 22).

For the 2016 Nissan Leaf 30 kWh and the 2020 Chevrolet Bolt EV (FASTSim's
thermal records):

1. ``gbe fit --vehicle "fastsim:NAME"`` equivalent: the drivetrain
   identified from acceleration/braking runs, the HVAC law (temperature and
   speed, its own standstill value) and the cabin warm-up fitted to
   FASTSim's cabin, S1-S5 on FASTSim constant-speed cruises of propulsion
   alone (battery less HVAC and auxiliary power) over the FASTSim plant's
   ranges (:data:`gbe_filters.fit.fastsim_plant.FASTSIM_RANGES`); the
   training time is reported.
2. Held-out constant-speed points (their own Latin hypercube, seed 1) within
   the ranges: max / p99 / mean relative error (goal p99 <= 3%).
3. UDDS and HWFET, each driven twice in a row, by FASTSim at -5, 10, 23 and
   35 C (FASTSim's mass, flat): the trace becomes telemetry (time, speed,
   battery power, temperature), the online segmenter cuts it into 500 m
   segments and the grey-box -- without updating -- predicts each one with
   the trace-integrated regressor (:mod:`gbe_filters.model.trace`); the trip
   energy compared is that of the complete segments.  Three ways (goal: every
   trip within 3 %): the model's own HVAC law with the cabin at its set-point;
   FASTSim's HVAC power given as a measured column (it replaces the law); and
   at -5 C from a cold-soaked cabin (FASTSim's cabin starts at ambient; the
   telemetry carries FASTSim's cabin temperature, whose first value starts
   the model's warm-up), with the law and with the HVAC power measured.
4. The warm-up learnt online (issue 22): the cold-soaked UDDS x2 at -5 C
   driven three times by the default ``imm`` from a vehicle file with half
   the fitted warm-up (energy and power), each trip predicted before it
   starts; the first and last trip's error and the learnt capacity (goal:
   from the second trip within 3 %).  Not in ``--quick`` (23 C only).

Skips cleanly (one row saying so) when FASTSim is not installed.

Usage: python benchmarks/bench_fastsim_leaf.py [--quick] [--json]
"""

from __future__ import annotations

import time

import numpy as np

VEHICLE = "2016 Nissan Leaf 30 kWh thrml"
VEHICLES = (VEHICLE, "2020 Chevrolet Bolt EV thrml")
CYCLES = ("udds", "hwfet")
TEMPERATURES = (-5.0, 10.0, 23.0, 35.0)


def run_telemetry(
    run: dict, temperature_c: float, mass_kg: float, hvac_measured: bool = False, cabin: bool = False
):
    """A FASTSim run as telemetry: speed, battery power; flat, still air, one temperature and mass.

    ``hvac_measured``: FASTSim's HVAC power as the measured HVAC column; ``cabin``: its cabin temperature.
    """
    from gbe_filters.drivers.telemetry import Telemetry

    n = run["t"].size
    return Telemetry(
        run["t"],
        run["speed_ms"],
        run["power_w"],
        np.full(n, temperature_c),
        np.zeros(n),
        np.full(n, mass_kg),
        np.zeros(n),
        run["hvac_w"] if hvac_measured else np.full(n, np.nan),
        cabin_c=run["cabin_c"] if cabin else None,
    )


def trace_prediction(
    model, run: dict, temperature_c: float, mass_kg: float, hvac_measured: bool = False, cabin: bool = False
) -> dict:
    """The trip over its complete segments, predicted with the trace-integrated regressor (no updating)."""
    from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.model.trace import TraceModel

    tel = run_telemetry(run, temperature_c, mass_kg, hvac_measured, cabin)
    segments = Segmenter(SegmenterConfig(), TraceModel.from_model(model)).push(tel)
    frozen = OnlineModel(model, estimator="none")
    pred = sum(frozen.predict(s)[0] for s in segments)
    measured = sum(s.energy_j for s in segments)
    return {
        "measured_kwh": measured / 3.6e6,
        "predicted_kwh": pred / 3.6e6,
        "error_pct": 100 * (pred / measured - 1.0),
        "segments": len(segments),
    }


def twice(t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A cycle driven twice in a row (the second start one step after the first's end)."""
    return np.concatenate([t, t[-1] + 1.0 + t]), np.concatenate([v, v])


def vehicle_rows(name: str, quick: bool, fit_model, validate, TrainingConfig) -> list[dict]:
    """The fit, held-out and cycle rows of one FASTSim vehicle."""
    from gbe_filters.fit.fastsim_plant import fastsim_vehicle, run_cycle, standard_cycle

    veh = fastsim_vehicle(name)
    cfg = TrainingConfig(
        vehicle=veh,
        plant="fastsim",
        n_sets=8 if quick else 120,
        n_points=6 if quick else 12,
        n_drag_sets=4 if quick else 20,
        noise_rel=0.0,
    )
    t0 = time.perf_counter()
    model = fit_model(cfg)
    fit_s = time.perf_counter() - t0
    tv = model.vehicle
    rows: list[dict] = [
        {
            "name": f"gbe fit --vehicle fastsim:{name} ({cfg.n_sets} sets x {cfg.n_points} cruises)",
            "fit_s": fit_s,
            "cruises": cfg.n_sets * cfg.n_points,
        },
        {
            "name": f"{name}: identified drivetrain and cabin",
            "eta_traction": tv.eta_traction,
            "regen_efficiency": tv.eta_traction * tv.eta_regen,
            "rotational_mass_factor": tv.rotational_mass_factor,
            "warmup_kj_per_k": tv.warmup.capacity_j_per_k / 1e3,
            "warmup_kw": tv.warmup.power_w / 1e3,
        },
    ]
    n_test = 12 if quick else 400
    t0 = time.perf_counter()
    s = validate(model, seed=1, n_test=n_test).summary
    rows.append(
        {
            "name": f"{name}: held-out FASTSim cruises ({n_test}, seed 1) vs grey-box",
            "max_pct": 100 * s["max_rel_error"],
            "mean_pct": 100 * s["mean_rel_error"],
            "p99_pct": 100 * s["p99_rel_error"],
            "goal": "p99 <= 3%",
            "validate_s": time.perf_counter() - t0,
        }
    )
    mass = veh.kerb_mass_kg
    for cyc in CYCLES[:1] if quick else CYCLES:
        t, v = twice(*standard_cycle(cyc))
        for temp in TEMPERATURES[2:3] if quick else TEMPERATURES:
            drive = run_cycle(name, t, v, temp, 0.0, mass)
            for measured in (False, True):
                how = "FASTSim's HVAC power measured" if measured else "its HVAC law"
                rows.append(
                    {
                        "name": f"{name}: {cyc.upper()} x2 at {temp:g} C, cabin at set-point, {how}",
                        **trace_prediction(model, drive, temp, mass, measured),
                        "goal": "within 3%",
                    }
                )
            if temp == TEMPERATURES[0]:
                cold = run_cycle(name, t, v, temp, 0.0, mass, cabin_start_c=temp)
                for measured in (False, True):
                    how = "FASTSim's HVAC power measured" if measured else "its HVAC law + warm-up"
                    rows.append(
                        {
                            "name": f"{name}: {cyc.upper()} x2 at {temp:g} C, cold-soaked cabin, {how}",
                            **trace_prediction(model, cold, temp, mass, measured, cabin=True),
                            "goal": "within 3%",
                        }
                    )
                if cyc == "udds":
                    rows.append(warmup_learning_row(name, model, cold, temp, mass, 3))
    return rows


def warmup_learning_row(
    name: str, model, cold: dict, temperature_c: float, mass_kg: float, trips: int
) -> dict:
    """The cabin warm-up learnt online (issue 22): a vehicle file with half the fitted warm-up (energy and power),
    the cold-soaked cycle driven ``trips`` times in a row by the default ``imm``, each trip predicted before it
    starts (its error) and then learnt from."""
    import dataclasses

    from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.model.trace import TraceModel

    w = model.vehicle.warmup
    half = model.with_vehicle(
        model.vehicle.with_changes(
            warmup=dataclasses.replace(w, capacity_j_per_k=w.capacity_j_per_k / 2, power_w=w.power_w / 2)
        )
    )
    tel = run_telemetry(cold, temperature_c, mass_kg, cabin=True)
    segments = Segmenter(SegmenterConfig(), TraceModel.from_model(half)).push(tel)
    online = OnlineModel(half, estimator="imm")
    errors = []
    for _ in range(trips):
        pred = sum(online.predict(s)[0] for s in segments)
        errors.append(100 * (pred / sum(s.energy_j for s in segments) - 1.0))
        for s in segments:
            online.update(s)
    scale = online.estimators["main"].link_corrections["warmup_scale"]
    return {
        "name": f"{name}: UDDS x2 at {temperature_c:g} C, cold-soaked, file with half the warm-up, imm over {trips} trips",
        "trip_errors_pct": [round(e, 3) for e in errors],
        "first_trip_error_pct": errors[0],
        "last_trip_error_pct": errors[-1],
        "learnt_warmup_kj_per_k": w.capacity_j_per_k / 2 * scale / 1e3,
        "fitted_warmup_kj_per_k": w.capacity_j_per_k / 1e3,
        "goal": "from the 2nd trip within 3%",
    }


def run(quick: bool = False) -> dict:
    try:
        import fastsim  # noqa: F401
    except ImportError:
        return {
            "benchmark": "bench_fastsim_leaf",
            "skipped": True,
            "rows": [
                {
                    "name": "FASTSim Leaf benchmark skipped: fastsim not installed (pip install -e '.[fastsim]')"
                }
            ],
        }
    from gbe_filters.fit.training import TrainingConfig, fit_model
    from gbe_filters.fit.validation import validate

    rows: list[dict] = []
    for name in VEHICLES[:1] if quick else VEHICLES:
        rows += vehicle_rows(name, quick, fit_model, validate, TrainingConfig)
    return {"benchmark": "bench_fastsim_leaf", "rows": rows}


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks import script_main

    script_main(run, __doc__)
