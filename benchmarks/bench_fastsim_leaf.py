"""FASTSim Leaf 30 kWh as the plant: grey-box trained from FASTSim vs FASTSim (issue 12).

1. ``gbe fit --vehicle "fastsim:2016 Nissan Leaf 30 kWh thrml"`` equivalent:
   S1-S5 on FASTSim constant-speed cruises over the FASTSim plant's ranges
   (:data:`gbe_filters.fit.fastsim_plant.FASTSIM_RANGES`); the training time is
   reported.
2. Held-out constant-speed points (their own Latin hypercube, seed 1) within
   the ranges: max / p99 / mean relative error (goal p99 <= 3%).
3. UDDS and HWFET driven by FASTSim at -5, 10, 23 and 35 C (FASTSim's
   mass, flat): the trace becomes telemetry (time, speed, battery power,
   temperature, FASTSim's HVAC power), the online segmenter
   (:mod:`gbe_filters.drivers.segmenter`) cuts it into 500 m segments, and
   the grey-box -- without updating -- predicts each segment (goal <= 3% at
   23 C, <= 6% elsewhere) with the **trace-integrated** regressor
   (:mod:`gbe_filters.model.trace`: the model's power along the speed trace, the
   traction/regeneration split; over the complete segments, the trip energy
   compared is theirs) and its own HVAC law; for reference also with
   FASTSim's HVAC power as a known input, and with the paper's **mean-speed**
   steady state (the last, partial segment over its own distance; the whole
   trip).  At -5 and 10 C the two HVAC variants err in opposite directions:
   FASTSim's cabin loses more heat at speed (at -5 C its steady HVAC power is
   2.05 kW at 8 m/s, 2.65 kW at 15 m/s, 3.09 kW at 30 m/s), so part of the
   HVAC power grows with speed and the fit puts it into the road-load terms -- the law then
   misses it on the slow UDDS, and the measured power, taken out of the
   device terms only, counts it twice.

Skips cleanly (one row saying so) when FASTSim is not installed.

Usage: python benchmarks/bench_fastsim_leaf.py [--quick] [--json]
"""

from __future__ import annotations

import time
import warnings

import numpy as np

VEHICLE = "2016 Nissan Leaf 30 kWh thrml"
CYCLES = ("udds", "hwfet")
TEMPERATURES = (-5.0, 10.0, 23.0, 35.0)


def run_telemetry(run: dict, temperature_c: float, mass_kg: float):
    """A FASTSim run as telemetry: its speed, battery and HVAC power; flat, still air, one temperature and mass."""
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
        run["hvac_w"],
    )


def trip_prediction(model, run: dict, temperature_c: float, mass_kg: float) -> dict:
    """Segment a FASTSim run with the online segmenter and predict its trip energy with the grey-box."""
    from gbe_filters.drivers.segmenter import Segmenter

    tel = run_telemetry(run, temperature_c, mass_kg)
    seg = Segmenter()
    segments = seg.push(tel)
    tot = seg.totals
    pred = 0.0
    out_of_range = 0
    warnings.simplefilter("ignore")  # ExtrapolationWarning: counted below instead
    for s in segments:
        args = (s.speed_ms, s.temperature_c, s.mass_kg, s.grade_deg, s.wind_ms)
        out_of_range += int(not bool(model.in_range(*args)))
        pred += float(model.energy(*args, distance=s.distance_m, allow_extrapolation=True))
    part = seg.partial()
    dur = tot["duration_s"] - sum(s.duration_s for s in segments)
    if part["distance_m"] > 1.0 and dur > 0:
        v = part["distance_m"] / dur
        pred += float(
            model.energy(
                v, temperature_c, mass_kg, 0.0, 0.0, distance=part["distance_m"], allow_extrapolation=True
            )
        )
    measured = tot["energy_out_j"]
    return {
        "measured_kwh": measured / 3.6e6,
        "predicted_kwh": pred / 3.6e6,
        "rel_error": pred / measured - 1.0,
        "segments": len(segments) + (part["distance_m"] > 1.0),
        "segments_out_of_range": out_of_range,
        "distance_km": tot["distance_m"] / 1e3,
    }


def trace_prediction(model, run: dict, temperature_c: float, mass_kg: float) -> dict:
    """The trip over its complete segments, predicted with the trace-integrated regressor (no updating)."""
    from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.model.trace import TraceModel

    tel = run_telemetry(run, temperature_c, mass_kg)
    segments = Segmenter(SegmenterConfig(), TraceModel.from_model(model)).push(tel)
    frozen = OnlineModel(model, estimator="none")
    pred = sum(frozen.predict(s)[0] for s in segments)
    measured = sum(s.energy_j for s in segments)
    return {
        "measured_kwh": measured / 3.6e6,
        "predicted_kwh": pred / 3.6e6,
        "rel_error": pred / measured - 1.0,
        "segments": len(segments),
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
    from gbe_filters.fit.fastsim_plant import fastsim_vehicle, run_cycle, standard_cycle
    from gbe_filters.fit.training import TrainingConfig, fit_model
    from gbe_filters.fit.validation import validate

    veh = fastsim_vehicle(VEHICLE)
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
    rows: list[dict] = [
        {
            "name": f"gbe fit --vehicle fastsim:{VEHICLE} ({cfg.n_sets} sets x {cfg.n_points} cruises)",
            "fit_s": fit_s,
            "cruises": cfg.n_sets * cfg.n_points,
        }
    ]
    n_test = 12 if quick else 400
    t0 = time.perf_counter()
    s = validate(model, seed=1, n_test=n_test).summary
    rows.append(
        {
            "name": f"held-out FASTSim cruises ({n_test}, seed 1) vs grey-box",
            "max_pct": 100 * s["max_rel_error"],
            "mean_pct": 100 * s["mean_rel_error"],
            "p99_pct": 100 * s["p99_rel_error"],
            "goal": "p99 <= 3%",
            "validate_s": time.perf_counter() - t0,
        }
    )
    mass = veh.kerb_mass_kg
    for cyc in CYCLES[:1] if quick else CYCLES:
        t, v = standard_cycle(cyc)
        for temp in TEMPERATURES[2:3] if quick else TEMPERATURES:
            drive = run_cycle(VEHICLE, t, v, temp, 0.0, mass)
            goal = "<= 3%" if temp == 23.0 else "<= 6%"
            r = trace_prediction(model, {**drive, "hvac_w": np.full(drive["t"].size, np.nan)}, temp, mass)
            rows.append(
                {
                    "name": f"{cyc.upper()} at {temp:g} C: trip energy (complete segments), grey-box "
                    "(trace-integrated, its HVAC law) vs FASTSim",
                    **r,
                    "error_pct": 100 * r["rel_error"],
                    "goal": goal,
                }
            )
            r = trace_prediction(model, drive, temp, mass)
            rows.append(
                {
                    "name": f"{cyc.upper()} at {temp:g} C: trip energy (complete segments), grey-box "
                    "(trace-integrated, FASTSim's HVAC power as known) vs FASTSim",
                    **r,
                    "error_pct": 100 * r["rel_error"],
                }
            )
            r = trip_prediction(model, drive, temp, mass)
            rows.append(
                {
                    "name": f"{cyc.upper()} at {temp:g} C: trip energy, grey-box (mean-speed segments) vs FASTSim",
                    **r,
                    "error_pct": 100 * r["rel_error"],
                }
            )
    return {"benchmark": "bench_fastsim_leaf", "rows": rows}


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks import script_main

    script_main(run, __doc__)
