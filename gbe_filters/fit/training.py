"""Offline training of the grey-box model, paper Section IV and Fig. 3 (S1-S5).

S1  air-drag data sets: d * F_a(v, w) for winds in the tail range [-20, -10] m/s
    (at the battery: divided by the vehicle's traction efficiency)
S2  RLS (lambda = 1) fit of a cubic in v_r = v + w per set; b_31 = mean cubic
    coefficient over the sets (Section IV, "the mean value of fitted b_3")
S3  energy data sets: environments by Latin hypercube over the vehicle's
    training ranges (Table IV for the paper vehicle), speeds by Latin
    hypercube over its speed range (5-44 m/s), output of the plant -- the
    battery-side baseline (eq 1-5 with the drivetrain, :mod:`gbe_filters.model.battery`;
    eq 5 itself for the paper vehicle) or FASTSim
    (:mod:`gbe_filters.fit.fastsim_plant`) -- plus
    zero-mean Gaussian noise with standard deviation ``noise_rel`` times the
    set's maximum output (our reading of "variance equal to 1% of maximum
    output", which matches the paper's "peak about +-2%")
S4  stochastic Kriging per set (:mod:`gbe_filters.fit.kriging`) of
    y_n = y - b_31 (x + w)^3 (eq 17) -> beta_j and its covariance C_j
    With a drivetrain (traction/regeneration split, :mod:`gbe_filters.model.battery`)
    ``regen_sets="exclude"`` (default) trains on traction speeds only
    (:func:`traction_sets`): the fit is then exact in traction (flat
    roads, climbs, moderate descents) and extrapolates the traction law into
    regeneration, where it over-predicts the recovered energy by a factor
    about 1 / (eta_t eta_r).  ``"include"`` fits the least-squares compromise
    over both, which is wrong everywhere (on the bundled presets 5-8% mean
    error, 15-20% on the flat at 13 m/s); no polynomial of eq (12) has the kink.
S5  sub-parameters from the betas.  ``s5="weighted"`` (default) treats each
    set's beta vector as one vector measurement with covariance C_j -- a
    vector-measurement RLS with lambda = 1, i.e. generalised least squares::

        theta = (sum A_j^T C_j^-1 A_j)^-1 sum A_j^T C_j^-1 beta_j,
        Cov(theta) = (sum A_j^T C_j^-1 A_j)^-1

    where beta_j = A_j theta is eq (12) for set j.  ``s5="paper"`` is the
    paper's form as printed: one unweighted RLS per beta component, which
    ignores that 1/x, 1, x, x^2 are nearly collinear over 5-44 m/s and the
    four components of each beta_j therefore strongly correlated.

Wind regimes and hysteresis: the main regime (w >= -10) is trained on the sets
with w >= -10 and b_3 = 0; the tail regime on the sets with w < -10.  Inside
the hysteresis band [-12, -10] the tail model's training outputs are the mean
of the observed data and the main model's prediction at the same inputs
(Section IV, ``hysteresis="mean"``) -- or, with ``hysteresis="ramp"``, a
weight that rises linearly from 0 at -12 to 1 at -10 -- so the tail model
converges to the main one at the switch.  ``hysteresis="none"`` trains the
tail model on the observed data alone; use it with ``tail_basis="signed-square"``,
whose surrogate is exact on both sides of the switch, so blending in the
main model (which has no sign change of the drag) would only add error.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

import numpy as np

from gbe_filters.checks import number
from gbe_filters.errors import InputError
from gbe_filters.fit.kriging import fit_kriging_batch
from gbe_filters.fit.sampling import environment_sets, speed_sets
from gbe_filters.model.battery import battery_energy, traction_speed_floor
from gbe_filters.model.greybox import (
    N_PARAMS,
    REGIMES,
    TAIL_BASES,
    GreyBoxModel,
    beta_design,
    regressor,
    tail_term,
)
from gbe_filters.model.hvac import HvacLaw
from gbe_filters.model.physics import UNIT_DISTANCE_M, VehicleParams, air_density_ratio, drag_force
from gbe_filters.model.vehicle import PAPER, PLANTS, Vehicle

N_SUB = N_PARAMS - 1  # sub-parameters fitted in S5 (all but b_31)
MIN_REGIME_SETS = 8
"""Fewest environment sets a wind regime is fitted from (4 betas each, 20 sub-parameters)."""
TAIL_WIND = (-20.0, -10.0)


DEFAULT_SIZES: dict[str, tuple[int, int]] = {"physics": (400, 50), "fastsim": (120, 12)}
"""``gbe fit``'s default (environment sets, speeds per set) per plant: a FASTSim cruise takes ~35 ms, so
its default is 1,440 cruises (about a minute); the physics plant's are :class:`TrainingConfig`'s."""


@dataclass(frozen=True)
class TrainingConfig:
    """Settings of :func:`fit_model` (every field is recorded in the model file)."""

    n_sets: int = DEFAULT_SIZES["physics"][0]
    n_points: int = DEFAULT_SIZES["physics"][1]
    n_drag_sets: int = 20
    noise_rel: float = 0.01
    seed: int = 0
    s5: Literal["weighted", "paper"] = "weighted"
    hysteresis: Literal["auto", "mean", "ramp", "none"] = "auto"
    hysteresis_ms: tuple[float, float] = (-12.0, -10.0)
    wind_switch_ms: float = -10.0
    tail_basis: Literal["auto", "cubic", "signed-square"] = "auto"
    params: VehicleParams | None = None
    unit_distance_m: float = UNIT_DISTANCE_M
    vehicle: Vehicle = field(default_factory=lambda: PAPER)
    plant: Literal["physics", "fastsim"] = "physics"
    regen_sets: Literal["include", "exclude"] = "exclude"

    def __post_init__(self) -> None:
        if self.params is not None:  # the pre-vehicle API: road-load constants of a lossless paper-like car
            p = self.params
            same = ("c1", "c2", "c3", "cd", "rho", "air_density_law")  # the vehicle's field names too
            veh = self.vehicle.with_changes(
                area_m2=p.area, hvac=HvacLaw(p.hvac), **{k: getattr(p, k) for k in same}
            )
            object.__setattr__(self, "vehicle", veh)
        object.__setattr__(self, "params", self.vehicle.params)
        if (
            self.tail_basis == "auto"
        ):  # the paper's cubic for a lossless car; the exact drag law behind a drivetrain
            object.__setattr__(self, "tail_basis", "cubic" if self.vehicle.lossless else "signed-square")

    def validate(self) -> None:
        if self.n_sets < 8:
            raise InputError(f"n_sets must be >= 8 (got {self.n_sets})")
        if self.n_points < 6:
            raise InputError(f"n_points must be >= 6 (got {self.n_points})")
        if self.n_drag_sets < 1:
            raise InputError(f"n_drag_sets must be >= 1 (got {self.n_drag_sets})")
        if not (np.isfinite(self.noise_rel) and self.noise_rel >= 0):
            raise InputError(f"noise_rel must be >= 0 (got {self.noise_rel})")
        number(self.unit_distance_m, "unit_distance_m", lo=1.0, hi=1e5)  # as a model file's
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise InputError(f"seed must be an integer >= 0 (got {self.seed!r})")
        if self.s5 not in ("weighted", "paper"):
            raise InputError(f"s5 must be 'weighted' or 'paper' (got {self.s5!r})")
        if self.tail_basis not in TAIL_BASES:
            raise InputError(f"tail_basis must be one of {TAIL_BASES} (got {self.tail_basis!r})")
        if self.hysteresis not in ("auto", "mean", "ramp", "none"):
            raise InputError(f"hysteresis must be 'auto', 'mean', 'ramp' or 'none' (got {self.hysteresis!r})")
        if self.regen_sets not in ("include", "exclude"):
            raise InputError(f"regen_sets must be 'include' or 'exclude' (got {self.regen_sets!r})")
        if self.plant not in PLANTS:
            raise InputError(f"plant must be one of {', '.join(PLANTS)} (got {self.plant!r})")

    @property
    def hysteresis_mode(self) -> str:
        """``"auto"`` resolves to the paper's ``"mean"`` for the cubic tail, ``"none"`` for signed-square."""
        if self.hysteresis != "auto":
            return self.hysteresis
        return "mean" if self.tail_basis == "cubic" else "none"


def rls_fit(phi: np.ndarray, y: np.ndarray, p0: float = 1e8) -> tuple[np.ndarray, np.ndarray]:
    """Recursive least squares with lambda = 1 (eq 14-16) over the rows of ``phi``.

    Columns are scaled to unit RMS internally (P0 = p0 * I in scaled units, an
    uninformative start), so the result equals ordinary least squares to
    within the prior's weight.  Returns (theta, P) with P in original units
    (P = (Phi^T Phi)^-1 approximately: multiply by the residual variance for a
    covariance).
    """
    scale = np.sqrt(np.mean(phi * phi, axis=0))
    scale[scale == 0] = 1.0
    u = phi / scale
    k = u.shape[1]
    th = np.zeros(k)
    p = p0 * np.eye(k)
    for row, yi in zip(u, y):
        pu = p @ row
        gain = pu / (1.0 + row @ pu)  # eq (15), lambda = 1
        th = th + gain * (yi - row @ th)  # eq (14)
        p = p - np.outer(gain, pu)  # eq (16) as it should read: (I - K phi^T) P
        p = 0.5 * (p + p.T)
    return th / scale, p / np.outer(scale, scale)


def _noisy(y: np.ndarray, noise_rel: float, rng: np.random.Generator) -> np.ndarray:
    """Add zero-mean Gaussian noise with std noise_rel * max|y| of each set (row)."""
    sd = noise_rel * np.max(np.abs(y), axis=1, keepdims=True)
    return y + sd * rng.standard_normal(y.shape)


def fit_beta3(cfg: TrainingConfig, rng: np.random.Generator) -> tuple[float, float, np.ndarray]:
    """S1-S2: b_31 from air-drag data sets in the tail wind range.

    Each set is fitted with [1, v_r, v_r^2, g(v_r)] (g the tail term, the
    paper's cubic by default); b_31 is the mean coefficient of g.
    Returns (b_31, its variance, per-set coefficients).
    """
    veh = cfg.vehicle
    assert cfg.params is not None  # TrainingConfig.__post_init__ sets it
    winds = environment_sets(cfg.n_drag_sets, rng, wind=TAIL_WIND, ranges=veh.ranges)["wind_ms"]
    v = speed_sets(cfg.n_drag_sets, cfg.n_points, rng, veh.speed_ms)
    y = cfg.unit_distance_m * drag_force(v, winds[:, None], cfg.params)  # S1
    if veh.eta_traction != 1.0:
        y = y / veh.eta_traction
    y = _noisy(y, cfg.noise_rel, rng)
    a3 = np.empty(cfg.n_drag_sets)
    for j in range(cfg.n_drag_sets):  # S2
        vr = v[j] + winds[j]
        phi = np.stack([np.ones_like(vr), vr, vr**2, tail_term(vr, cfg.tail_basis)], axis=1)
        a3[j] = rls_fit(phi, y[j])[0][3]
    var = float(np.var(a3, ddof=1) / a3.size) if a3.size > 1 else float(a3[0] ** 2 * 1e-4)
    return float(np.mean(a3)), max(var, (1e-6 * abs(np.mean(a3))) ** 2), a3


def _env_design(env: dict[str, np.ndarray], air_density_law: str = "constant") -> np.ndarray:
    """A_j of eq (12) restricted to [b_-1, b_0, b_1, b_2] and the 20 S5 sub-parameters."""
    a = beta_design(env["temperature_c"], env["mass_kg"], env["grade_deg"], env["wind_ms"], air_density_law)
    return a[:, :4, :N_SUB]


def s5_weighted(a: np.ndarray, beta: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GLS of the sub-parameters from per-set betas with covariances (vector-measurement RLS)."""
    scale = np.sqrt(np.mean(a * a, axis=(0, 1)))
    scale[scale == 0] = 1.0
    u = a / scale
    w = np.linalg.inv(cov)
    w = 0.5 * (w + np.swapaxes(w, 1, 2))
    h = np.einsum("skp,skl,slq->pq", u, w, u)
    g = np.einsum("skp,skl,sl->p", u, w, beta)
    hinv = np.linalg.inv(0.5 * (h + h.T))
    th = hinv @ g
    c = 0.5 * (hinv + hinv.T) / np.outer(scale, scale)
    return th / scale, c


def s5_paper(a: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's S5: one unweighted RLS (lambda = 1) per beta component."""
    th = np.zeros(N_SUB)
    c = np.zeros((N_SUB, N_SUB))
    for k in range(4):
        cols = np.flatnonzero(np.any(a[:, k, :] != 0, axis=0))
        phi = a[:, k, cols]
        est, p = rls_fit(phi, beta[:, k])
        resid = beta[:, k] - phi @ est
        dof = max(phi.shape[0] - cols.size, 1)
        th[cols] = est
        c[np.ix_(cols, cols)] = p * float(resid @ resid / dof)
    return th, c


def _kriging_sets(
    v: np.ndarray, yn: np.ndarray, chunk: int, tick: Callable[[int], object] | None
) -> tuple[np.ndarray, np.ndarray, dict]:
    betas, covs, sig, eta = [], [], [], []
    for s in range(0, v.shape[0], chunk):
        fits = fit_kriging_batch(v[s : s + chunk], yn[s : s + chunk])
        betas += [f.beta for f in fits]
        covs += [f.beta_cov for f in fits]
        sig += [f.sigma for f in fits]
        eta += [f.gamma2 / f.tau2 for f in fits]
        if tick:
            tick(len(fits))
    summary = {"median_sigma": float(np.median(sig)), "median_noise_ratio": float(np.median(eta))}
    return np.array(betas), np.array(covs), summary


def _subset(env: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    return {k: x[mask] for k, x in env.items()}


def fit_model(
    cfg: TrainingConfig | None = None,
    progress: Callable[[int, str], object] | None = None,  # its return value is ignored
) -> GreyBoxModel:
    """Run S1-S5 and return the fitted :class:`~gbe_filters.model.greybox.GreyBoxModel`.

    Parameters
    ----------
    cfg : TrainingConfig
        Settings; seeds make every run reproducible.
    progress : callable, optional
        ``progress(n_done, stage)`` is called as environment sets complete
        (the CLI connects a tqdm bar to it).
    """
    cfg = cfg or TrainingConfig()
    cfg.validate()
    t0 = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    tick = (lambda n: progress(n, "kriging")) if progress else None

    if cfg.plant == "fastsim" and cfg.vehicle.device is None:
        # drivetrain, HVAC law and warm-up identified from FASTSim runs; propulsion trained without HVAC
        from gbe_filters.fit.fastsim_plant import training_vehicle

        cfg = replace(cfg, vehicle=training_vehicle(cfg.vehicle), params=None)
    b31, b31_var, _ = fit_beta3(cfg, rng)  # S1-S2

    veh = cfg.vehicle
    env = environment_sets(cfg.n_sets, rng, ranges=veh.ranges)  # S3
    v = speed_sets(cfg.n_sets, cfg.n_points, rng, veh.speed_ms)
    if cfg.regen_sets == "exclude" and not veh.lossless:
        env, v = traction_sets(env, v, veh)
    y_true = plant_energy(cfg, v, env, progress)
    y = _noisy(y_true, cfg.noise_rel, rng)
    tail = env["wind_ms"] < cfg.wind_switch_ms

    theta: dict[str, np.ndarray] = {}
    cov: dict[str, np.ndarray] = {}
    kriging_info: dict[str, dict] = {}
    for regime in REGIMES:
        mask = tail if regime == "tail" else ~tail
        if regime == "tail" and mask.sum() < MIN_REGIME_SETS and veh.wind_ms[0] >= cfg.wind_switch_ms:
            # the vehicle's wind range never reaches the tail regime: it keeps the main surrogate
            theta["tail"], cov["tail"] = theta["main"].copy(), cov["main"].copy()
            kriging_info["tail"] = {"n_sets": 0, "copied_from": "main"}
            continue
        if mask.sum() < MIN_REGIME_SETS:
            raise InputError(
                f"too few environment sets in the {regime} regime ({int(mask.sum())}); raise n_sets"
            )
        e = _subset(env, mask)
        vv, yy = v[mask], y[mask].copy()
        if regime == "tail":
            ww = e["wind_ms"][:, None]
            lo, hi = cfg.hysteresis_ms
            band = (e["wind_ms"] >= lo) & (e["wind_ms"] <= hi)
            if band.any() and cfg.hysteresis_mode != "none":
                phi = regressor(
                    vv[band],
                    e["temperature_c"][band, None],
                    e["mass_kg"][band, None],
                    e["grade_deg"][band, None],
                    np.maximum(ww[band], cfg.wind_switch_ms),
                    air_density_law=cfg.vehicle.air_density_law,
                )
                phi[..., 20] = 0.0
                e_main = phi @ theta["main"]
                if cfg.hysteresis_mode == "mean":
                    alpha = np.full((int(band.sum()), 1), 0.5)
                else:
                    alpha = np.clip((ww[band] - lo) / (hi - lo), 0.0, 1.0)
                yy[band] = (1.0 - alpha) * yy[band] + alpha * e_main
            rho = air_density_ratio(e["temperature_c"][:, None], cfg.vehicle.air_density_law)
            yy = yy - b31 * tail_term(vv + ww, cfg.tail_basis) * rho  # eq (17), at the set's air
        betas, covs, kinfo = _kriging_sets(vv, yy, 64, tick)  # S4
        a = _env_design(e, cfg.vehicle.air_density_law)
        if cfg.s5 == "weighted":  # S5
            th, c = s5_weighted(a, betas, covs)
        else:
            th, c = s5_paper(a, betas)
        full_th = np.zeros(N_PARAMS)
        full_c = np.zeros((N_PARAMS, N_PARAMS))
        full_th[:N_SUB] = th
        full_c[:N_SUB, :N_SUB] = c
        full_th[20] = b31 if regime == "tail" else 0.0
        full_c[20, 20] = b31_var
        theta[regime], cov[regime] = full_th, full_c
        kriging_info[regime] = kinfo | {"n_sets": int(mask.sum())}

    skip = ("params", "vehicle", "plant")
    assert cfg.params is not None  # TrainingConfig.__post_init__ sets it
    meta: dict[str, Any] = {
        "created_by": "gbe fit",
        "config": {k: v for k, v in asdict(cfg).items() if k not in skip} | {"params": cfg.params.to_dict()},
        "b3_1_sets": cfg.n_drag_sets,
        "kriging": kriging_info,
        "train_seconds": round(time.perf_counter() - t0, 3),
        "made_with": build_environment(),
    }
    meta["config"]["hysteresis_ms"] = list(cfg.hysteresis_ms)
    meta["config"]["hysteresis"] = cfg.hysteresis_mode
    return GreyBoxModel(
        theta,
        cov,
        cfg.unit_distance_m,
        cfg.wind_switch_ms,
        cfg.hysteresis_ms,
        meta,
        cfg.tail_basis,
        cfg.vehicle,
        cfg.vehicle.ranges,
        cfg.plant,
    )


def build_environment() -> dict[str, str]:
    """The package versions (and BLAS) a fit was made with, for its metadata (``made_with``).

    The Kriging hyper-parameter grid is searched by an argmin; where two grid points tie to the last
    bits, another numpy/scipy/BLAS build may choose the other one, and the fitted θ moves by far less
    than its own standard error (``tests/test_modelfile.py`` bounds it). Recording the versions says
    which build a shipped or saved model came from.
    """
    import platform
    from importlib.metadata import PackageNotFoundError, version

    import scipy

    def dist_version(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:  # a source tree that is not installed
            return "unknown"

    out = {
        "gbe_filters": dist_version("gbe-filters"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }
    try:
        from threadpoolctl import threadpool_info

        blas = [
            f"{i.get('internal_api')} {i.get('version')}"
            for i in threadpool_info()
            if i.get("user_api") == "blas"
        ]
        out["blas"] = ", ".join(sorted(set(blas))) or "unknown"
    except ImportError:  # threadpoolctl is a dependency; a stripped environment still fits
        out["blas"] = "unknown"
    return out


MIN_TRACTION_SPAN = 0.4
"""``regen_sets="exclude"``: a set is kept if its traction speeds span at least this fraction of the speed range."""


def traction_sets(
    env: dict[str, np.ndarray], v: np.ndarray, vehicle: Vehicle
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """S3 restricted to traction: each set's speed design mapped onto its traction speeds.

    The wheel force grows with speed, so an environment's traction speeds
    are [floor, v_max] (:func:`gbe_filters.model.battery.traction_speed_floor`);
    the set's Latin-hypercube speeds are mapped affinely onto that interval,
    and sets whose interval is shorter than :data:`MIN_TRACTION_SPAN` of the
    speed range (steep descents) are dropped.
    """
    lo, hi = vehicle.speed_ms
    t, m, g, w = (env[k] for k in ("temperature_c", "mass_kg", "grade_deg", "wind_ms"))  # named: typed arity
    floor = traction_speed_floor(t, m, g, w, (lo, hi), vehicle)
    keep = np.isfinite(floor) & (hi - floor >= MIN_TRACTION_SPAN * (hi - lo))
    f = floor[keep, None]
    return _subset(env, keep), f + (v[keep] - lo) * (hi - f) / (hi - lo)


def plant_energy(
    cfg: TrainingConfig,
    v: np.ndarray,
    env: dict[str, np.ndarray],
    progress: Callable[[int, str], object] | None = None,  # its return value is ignored
) -> np.ndarray:
    """S3's noise-free training outputs (J per unit distance), shape of ``v`` (sets x points)."""
    t, m, g, w = (
        env[k][:, None] for k in ("temperature_c", "mass_kg", "grade_deg", "wind_ms")
    )  # named: typed arity
    if cfg.plant == "fastsim":
        from gbe_filters.fit.fastsim_plant import cruise_energy

        tick = (lambda n: progress(n, "fastsim")) if progress else None
        return cruise_energy(
            cfg.vehicle,
            v,
            t,
            m,
            g,
            w,
            distance=cfg.unit_distance_m,
            progress=tick,
            propulsion=cfg.vehicle.device is not None,  # a device law carries the HVAC and aux power
        )
    return battery_energy(v, t, m, g, w, cfg.vehicle, cfg.unit_distance_m)
