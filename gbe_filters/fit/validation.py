"""Validation of a trained grey-box model against its own plant (paper Section V.A-B).

Reports the relative error on a fresh Latin-hypercube test set over the
model's ranges (:attr:`GreyBoxModel.ranges`: Table IV and 5-44 m/s for the
paper vehicle), against the plant the model was trained on -- the
battery-side baseline of the model's vehicle (:mod:`gbe_filters.model.battery`,
eq 5 itself for the paper vehicle) or FASTSim -- by region:

* ``exact`` region -- w >= -10 m/s and v + w >= 0 and, for a vehicle with a
  drivetrain, wheel force >= 0 (traction): where the grey-box structure
  equals the baseline up to cos(th) = 1 (and the quintic fit of a
  parametrised HVAC law);
* ``regen`` region -- points (either regime) where the wheel force is
  negative (the drivetrain's traction/regeneration split: no polynomial of
  eq (12) has the kink, see :mod:`gbe_filters.model.battery`); ``other`` is the
  rest in traction (tail regime, v + w < 0);
* all points (both regimes): max, 99th percentile and mean.

Points whose ``|E|`` is below 5% of the test set's maximum are left out (the
paper's "singular cases", Section V.A) and counted.  Tables VI and VII are
reproduced with columns Grey-Box, Baseline, Simple.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gbe_filters.errors import InputError
from gbe_filters.fit.sampling import environment_sets
from gbe_filters.model.battery import battery_energy, traction_region
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.inputs import ExtrapolationWarning
from gbe_filters.model.physics import SIMPLE_ROLLING_COEFF, simple_energy
from gbe_filters.model.vehicle import PAPER, Vehicle

if TYPE_CHECKING:  # pragma: no cover
    from gbe_filters.model.hvac import HvacLawName

SINGULAR_FRACTION = 0.05
TABLE_VI = [(15.0, 131.2), (-5.0, 177.7)]
TABLE_VII = [(-12.0, 122.0), (5.0, 141.9)]


@dataclass
class ValidationReport:
    """Figures of :func:`validate` (relative errors are fractions: 0.01 = 1%)."""

    summary: dict
    test: dict[str, np.ndarray]

    def to_dict(self) -> dict:
        return self.summary


def _errors(pred: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    keep = np.abs(truth) >= SINGULAR_FRACTION * np.max(np.abs(truth))
    return np.abs(pred / truth - 1.0), keep


def _stats(err: np.ndarray) -> dict:
    if err.size == 0:
        return {"max": float("nan"), "p99": float("nan"), "mean": float("nan"), "n": 0}
    return {
        "max": float(err.max()),
        "p99": float(np.quantile(err, 0.99)),
        "mean": float(err.mean()),
        "n": int(err.size),
    }


def table_mass(vehicle: Vehicle) -> float:
    """Mass of the Table VI/VII cells: the paper's 1000 kg, or the vehicle's lightest mass if 1000 kg is outside."""
    lo, hi = vehicle.mass_range_kg
    return 1000.0 if lo <= 1000.0 <= hi else lo


def paper_tables(model: GreyBoxModel, vehicle: Vehicle | None = None) -> tuple[list[dict], list[dict]]:
    """Tables VI and VII: 500 m at 13 m/s, grade 0, m = :func:`table_mass` (kJ).

    The Baseline column is the model's vehicle's battery-side baseline (eq 5
    for the paper vehicle); the paper's printed Baseline is given for the
    paper vehicle only.  The simple model (eq 21) uses the paper's fitted
    f_r for the paper vehicle and the vehicle's c1 otherwise.
    """
    veh = model.vehicle if vehicle is None else vehicle
    is_paper = veh == PAPER
    mass = table_mass(veh)
    f_r = SIMPLE_ROLLING_COEFF if is_paper else veh.c1

    def row(t: float, w: float, paper: float) -> dict:
        with (
            warnings.catch_warnings()
        ):  # a cell outside a vehicle's ranges (e.g. w = -12) is shown all the same
            warnings.simplefilter("ignore", ExtrapolationWarning)
            gb = float(model.energy(13.0, t, mass, 0.0, w, allow_extrapolation=True)) / 1e3
        base = float(battery_energy(13.0, t, mass, 0.0, w, veh)) / 1e3
        simple = float(simple_energy(13.0, mass, 0.0, veh.params, f_r)) / 1e3
        return {
            "greybox_kj": gb,
            "baseline_kj": base,
            "simple_kj": simple,
            "paper_baseline_kj": paper if is_paper else None,
            "greybox_vs_baseline": gb / base - 1.0,
            "mass_kg": mass,
        }

    vi = [{"temperature_c": t} | row(t, 0.0, p) for t, p in TABLE_VI]
    vii = [{"wind_ms": w} | row(15.0, w, p) for w, p in TABLE_VII]
    return vi, vii


def test_points(ranges: dict[str, tuple[float, float]], n_test: int, seed: int) -> dict[str, np.ndarray]:
    """The validation test set: environments and speeds by Latin hypercube over ``ranges`` (fixed seed)."""
    rng = np.random.default_rng(seed)
    env = environment_sets(n_test, rng, ranges=ranges)
    lo, hi = ranges["speed_ms"]
    v = lo + (hi - lo) * rng.permuted((np.arange(n_test) + rng.random(n_test)) / n_test)
    return {"speed": v, **env}


def plant_truth(
    model: GreyBoxModel, pts: dict[str, np.ndarray], hvac: HvacLawName | None = None
) -> np.ndarray:
    """Energy per unit distance of the model's own plant at the test points (J)."""
    args = (pts["speed"], pts["temperature_c"], pts["mass_kg"], pts["grade_deg"], pts["wind_ms"])
    if model.plant == "fastsim":
        from gbe_filters.fit.fastsim_plant import cruise_energy

        return cruise_energy(model.vehicle, *args, distance=model.unit_distance_m)
    veh = model.vehicle
    if hvac is not None:
        from gbe_filters.model.hvac import HvacLaw

        veh = veh.with_changes(hvac=HvacLaw(hvac))
    return battery_energy(*args, veh, model.unit_distance_m)


def validate(model: GreyBoxModel, seed: int = 1, n_test: int = 5000) -> ValidationReport:
    """Compare ``model`` with its own plant on a fresh test set over its own ranges (its own seed)."""
    if n_test < 10:
        raise InputError(f"n_test must be >= 10 (got {n_test})")
    pts = test_points(model.ranges, n_test, seed)
    v, t, m, g, w = (pts[k] for k in ("speed", "temperature_c", "mass_kg", "grade_deg", "wind_ms"))
    pred = model.energy(v, t, m, g, w)
    truth = plant_truth(model, pts)
    err, keep = _errors(pred, truth)
    main = (w >= model.wind_switch_ms) & (v + w >= 0.0)
    veh = model.vehicle
    traction = np.ones_like(main) if veh.lossless else traction_region(v, t, m, g, w, veh)
    exact = main & traction
    regen = ~traction
    all_s = _stats(err[keep])
    ex_s = _stats(err[keep & exact])
    tail_s = _stats(err[keep & ~main & traction])
    rg_s = _stats(err[keep & regen])
    dr_s = _stats(err[keep & ~regen])
    t1 = None
    if model.plant == "physics" and veh.hvac.law == "eq11":
        err1, keep1 = _errors(pred, plant_truth(model, pts, hvac="table1"))
        t1_s = _stats(err1[keep1])
        t1 = {
            "max_rel_error": t1_s["max"],
            "p99_rel_error": t1_s["p99"],
            "mean_rel_error": t1_s["mean"],
            "n_excluded": int((~keep1).sum()),
        }
    vi, vii = paper_tables(model)
    summary = {
        "n_test": int(n_test),
        "n_excluded": int((~keep).sum()),
        "seed": int(seed),
        "max_rel_error": all_s["max"],
        "p99_rel_error": all_s["p99"],
        "mean_rel_error": all_s["mean"],
        "max_rel_error_exact_region": ex_s["max"],
        "mean_rel_error_exact_region": ex_s["mean"],
        "n_exact_region": ex_s["n"],
        "max_rel_error_other": tail_s["max"],
        "p99_rel_error_other": tail_s["p99"],
        "max_rel_error_regen": rg_s["max"],
        "p99_rel_error_regen": rg_s["p99"],
        "mean_rel_error_regen": rg_s["mean"],
        "n_regen_region": rg_s["n"],
        "p99_rel_error_no_regen": dr_s["p99"],
        "mean_rel_error_no_regen": dr_s["mean"],
        "table1_baseline": t1,
        "table_vi": vi,
        "table_vii": vii,
        "s5": model.metadata.get("config", {}).get("s5"),
        "vehicle": veh.name,
        "plant": model.plant,
        "ranges": {k: list(r) for k, r in model.ranges.items()},
    }
    test = {**pts, "pred": pred, "truth": truth, "keep": keep, "exact": exact, "regen": regen}
    return ValidationReport(summary, test)


def format_report(rep: ValidationReport) -> str:
    """Plain-text rendering of a validation report."""
    s = rep.summary
    pct = lambda x: f"{100 * x:.3f}%"  # noqa: E731
    kj = lambda x: f"{'':>11}" if x is None else f"{x:9.1f}kJ"  # noqa: E731
    exact_def = "w >= -10, v + w >= 0" + ("" if s["n_regen_region"] == 0 else ", traction")
    lines = [
        f"vehicle {s['vehicle']}, plant {s['plant']}",
        f"test points: {s['n_test']} (seed {s['seed']}), left out as near-zero energy: {s['n_excluded']}",
        f"exact region ({exact_def}, n={s['n_exact_region']}): max {pct(s['max_rel_error_exact_region'])}, "
        f"mean {pct(s['mean_rel_error_exact_region'])}",
    ]
    if s["n_regen_region"]:
        lines.append(
            f"regeneration region (wheel force < 0, n={s['n_regen_region']}): max "
            f"{pct(s['max_rel_error_regen'])}, p99 {pct(s['p99_rel_error_regen'])}, "
            f"mean {pct(s['mean_rel_error_regen'])}"
        )
    lines.append(
        f"all points: max {pct(s['max_rel_error'])}, p99 {pct(s['p99_rel_error'])}, mean {pct(s['mean_rel_error'])}"
    )
    if s["n_regen_region"]:
        lines.append(
            f"all points but the regeneration region: p99 {pct(s['p99_rel_error_no_regen'])}, "
            f"mean {pct(s['mean_rel_error_no_regen'])}"
        )
    if s["table1_baseline"] is not None:
        t1 = s["table1_baseline"]
        lines.append(
            f"vs Table-I baseline: max {pct(t1['max_rel_error'])}, p99 {pct(t1['p99_rel_error'])}, "
            f"mean {pct(t1['mean_rel_error'])}"
        )
    mass = s["table_vi"][0]["mass_kg"]
    lines += [
        "",
        f"Table VI (m={mass:g} kg, grade 0, w=0, 500 m at 13 m/s)",
        f"{'T (C)':>8} {'Grey-Box':>10} {'Baseline':>10} {'Simple':>10} {'paper Base':>11}",
    ]
    for r in s["table_vi"]:
        lines.append(
            f"{r['temperature_c']:8.1f} {r['greybox_kj']:8.1f}kJ {r['baseline_kj']:8.1f}kJ "
            f"{r['simple_kj']:8.1f}kJ {kj(r['paper_baseline_kj'])}"
        )
    lines += [
        "",
        f"Table VII (T=15 C, m={mass:g} kg, grade 0, 500 m at 13 m/s)",
        f"{'w (m/s)':>8} {'Grey-Box':>10} {'Baseline':>10} {'Simple':>10} {'paper Base':>11}",
    ]
    for r in s["table_vii"]:
        lines.append(
            f"{r['wind_ms']:8.1f} {r['greybox_kj']:8.1f}kJ {r['baseline_kj']:8.1f}kJ "
            f"{r['simple_kj']:8.1f}kJ {kj(r['paper_baseline_kj'])}"
        )
    return "\n".join(lines)
