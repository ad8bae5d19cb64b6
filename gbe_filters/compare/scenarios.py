"""The built-in comparison scenarios: a segment stream with a known, changing truth.

Several online estimators (:class:`~gbe_filters.filters.online.OnlineModel` s) run on
the same stream of unit-distance segments (:mod:`gbe_filters.compare.run`);
at fixed points of the stream the prediction of each is compared with the
truth on a fixed test grid.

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

"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, cast

import numpy as np

from gbe_filters.checks import count
from gbe_filters.errors import InputError, ModelFileError
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.inputs import SPEED_RANGE_MS, TABLE_IV_RANGES
from gbe_filters.model.physics import PAPER_VEHICLE, baseline_energy, hvac_power

SCENARIOS = ("fig6", "ageing", "mass-step", "hvac-drift")

EnvArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # speed, T, m, grade, wind

FIG6_ENV = (15.0, 1130.0, 0.0, 5.0)
"""T, m, grade, wind of the paper's Fig. 6 co-simulation."""

_DEFAULTS = {
    "fig6": {"n_segments": 20, "noise": 0.005, "target": 0.0025},
    "ageing": {"n_segments": 200_000, "noise": 0.005, "target": 0.01},
    "mass-step": {"n_segments": 20_000, "noise": 0.005, "target": 0.01},
    "hvac-drift": {"n_segments": 20_000, "noise": 0.005, "target": 0.01},
}
TRACKED = {  # sub-parameters whose change each scenario plots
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
        from gbe_filters.model.physics import physics_theta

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
    env: EnvArrays
    energy: np.ndarray
    grid: EnvArrays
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


def _random_env(rng: np.random.Generator, n: int, mass: tuple[float, float] | None = None) -> EnvArrays:
    t = rng.uniform(*TABLE_IV_RANGES["temperature_c"], n)
    m = rng.uniform(*(mass or TABLE_IV_RANGES["mass_kg"]), n)
    g = rng.uniform(*TABLE_IV_RANGES["grade_deg"], n)
    w = rng.uniform(*TABLE_IV_RANGES["wind_ms"], n)
    v = rng.uniform(*SPEED_RANGE_MS, n)
    return v, t, m, g, w


def _random_grid(model: GreyBoxModel, mass: tuple[float, float] | None = None) -> EnvArrays:
    grid = _random_env(np.random.default_rng(_GRID_SEED), 300, mass)
    keep = model.energy(*grid) >= _MIN_GRID_ENERGY_J
    return cast(EnvArrays, tuple(a[keep] for a in grid))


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
    n = count(dflt["n_segments"] if n_segments is None else n_segments, "n_segments")
    n_eval = count(n_eval, "n_eval")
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
        env = cast(EnvArrays, (v, *(np.full(n, x) for x in FIG6_ENV)))
        gv = np.linspace(*SPEED_RANGE_MS, 40)
        grid = cast(EnvArrays, (gv, *(np.full(gv.shape, x) for x in FIG6_ENV)))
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

        def delta(x: EnvArrays, a: Any) -> np.ndarray:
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

        def dmass(x: EnvArrays) -> np.ndarray:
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

        def dhvac(x: EnvArrays) -> np.ndarray:
            return hvac_power(x[1]) * model.unit_distance_m / x[0]

        grid_h = dhvac(grid)

        def truth_grid(k: int) -> np.ndarray:
            return e0 + 0.2 * (k / n) * grid_h

        true_seg = model.energy(*env) + 0.2 * (k_seg / n) * dhvac(env)
        desc = "HVAC power +20% linearly over the run, random Table IV environments"
    energy = true_seg + noise * np.abs(true_seg) * rng.standard_normal(n)
    n_ev = n if name == "fig6" else n_eval
    return Scenario(
        name,
        cast(EnvArrays, tuple(np.asarray(a, dtype=float) for a in env)),
        energy,
        grid,
        truth_grid,
        _eval_points(n, n_ev),
        noise,
        seed,
        float(dflt["target"]),
        change_at,
        ramp,
        desc,
    )
