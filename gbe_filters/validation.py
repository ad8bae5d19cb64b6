"""Validation of a trained grey-box model against the baseline (paper Section V.A-B).

Reports the relative error on a fresh Latin-hypercube test set over the
Table IV ranges and speeds 5-44 m/s, by region:

* ``exact`` region -- w >= -10 m/s and v + w >= 0, where the grey-box
  structure equals eq (5) up to cos(th) = 1;
* all points (both regimes): max, 99th percentile and mean.

Points whose |E| is below 5% of the test set's maximum are left out (the
paper's "singular cases", Section V.A) and counted.  Tables VI and VII are
reproduced with columns Grey-Box, Baseline, Simple.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .greybox import GreyBoxModel
from .physics import PAPER_VEHICLE, VehicleParams, baseline_energy, simple_energy
from .sampling import environment_sets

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
    return {"max": float(err.max()), "p99": float(np.quantile(err, 0.99)), "mean": float(err.mean()), "n": int(err.size)}


def paper_tables(model: GreyBoxModel, params: VehicleParams = PAPER_VEHICLE) -> tuple[list[dict], list[dict]]:
    """Tables VI and VII: 500 m at 13 m/s, m = 1000 kg, grade 0 (kJ)."""

    def row(t: float, w: float, paper: float) -> dict:
        gb = float(model.energy(13.0, t, 1000.0, 0.0, w)) / 1e3
        base = float(baseline_energy(13.0, t, 1000.0, 0.0, w, params)) / 1e3
        simple = float(simple_energy(13.0, 1000.0, 0.0, params)) / 1e3
        return {"greybox_kj": gb, "baseline_kj": base, "simple_kj": simple, "paper_baseline_kj": paper,
                "greybox_vs_baseline": gb / base - 1.0}  # fmt: skip

    vi = [{"temperature_c": t} | row(t, 0.0, p) for t, p in TABLE_VI]
    vii = [{"wind_ms": w} | row(15.0, w, p) for w, p in TABLE_VII]
    return vi, vii


def validate(
    model: GreyBoxModel, seed: int = 1, n_test: int = 5000, params: VehicleParams = PAPER_VEHICLE
) -> ValidationReport:
    """Compare ``model`` with the baseline on a fresh test set (its own seed)."""
    if n_test < 10:
        raise InputError(f"n_test must be >= 10 (got {n_test})")
    rng = np.random.default_rng(seed)
    env = environment_sets(n_test, rng)
    v = 5.0 + 39.0 * rng.permuted((np.arange(n_test) + rng.random(n_test)) / n_test)
    t, m, g, w = env["temperature_c"], env["mass_kg"], env["grade_deg"], env["wind_ms"]
    pred = model.energy(v, t, m, g, w)
    truth = baseline_energy(v, t, m, g, w, params, model.unit_distance_m, hvac="eq11")
    truth_t1 = baseline_energy(v, t, m, g, w, params, model.unit_distance_m, hvac="table1")
    err, keep = _errors(pred, truth)
    err1, keep1 = _errors(pred, truth_t1)
    exact = (w >= model.wind_switch_ms) & (v + w >= 0.0)
    all_s = _stats(err[keep])
    ex_s = _stats(err[keep & exact])
    tail_s = _stats(err[keep & ~exact])
    t1_s = _stats(err1[keep1])
    vi, vii = paper_tables(model, params)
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
        "table1_baseline": {"max_rel_error": t1_s["max"], "p99_rel_error": t1_s["p99"],
                            "mean_rel_error": t1_s["mean"], "n_excluded": int((~keep1).sum())},  # fmt: skip
        "table_vi": vi,
        "table_vii": vii,
        "s5": model.metadata.get("config", {}).get("s5"),
    }
    test = {"speed": v, "temperature_c": t, "mass_kg": m, "grade_deg": g, "wind_ms": w,
            "pred": pred, "truth": truth, "keep": keep, "exact": exact}  # fmt: skip
    return ValidationReport(summary, test)


def format_report(rep: ValidationReport) -> str:
    """Plain-text rendering of a validation report."""
    s = rep.summary
    pct = lambda x: f"{100 * x:.3f}%"  # noqa: E731
    lines = [
        f"test points: {s['n_test']} (seed {s['seed']}), left out as near-zero energy: {s['n_excluded']}",
        f"exact region (w >= -10, v + w >= 0, n={s['n_exact_region']}): max {pct(s['max_rel_error_exact_region'])}, "
        f"mean {pct(s['mean_rel_error_exact_region'])}",
        f"all points: max {pct(s['max_rel_error'])}, p99 {pct(s['p99_rel_error'])}, mean {pct(s['mean_rel_error'])}",
        f"vs Table-I baseline: max {pct(s['table1_baseline']['max_rel_error'])}, "
        f"p99 {pct(s['table1_baseline']['p99_rel_error'])}, mean {pct(s['table1_baseline']['mean_rel_error'])}",
        "",
        "Table VI (m=1000 kg, grade 0, w=0, 500 m at 13 m/s)",
        f"{'T (C)':>8} {'Grey-Box':>10} {'Baseline':>10} {'Simple':>10} {'paper Base':>11}",
    ]
    for r in s["table_vi"]:
        lines.append(f"{r['temperature_c']:8.1f} {r['greybox_kj']:8.1f}kJ {r['baseline_kj']:8.1f}kJ "
                     f"{r['simple_kj']:8.1f}kJ {r['paper_baseline_kj']:9.1f}kJ")  # fmt: skip
    lines += ["", "Table VII (T=15 C, m=1000 kg, grade 0, 500 m at 13 m/s)",
              f"{'w (m/s)':>8} {'Grey-Box':>10} {'Baseline':>10} {'Simple':>10} {'paper Base':>11}"]  # fmt: skip
    for r in s["table_vii"]:
        lines.append(f"{r['wind_ms']:8.1f} {r['greybox_kj']:8.1f}kJ {r['baseline_kj']:8.1f}kJ "
                     f"{r['simple_kj']:8.1f}kJ {r['paper_baseline_kj']:9.1f}kJ")  # fmt: skip
    return "\n".join(lines)
