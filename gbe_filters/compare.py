"""Estimator comparisons on built-in scenarios: ``compare_estimators``.

Several online estimators (:class:`~gbe_filters.online.OnlineModel` s) run on
the same stream of unit-distance segments; at fixed points of the stream the
prediction of each is compared with the truth on a fixed test grid.

Truth
-----
Each scenario's true vehicle is the offline model plus the change the scenario
describes, the change computed with the physics baseline (eq 5)::

    E_true,k(x) = E_model(x) + [E_phys,changed,k(x) - E_phys,nominal(x)]

so the offline model is exact at segment 0 (fig6: 1% off from the start) and
the errors measure how well each estimator *tracks the change*, not the
offline fit error.  Measured segment energies are ``E_true,k * (1 + noise * N(0,1))``.

Scenarios
---------
``fig6``
    Paper Fig. 6: T = 15 C, m = 1130 kg, grade 0, w = 5 m/s, speeds uniform in
    5-44 m/s; the true energy is 1% above the offline model; noise 0.5%.
    Test grid: 40 speeds 5-44 m/s at that environment.  20 segments by default;
    target error 0.25%.
``ageing``
    Rolling resistance (c1 and c2 of eq 2) ramps up 10% over 100,000 km
    (200,000 segments of 500 m); each segment in a random environment from the
    Table IV ranges.
``mass-step``
    +150 kg (passengers the system is not told about: segments keep reporting
    the configured mass, uniform in 1000-1050 kg) from segment ``n/4`` on;
    random environments; 20,000 segments.
``hvac-drift``
    HVAC power (eq 11) ramps up to +20% over the run; random environments;
    20,000 segments.

Random-environment scenarios use a fixed test grid of 300 random points of
Table IV (the same for every seed), keeping only points whose model energy
is at least 50 kJ per 500 m: relative errors of near-zero or negative
(downhill, regenerating) energies are meaningless, and the paper does not
evaluate close-to-zero energies either.

Metrics per estimator: the mean relative error on the grid over the stream,
``final_rel_error`` (after the last segment), ``segments_to_1pct`` (segments
after which the error stays <= 1%; None if it is above 1% at the end), the
same for the scenario's target, and ``update_us`` (mean cost of one segment's
update, including the noise model).  Ramp scenarios also report the lag: the
final error divided by the frozen model's error growth per segment.
Estimators run once per regime: the forgetting or random walk applies per
update of *that* regime, so the tail regime (w < -10 m/s, a quarter of the
random segments) remembers four times as many stream segments.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError, ModelFileError
from .greybox import PARAM_NAMES, GreyBoxModel
from .inputs import SPEED_RANGE_MS, TABLE_IV_RANGES
from .online import ESTIMATORS, OnlineModel
from .physics import PAPER_VEHICLE, baseline_energy, hvac_power

SCENARIOS = ("fig6", "ageing", "mass-step", "hvac-drift")
PAPER_ESTIMATOR = "paper"
"""Estimator name of the paper-faithful path (Kriging refit + RLS, :class:`OnlineModel` ``update_path="paper"``)."""

FIG6_ENV = (15.0, 1130.0, 0.0, 5.0)
"""T, m, grade, wind of the paper's Fig. 6 co-simulation."""

_DEFAULTS = {
    "fig6": {"n_segments": 20, "noise": 0.005, "target": 0.0025},
    "ageing": {"n_segments": 200_000, "noise": 0.005, "target": 0.01},
    "mass-step": {"n_segments": 20_000, "noise": 0.005, "target": 0.01},
    "hvac-drift": {"n_segments": 20_000, "noise": 0.005, "target": 0.01},
}
_TRACKED = {
    "fig6": ("b_m1_1", "b0_1", "b2_1"),
    "ageing": ("b0_1", "b2_1"),
    "mass-step": ("b0_1", "b0_3"),
    "hvac-drift": ("b_m1_1", "b_m1_2"),
}
_GRID_SEED = 20240617
_MIN_GRID_ENERGY_J = 50e3


def reference_model() -> GreyBoxModel:
    """The shipped default model, or -- if it is missing -- the exact physics-based one."""
    try:
        return GreyBoxModel.default()
    except ModelFileError:
        from .physics import physics_theta

        th = physics_theta()
        cov = np.diag((1e-3 * np.abs(th)) ** 2)
        return GreyBoxModel(
            {"main": th, "tail": th}, {"main": cov, "tail": cov}, metadata={"source": "physics"}
        )


@dataclass
class Scenario:
    """A segment stream with a (possibly changing) truth and a fixed test grid.

    ``env`` and ``grid`` are tuples of arrays (speed, T, m, grade, wind) of the
    segments (as reported to the estimators) and of the test points;
    ``energy`` are the measured unit-distance energies; ``truth_grid(k)`` gives
    the true energies on the grid after ``k`` segments.
    """

    name: str
    env: tuple[np.ndarray, ...]
    energy: np.ndarray
    grid: tuple[np.ndarray, ...]
    truth_grid: Callable[[int], np.ndarray]
    eval_at: np.ndarray
    noise: float
    seed: int
    target: float
    change_at: int | None = None
    ramp: bool = False
    description: str = ""

    @property
    def n_segments(self) -> int:
        return int(self.energy.shape[0])


def _random_env(
    rng: np.random.Generator, n: int, mass: tuple[float, float] | None = None
) -> tuple[np.ndarray, ...]:
    t = rng.uniform(*TABLE_IV_RANGES["temperature_c"], n)
    m = rng.uniform(*(mass or TABLE_IV_RANGES["mass_kg"]), n)
    g = rng.uniform(*TABLE_IV_RANGES["grade_deg"], n)
    w = rng.uniform(*TABLE_IV_RANGES["wind_ms"], n)
    v = rng.uniform(*SPEED_RANGE_MS, n)
    return v, t, m, g, w


def _random_grid(model: GreyBoxModel, mass: tuple[float, float] | None = None) -> tuple[np.ndarray, ...]:
    grid = _random_env(np.random.default_rng(_GRID_SEED), 300, mass)
    keep = model.energy(*grid) >= _MIN_GRID_ENERGY_J
    return tuple(a[keep] for a in grid)


def _eval_points(n: int, n_eval: int) -> np.ndarray:
    return np.unique(np.linspace(0, n, min(n, n_eval) + 1).round().astype(int))


def make_scenario(
    name: str,
    model: GreyBoxModel,
    n_segments: int | None = None,
    seed: int = 0,
    noise: float | None = None,
    n_eval: int = 200,
    step_at: int | None = None,
) -> Scenario:
    """Build one of :data:`SCENARIOS` (see the module docstring)."""
    if name not in SCENARIOS:
        raise InputError(f"unknown scenario {name!r} (use one of {', '.join(SCENARIOS)})")
    dflt = _DEFAULTS[name]
    n = int(dflt["n_segments"] if n_segments is None else n_segments)
    if n < 1:
        raise InputError(f"n_segments must be >= 1, got {n}")
    noise = float(dflt["noise"] if noise is None else noise)
    if not (noise >= 0.0 and math.isfinite(noise)):
        raise InputError(f"noise must be >= 0, got {noise}")
    rng = np.random.default_rng(seed)
    par = PAPER_VEHICLE
    k_seg = np.arange(n)  # segment i is driven after i segments were seen
    change_at = None
    ramp = False
    if name == "fig6":
        t, m, g, w = FIG6_ENV
        v = rng.uniform(*SPEED_RANGE_MS, n)
        env = (v, *(np.full(n, x) for x in FIG6_ENV))
        gv = np.linspace(*SPEED_RANGE_MS, 40)
        grid = (gv, *(np.full(gv.shape, x) for x in FIG6_ENV))
        e0 = model.energy(*grid)

        def truth_grid(k: int) -> np.ndarray:
            return 1.01 * e0

        true_seg = 1.01 * model.energy(*env)
        desc = "Fig. 6: true energy 1% above the offline model at T=15 C, m=1130 kg, grade 0, w=5 m/s"
    elif name == "ageing":
        env = _random_env(rng, n)
        grid = _random_grid(model)
        ramp = True
        e0 = model.energy(*grid)
        no_roll = replace(par, c1=0.0, c2=0.0)

        def delta(x: tuple[np.ndarray, ...], a: Any) -> np.ndarray:
            # Rolling resistance is linear in (c1, c2): E(a c) - E(c) = (a - 1) [E(c) - E(0)].
            return (a - 1.0) * (baseline_energy(*x, params=par) - baseline_energy(*x, params=no_roll))

        grid_roll = delta(grid, 2.0)

        def truth_grid(k: int) -> np.ndarray:
            return e0 + 0.1 * (k / n) * grid_roll

        true_seg = model.energy(*env) + delta(env, 1.0 + 0.1 * k_seg / n)
        desc = "rolling resistance (c1, c2) +10% linearly over the run, random Table IV environments"
    elif name == "mass-step":
        mass_rep = (1000.0, 1050.0)
        env = _random_env(rng, n, mass_rep)
        grid = _random_grid(model, mass_rep)
        change_at = n // 4 if step_at is None else int(step_at)
        extra = 150.0
        e0 = model.energy(*grid)

        def dmass(x: tuple[np.ndarray, ...]) -> np.ndarray:
            v, t, m, g, w = x
            return baseline_energy(v, t, m + extra, g, w, params=par) - baseline_energy(
                v, t, m, g, w, params=par
            )

        grid_d = dmass(grid)

        def truth_grid(k: int) -> np.ndarray:
            return e0 + (grid_d if k >= change_at else 0.0)

        true_seg = model.energy(*env) + np.where(k_seg >= change_at, dmass(env), 0.0)
        desc = f"+150 kg unknown to the model from segment {change_at}, random Table IV environments"
    else:  # hvac-drift
        env = _random_env(rng, n)
        grid = _random_grid(model)
        ramp = True
        e0 = model.energy(*grid)

        def dhvac(x: tuple[np.ndarray, ...]) -> np.ndarray:
            return hvac_power(x[1]) * model.unit_distance_m / x[0]

        grid_h = dhvac(grid)

        def truth_grid(k: int) -> np.ndarray:
            return e0 + 0.2 * (k / n) * grid_h

        true_seg = model.energy(*env) + 0.2 * (k_seg / n) * dhvac(env)
        desc = "HVAC power +20% linearly over the run, random Table IV environments"
    energy = true_seg + noise * np.abs(true_seg) * rng.standard_normal(n)
    n_ev = n if name == "fig6" else n_eval
    return Scenario(
        name, tuple(np.asarray(a, dtype=float) for a in env), energy, grid, truth_grid, _eval_points(n, n_ev),
        noise, seed, float(dflt["target"]), change_at, ramp, desc,
    )  # fmt: skip


@dataclass
class EstimatorRun:
    """Metrics of one estimator on one scenario (see :class:`ComparisonResult`)."""

    name: str
    errors: np.ndarray
    max_errors: np.ndarray
    tracked: dict[str, np.ndarray]
    update_us: float
    stats: dict[str, Any]
    eval_at: np.ndarray
    target: float
    n_segments: int

    def _stays_below(self, level: float) -> int | None:
        above = np.flatnonzero(self.errors > level)
        if above.size == 0:
            return int(self.eval_at[0])
        last = int(above[-1])
        return None if last == len(self.errors) - 1 else int(self.eval_at[last + 1])

    @property
    def final_rel_error(self) -> float:
        """Mean relative error on the test grid after the last segment."""
        return float(self.errors[-1])

    @property
    def segments_to_1pct(self) -> int | None:
        """Segments until the error stays <= 1% (None: not at the end)."""
        return self._stays_below(0.01)

    @property
    def segments_to_target(self) -> int | None:
        """Segments until the error stays <= the scenario's target."""
        return self._stays_below(self.target)

    def metrics(self) -> dict[str, Any]:
        return {
            "final_rel_error": self.final_rel_error,
            "final_max_rel_error": float(self.max_errors[-1]),
            "mean_rel_error": float(self.errors[1:].mean())
            if len(self.errors) > 1
            else float(self.errors[0]),
            "segments_to_1pct": self.segments_to_1pct,
            "segments_to_target": self.segments_to_target,
            "update_us": self.update_us,
            "n_updated": self.stats["n_updated"],
            "n_skipped": self.stats["n_skipped"],
            "n_rejected": sum(e["n_rejected"] for e in self.stats["estimators"].values()),
            "n_saturated": sum(e["n_saturated"] for e in self.stats["estimators"].values()),
            "final_tracked_rel_change": {k: float(v[-1]) for k, v in self.tracked.items()},
        }


@dataclass
class ComparisonResult:
    """Per-estimator errors over the stream; ``.table()``, ``.to_dict()``, ``.plot(path)``."""

    scenario: str
    description: str
    n_segments: int
    seed: int
    noise: float
    target: float
    eval_at: np.ndarray
    frozen_errors: np.ndarray
    runs: dict[str, EstimatorRun] = field(default_factory=dict)
    ramp: bool = False

    def lag_segments(self, name: str) -> float | None:
        """Ramp scenarios: final error over the frozen model's error growth per segment."""
        if not self.ramp or self.frozen_errors[-1] <= 0:
            return None
        return float(self.runs[name].final_rel_error / (self.frozen_errors[-1] / self.n_segments))

    def to_dict(self, curves: bool = True) -> dict[str, Any]:
        """JSON-ready dict: ``estimators`` -> name -> metrics (and the error curves)."""
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "description": self.description,
            "n_segments": self.n_segments,
            "seed": self.seed,
            "noise": self.noise,
            "target_rel_error": self.target,
            "frozen_final_rel_error": float(self.frozen_errors[-1]),
            "estimators": {},
        }
        for name, run in self.runs.items():
            m = run.metrics()
            m["lag_segments"] = self.lag_segments(name)
            if curves:
                m["curve"] = {"segments": self.eval_at.tolist(), "mean_rel_error": run.errors.tolist()}
            out["estimators"][name] = m
        if curves:
            out["frozen_curve"] = self.frozen_errors.tolist()
        return out

    def table(self) -> str:
        """Plain-text table of the metrics."""

        def pct(x: float) -> str:
            return f"{100 * x:.3f}%"

        def seg(x: int | None) -> str:
            return "never" if x is None else str(x)

        lines = [
            f"scenario {self.scenario}: {self.description}",
            f"{self.n_segments} segments, noise {pct(self.noise)}, seed {self.seed}; "
            f"offline model without updating ends at {pct(self.frozen_errors[-1])}",
            "",
            f"{'estimator':<10} {'final err':>10} {'max err':>9} {'mean err':>9} {'to 1%':>7} "
            f"{'to ' + pct(self.target):>9} {'us/upd':>7} {'sat':>6} {'rej':>4}",
        ]
        for name, run in self.runs.items():
            m = run.metrics()
            lines.append(
                f"{name:<10} {pct(m['final_rel_error']):>10} {pct(m['final_max_rel_error']):>9} "
                f"{pct(m['mean_rel_error']):>9} {seg(m['segments_to_1pct']):>7} {seg(m['segments_to_target']):>9} "
                f"{m['update_us']:>7.1f} {m['n_saturated']:>6} {m['n_rejected']:>4}"
            )
        if self.ramp:
            lags = ", ".join(f"{k} {self.lag_segments(k):.0f}" for k in self.runs)
            lines.append(f"lag behind the ramp (segments): {lags}")
        return "\n".join(lines)

    def plot(self, path: str | Path) -> Path:
        """PNG: error over segments (and the frozen model), tracked sub-parameters."""
        from .plots import _plt

        plt = _plt()
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
        ax1.plot(self.eval_at, 100 * self.frozen_errors, "k--", lw=1, label="offline model (no update)")
        for name, run in self.runs.items():
            ax1.plot(self.eval_at, 100 * run.errors, label=name)
        ax1.axhline(100 * self.target, color="grey", lw=0.5)
        ax1.set_xlabel("segments")
        ax1.set_ylabel("mean relative error on test grid (%)")
        ax1.set_title(f"{self.scenario}: prediction error")
        ax1.legend(fontsize=8)
        styles = ["-", "--", ":", "-."]
        for ci, (name, run) in enumerate(self.runs.items()):
            for si, (pname, vals) in enumerate(run.tracked.items()):
                ax2.plot(self.eval_at, 100 * vals, styles[si % 4], color=f"C{ci}", label=f"{name} {pname}")
        ax2.set_xlabel("segments")
        ax2.set_ylabel("change of sub-parameter vs prior (%)")
        ax2.set_title("tracked sub-parameters (main regime)")
        ax2.legend(fontsize=7)
        fig.tight_layout()
        path = Path(path)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


EstimatorSpec = str | OnlineModel | Callable[[GreyBoxModel], OnlineModel]


def _build(spec: EstimatorSpec, model: GreyBoxModel, online_kwargs: dict[str, Any]) -> OnlineModel:
    if isinstance(spec, OnlineModel):
        return spec
    if callable(spec):
        return spec(model)
    if spec == PAPER_ESTIMATOR:
        return OnlineModel(model, estimator="rls", update_path="paper", **online_kwargs)
    if spec in ESTIMATORS:
        return OnlineModel(model, estimator=spec, **online_kwargs)
    raise InputError(f"unknown estimator {spec!r} (use {', '.join((*ESTIMATORS, PAPER_ESTIMATOR))})")


def _grid_errors(pred: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    rel = np.abs(pred - truth) / np.abs(truth)
    return float(rel.mean()), float(rel.max())


def compare_estimators(
    estimators: Sequence[EstimatorSpec] | Mapping[str, EstimatorSpec] = ESTIMATORS,
    scenario: str | Scenario = "fig6",
    model: GreyBoxModel | None = None,
    n_segments: int | None = None,
    seed: int = 0,
    noise: float | None = None,
    n_eval: int = 200,
    **online_kwargs: Any,
) -> ComparisonResult:
    """Run several estimators on the same segment stream and compare them.

    Parameters
    ----------
    estimators : sequence or mapping
        Names (``"rls"``, ``"kf"``, ``"kf-rw"``, ``"paper"``), ready
        :class:`OnlineModel` s, or callables ``model -> OnlineModel``; a mapping
        gives them display names.
    scenario : str or Scenario
        One of :data:`SCENARIOS` or a prepared :class:`Scenario`.
    model : GreyBoxModel, optional
        Offline model (default :func:`reference_model`).
    n_segments, seed, noise :
        Scenario size, random seed and segment noise (relative, 1 sigma).
    n_eval : int
        Number of evaluation points along the stream.
    **online_kwargs :
        Passed to :class:`OnlineModel` for estimators given by name
        (``forgetting``, ``saturation``, ``prior_rel_std``, ``noise_rel`` ...).

    Returns
    -------
    ComparisonResult
    """
    model = reference_model() if model is None else model
    sc = (
        scenario
        if isinstance(scenario, Scenario)
        else make_scenario(scenario, model, n_segments, seed, noise, n_eval)
    )
    items = list(estimators.items()) if isinstance(estimators, Mapping) else [
        (s if isinstance(s, str) else f"est{i}", s) for i, s in enumerate(estimators)
    ]  # fmt: skip
    if not items:
        raise InputError("no estimators to compare")
    v, t, m, g, w = sc.env
    phi = model.phi(v, t, m, g, w)
    regimes = np.where(w < model.wind_switch_ms, "tail", "main")
    gphi = model.phi(*sc.grid)
    gtail = sc.grid[4] < model.wind_switch_ms
    truths = {int(k): sc.truth_grid(int(k)) for k in sc.eval_at}
    frozen = np.array([_grid_errors(model.energy(*sc.grid), truths[int(k)])[0] for k in sc.eval_at])
    result = ComparisonResult(
        sc.name, sc.description, sc.n_segments, sc.seed, sc.noise, sc.target, sc.eval_at, frozen, ramp=sc.ramp
    )
    tracked_idx = {p: PARAM_NAMES.index(p) for p in _TRACKED.get(sc.name, ("b0_1",))}
    for name, spec in items:
        om = _build(spec, model, online_kwargs)
        if (om.model.wind_switch_ms, om.model.tail_basis) != (model.wind_switch_ms, model.tail_basis):
            raise InputError(f"estimator {name!r} wraps a model with another wind switch or tail basis than "
                             f"the comparison's model; pass that model as model=")  # fmt: skip
        result.runs[name] = _run_one(name, om, sc, phi, regimes, gphi, gtail, truths, tracked_idx)
    return result


def _run_one(
    name: str,
    om: OnlineModel,
    sc: Scenario,
    phi: np.ndarray,
    regimes: np.ndarray,
    gphi: np.ndarray,
    gtail: np.ndarray,
    truths: dict[int, np.ndarray],
    tracked_idx: dict[str, int],
) -> EstimatorRun:
    errs, maxs = [], []
    th0 = om.estimators["main"].theta
    tracked: dict[str, list[float]] = {p: [] for p in tracked_idx}
    paper = om.config["update_path"] == "paper"
    v, t, m, g, w = sc.env
    y = sc.energy
    elapsed = 0.0
    done = 0
    perf = time.perf_counter

    def evaluate(k: int) -> None:
        th_m, th_t = om.estimators["main"].theta, om.estimators["tail"].theta
        pred = np.where(gtail, gphi @ th_t, gphi @ th_m)
        e, mx = _grid_errors(pred, truths[k])
        errs.append(e)
        maxs.append(mx)
        for p, i in tracked_idx.items():
            tracked[p].append(th_m[i] / th0[i] - 1.0 if th0[i] != 0 else th_m[i] - th0[i])

    for k in sc.eval_at:
        k = int(k)
        t0 = perf()
        if paper:
            for i in range(done, k):
                om.update_values(v[i], t[i], m[i], g[i], w[i], y[i])
            if k == sc.n_segments:
                om.flush()
        else:
            ests = om.estimators
            acc = 0
            for i in range(done, k):
                est = ests[regimes[i]]
                ph = phi[i]
                acc += est.update(ph, y[i], om.noise_var(est.predict_mean(ph))).accepted
            om.n_segments += k - done
            om.n_updated += acc
        elapsed += perf() - t0
        done = k
        evaluate(k)
    stats = om.stats()
    return EstimatorRun(
        name, np.array(errs), np.array(maxs), {p: np.array(a) for p, a in tracked.items()},
        1e6 * elapsed / max(sc.n_segments, 1), stats, sc.eval_at, sc.target, sc.n_segments,
    )  # fmt: skip
