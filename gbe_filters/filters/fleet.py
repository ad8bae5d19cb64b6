"""Fleet prior and outlier report: combine many vehicles' online posteriors.

Every vehicle of a fleet runs its own online estimator (paper Section IV,
:class:`~gbe_filters.filters.online.OnlineModel`) and ends with a posterior
``N(theta_i, P_i)`` per wind regime.  This module turns those posteriors into

* a **fleet prior** for new vehicles of the same type -- a
  :class:`~gbe_filters.model.greybox.GreyBoxModel` whose model file ``gbe replay
  --model`` accepts -- and
* a per-vehicle **outlier report**: vehicles whose coefficients sit far from
  the rest of the fleet (a dragging brake, a heavier body than the mass signal
  says, a mis-configured profile).

Model (random effects, as in a multivariate meta-analysis)
----------------------------------------------------------
Vehicle i's true sub-parameters scatter around a fleet mean,
``theta_i_true ~ N(mu, T)``, and its estimator reports ``theta_i`` with
covariance ``P_i``.  So ``theta_i ~ N(mu, P_i + T)``.

*Between-vehicle spread T* (``spread=``):

``"dl"`` (default)
    The multivariate DerSimonian-Laird method-of-moments estimator (Jackson,
    White & Thompson 2010): with ``W_i = P_i^-1``, ``S = sum W_i``, the
    fixed-effect mean ``m = S^-1 sum W_i theta_i`` and
    ``Q = sum W_i (theta_i - m)(theta_i - m)^T``, ``E[Q] = (n-1) I + B T`` with
    ``B = S - sum W_i S^-1 W_i``, so ``T = B^-1 (Q - (n-1) I)``, symmetrised and
    truncated to positive semi-definite.  For one parameter this is the classic
    ``tau^2 = max(0, (Q - (n-1)) / (S - sum w_i^2 / S))``.
``"empirical"``
    The empirical covariance of ``theta_i`` around the fixed-effect mean,
    ``sum (theta_i - m)(theta_i - m)^T / (n-1)`` (it also contains the
    within-vehicle noise, so it is the more conservative choice).
``"none"``
    ``T = 0``: plain information-weighted (fixed-effect) fusion.

*Fusion.*  All vehicles normally start from the same prior ``N(theta_0, P_0)``
(the model given to ``gbe fleet``), so their posteriors share that
information; adding ``P_i^-1`` over n vehicles would count it n times and
make the prior n times too confident exactly where no vehicle learnt
anything.  When the common prior is known it is counted once: vehicle i's
*data* information is ``J_i = P_i^-1 - P_0^-1`` (truncated to positive
semi-definite) with information vector ``h_i = P_i^-1 theta_i - P_0^-1
theta_0``.  This is exact for RLS without forgetting (Bayesian linear
regression: posterior information = prior + data); with forgetting lambda the
data information is slightly under-counted (conservative).  The spread is
added to each vehicle's data: ``J_i* = (I + J_i T)^-1 J_i``,
``h_i* = (I + J_i T)^-1 h_i`` (that is ``(J_i^-1 + T)^-1`` without inverting
a possibly singular ``J_i``), and

    Lambda = P_0^-1 + sum J_i*,   mu = Lambda^-1 (P_0^-1 theta_0 + sum h_i*),

With ``T = 0`` this equals one RLS (lambda = 1) run over all vehicles' segments
pooled.  Without a common prior ``P_0^-1`` and ``theta_0`` drop out and
``J_i = P_i^-1``, ``h_i = P_i^-1 theta_i``.

The fleet prior for a *new* vehicle is the predictive distribution
``N(mu, Lambda^-1 + T)``: the uncertainty of the fleet mean plus the spread of
the vehicles around it, so the prior is not over-confident.  Note that
``gbe replay`` adds its prior-uncertainty term (3% of each sub-parameter, see
:func:`~gbe_filters.filters.priors.prior_from_model`) on top of any model file's
covariance, so a replay started from the fleet prior is a little wider still
(conservative); ``OnlineModel(prior, prior_rel_std=0)`` uses the fleet
covariance as it is.

*Outliers.*  For each vehicle the fleet is fused **without** it (leave one
out, so an outlier cannot hide by inflating T), and its squared Mahalanobis
distance ``d^2 = (theta_i - mu_-i)^T (P_i + Lambda_-i^-1 + T_-i)^-1
(theta_i - mu_-i)`` is compared with the chi-square quantile with as many
degrees of freedom as there are free sub-parameters.  Directions no vehicle
excited contribute ~0, so the test is conservative.

Numerics: every computation runs on the free sub-parameters (those with a
positive variance in all posteriors -- e.g. ``b3_1`` is fixed in the main
regime) in units of their prior standard deviation (the sub-parameters span
eight orders of magnitude), centred on the common prior (or the median
vehicle) so that no large information vectors cancel; inverses of
covariances go through ``eigh`` with eigenvalues floored at ``1e-14`` of the
largest.  With these, the fusion of three RLS posteriors matches one RLS over
the pooled segments to ~4e-9 of a posterior standard deviation.

Each regime is fused from the vehicles whose estimator accepted at least
``min_updates`` segments in it; a regime no vehicle updated keeps the common
prior (or the base model given).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import FleetError, InputError
from gbe_filters.model.greybox import N_PARAMS, PARAM_NAMES, REGIMES, GreyBoxModel

SPREAD_METHODS = ("dl", "empirical", "none")
DEFAULT_ALPHA = 0.01
"""Outlier threshold: a vehicle is flagged if its chi-square p-value is below this."""
DEFAULT_MIN_UPDATES = 1
_EIG_FLOOR = 1e-14


# -- linear algebra helpers ------------------------------------------------------------
def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + a.T)


def _inv_cov(a: np.ndarray) -> np.ndarray:
    """Inverse of a covariance (symmetric PSD), eigenvalues floored at 1e-14 of the largest."""
    w, u = np.linalg.eigh(_sym(a))
    top = float(w.max(initial=0.0))
    if not top > 0.0:
        raise FleetError("a covariance matrix is zero or not positive definite on the free sub-parameters")
    w = np.maximum(w, _EIG_FLOOR * top)
    return _sym((u / w) @ u.T)


def _psd_part(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(positive part of a symmetric matrix, projector onto its positive eigen-directions)."""
    w, u = np.linalg.eigh(_sym(a))
    keep = w > 0.0
    uk = u[:, keep]
    return _sym((uk * w[keep]) @ uk.T), uk @ uk.T


# -- array-level fusion ------------------------------------------------------------------
@dataclass(frozen=True)
class Fusion:
    """Result of :func:`fuse_posteriors` (paper units, full dimension p).

    Attributes
    ----------
    mean : (p,) fleet mean mu.
    cov_mean : (p, p) covariance of the fleet mean, Lambda^-1.
    between : (p, p) between-vehicle spread T.
    cov : (p, p) predictive covariance for a new vehicle, ``cov_mean + between``.
    n : number of posteriors fused.
    active : (p,) bool, the free sub-parameters (others are passed through with zero covariance).
    spread : method used for T.
    common_prior : whether a common prior was counted once.
    q_trace : trace of the (scaled) Q statistic minus its expectation (n-1) p under T = 0
        (a heterogeneity indicator: > 0 means more spread than the posteriors explain).
    """

    mean: np.ndarray
    cov_mean: np.ndarray
    between: np.ndarray
    cov: np.ndarray
    n: int
    active: np.ndarray
    spread: str
    common_prior: bool
    q_trace: float


def _check_stack(thetas: ArrayLike, covs: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    th = np.asarray(thetas, dtype=float)
    cv = np.asarray(covs, dtype=float)
    if th.ndim != 2 or th.shape[0] < 1:
        raise FleetError(f"thetas must be an (n, p) array with n >= 1, got shape {th.shape}")
    n, p = th.shape
    if cv.shape != (n, p, p):
        raise FleetError(f"covs must have shape ({n}, {p}, {p}), got {cv.shape}")
    if not (np.all(np.isfinite(th)) and np.all(np.isfinite(cv))):
        raise FleetError("NaN or inf in a vehicle's theta or covariance")
    return th, cv


def _spread(z: np.ndarray, W: list[np.ndarray], method: str) -> tuple[np.ndarray, float]:
    """Between-vehicle spread T (scaled units) and the heterogeneity indicator."""
    n, p = z.shape
    S = cast(np.ndarray, sum(W))  # W: one matrix per vehicle, at least one
    Sinv = _inv_cov(S)
    m = Sinv @ sum(Wi @ zi for Wi, zi in zip(W, z))
    d = z - m
    Q = sum(Wi @ np.outer(di, di) for Wi, di in zip(W, d))
    q_trace = float(np.trace(Q) - (n - 1) * p) if n > 1 else 0.0
    if n < 2 or method == "none":
        return np.zeros((p, p)), q_trace
    if method == "empirical":
        return _sym(d.T @ d / (n - 1)), q_trace
    B = S - sum(Wi @ Sinv @ Wi for Wi in W)
    try:
        T = np.linalg.solve(B, Q - (n - 1) * np.eye(p))
    except np.linalg.LinAlgError:
        T = np.linalg.lstsq(B, Q - (n - 1) * np.eye(p), rcond=None)[0]
    return _psd_part(T)[0], q_trace


def fuse_posteriors(
    thetas: ArrayLike,
    covs: ArrayLike,
    prior_theta: ArrayLike | None = None,
    prior_cov: ArrayLike | None = None,
    spread: str = "dl",
) -> Fusion:
    """Random-effects fusion of n Gaussian posteriors (see the module docstring).

    Parameters
    ----------
    thetas : (n, p) posterior means.
    covs : (n, p, p) posterior covariances.
    prior_theta, prior_cov : common prior every posterior started from (counted once), or None.
    spread : ``"dl"``, ``"empirical"`` or ``"none"``.

    Returns
    -------
    Fusion
    """
    if spread not in SPREAD_METHODS:
        raise InputError(f"unknown spread method {spread!r} (use one of {', '.join(SPREAD_METHODS)})")
    th, cv = _check_stack(thetas, covs)
    n, p = th.shape
    cv = 0.5 * (cv + np.swapaxes(cv, 1, 2))
    diag = np.diagonal(cv, axis1=1, axis2=2)
    has_prior = prior_theta is not None and prior_cov is not None
    if has_prior:
        t0, c0 = _check_stack(
            np.asarray(prior_theta, dtype=float)[None, :], np.asarray(prior_cov, dtype=float)[None]
        )
        t0, c0 = t0[0], _sym(c0[0])
        if t0.shape[0] != p:
            raise FleetError(f"prior has {t0.shape[0]} parameters, the posteriors {p}")
        scale_var = np.diag(c0)
    else:
        scale_var = np.median(diag, axis=0)
    active = np.all(diag > 0.0, axis=0) & (scale_var > 0.0)
    mean = th.mean(axis=0) if not has_prior else t0.copy()
    cov_mean = np.zeros((p, p))
    between = np.zeros((p, p))
    q_trace = 0.0
    if active.any():
        a = np.flatnonzero(active)
        s = np.sqrt(scale_var[a])
        ss = np.outer(s, s)
        # centred on the prior (or the median vehicle): information vectors stay small, no cancellation
        centre = t0[a] / s if has_prior else np.median(th[:, a], axis=0) / s
        z = th[:, a] / s - centre
        C = [cv[i][np.ix_(a, a)] / ss for i in range(n)]
        W = [_inv_cov(Ci) for Ci in C]
        T, q_trace = _spread(z, W, spread)
        k = len(a)
        eye = np.eye(k)
        if has_prior:
            J0 = _inv_cov(c0[np.ix_(a, a)] / ss)
            lam, eta = J0.copy(), np.zeros(k)  # the prior's information vector is 0 at the centre
        else:
            lam, eta = np.zeros((k, k)), np.zeros(k)
        for Wi, zi in zip(W, z):
            if has_prior:  # data information of this vehicle: posterior minus the common prior
                Ji, proj = _psd_part(Wi - J0)
                hi = proj @ (Wi @ zi)
            else:
                Ji, hi = Wi, Wi @ zi
            G = eye + Ji @ T
            lam = lam + _sym(np.linalg.solve(G, Ji))
            eta = eta + np.linalg.solve(G, hi)
        cm = _inv_cov(lam)
        mean[a] = (np.linalg.solve(lam, eta) + centre) * s
        cov_mean[np.ix_(a, a)] = cm * ss
        between[np.ix_(a, a)] = T * ss
    return Fusion(mean, cov_mean, between, cov_mean + between, n, active, spread, has_prior, q_trace)


# -- vehicles ----------------------------------------------------------------------------
def _vec(x: ArrayLike, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (N_PARAMS,):
        raise FleetError(f"{what} must have {N_PARAMS} sub-parameters, got shape {a.shape}")
    return a


def _mat(x: ArrayLike, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (N_PARAMS, N_PARAMS):
        raise FleetError(f"{what} must be {N_PARAMS}x{N_PARAMS}, got shape {a.shape}")
    return a


@dataclass(frozen=True)
class VehiclePosterior:
    """One vehicle's final online state: theta and covariance per regime, and its prior.

    Attributes
    ----------
    vehicle
        Vehicle key.
    theta
        Regime -> (21,) posterior mean.
    cov
        Regime -> (21, 21) posterior covariance.
    n_updates
        Regime -> accepted segment updates.
    prior_theta
        Regime -> the prior mean the estimator started from (None if unknown).
    prior_cov
        Regime -> the prior covariance the estimator started from (None if unknown).
    """

    vehicle: str
    theta: dict[str, np.ndarray]
    cov: dict[str, np.ndarray]
    n_updates: dict[str, int]
    prior_theta: dict[str, np.ndarray] | None = None
    prior_cov: dict[str, np.ndarray] | None = None

    @classmethod
    def from_online(cls, vehicle: str, online: Any) -> VehiclePosterior:
        """From an :class:`~gbe_filters.filters.online.OnlineModel` (its prior: ``prior_from_model`` of its model)."""
        from gbe_filters.filters.priors import prior_from_model

        theta, cov, nup, pt, pc = {}, {}, {}, {}, {}
        for r in REGIMES:
            est = online.estimators[r]
            theta[r] = np.array(est.theta, dtype=float)
            cov[r] = _sym(np.array(est.P, dtype=float))
            nup[r] = int(online.estimator_counters(r)["n_updates"])
            t0, p0, _ = prior_from_model(online.model, r, online.config.prior_rel_std)
            pt[r], pc[r] = t0, _sym(p0)
        return cls(str(vehicle), theta, cov, nup, pt, pc)

    @classmethod
    def from_state_dict(cls, vehicle: str, state: dict) -> VehiclePosterior:
        """From an :meth:`OnlineModel.state_dict` (e.g. a ``gbe stream`` checkpoint payload)."""
        from gbe_filters.filters.online import OnlineModel

        return cls.from_online(vehicle, OnlineModel.from_state_dict(state))

    def to_dict(self) -> dict[str, Any]:
        """JSON form (sub-parameters by name, covariances as nested lists)."""

        def by_name(v: np.ndarray) -> dict[str, float]:
            return {n: float(x) for n, x in zip(PARAM_NAMES, v)}

        d: dict[str, Any] = {
            "vehicle": self.vehicle,
            "n_updates": dict(self.n_updates),
            "theta": {r: by_name(self.theta[r]) for r in REGIMES},
            "cov": {r: self.cov[r].tolist() for r in REGIMES},
        }
        if self.prior_theta is not None and self.prior_cov is not None:
            d["prior_theta"] = {r: by_name(self.prior_theta[r]) for r in REGIMES}
            d["prior_cov"] = {r: self.prior_cov[r].tolist() for r in REGIMES}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> VehiclePosterior:
        """Inverse of :meth:`to_dict`; raises :class:`~gbe_filters.errors.FleetError` if malformed."""
        try:

            def vec(x: dict) -> np.ndarray:
                return _vec([float(x[n]) for n in PARAM_NAMES], "theta")

            theta = {r: vec(d["theta"][r]) for r in REGIMES}
            cov = {r: _mat(d["cov"][r], "cov") for r in REGIMES}
            nup = {r: int(d["n_updates"][r]) for r in REGIMES}
            pt = pc = None
            if "prior_theta" in d:
                pt = {r: vec(d["prior_theta"][r]) for r in REGIMES}
                pc = {r: _mat(d["prior_cov"][r], "prior_cov") for r in REGIMES}
            return cls(str(d["vehicle"]), theta, cov, nup, pt, pc)
        except FleetError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise FleetError(f"malformed vehicle posterior ({type(exc).__name__}: {exc})") from None


def _common_prior(posts: list[VehiclePosterior], regime: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The prior all posteriors share in a regime, or None if unknown or not shared."""
    if any(p.prior_theta is None or p.prior_cov is None for p in posts):
        return None
    t0, c0 = posts[0].prior_theta[regime], posts[0].prior_cov[regime]  # type: ignore[index]
    for p in posts[1:]:
        if not (np.array_equal(p.prior_theta[regime], t0) and np.array_equal(p.prior_cov[regime], c0)):  # type: ignore[index]
            return None
    return t0, c0


def _used(posts: list[VehiclePosterior], regime: str, min_updates: int) -> list[VehiclePosterior]:
    return [p for p in posts if p.n_updates.get(regime, 0) >= min_updates]


def _fuse_regime(posts: list[VehiclePosterior], regime: str, spread: str, common_prior: bool) -> Fusion:
    prior = _common_prior(posts, regime) if common_prior else None
    return fuse_posteriors(
        np.stack([p.theta[regime] for p in posts]),
        np.stack([p.cov[regime] for p in posts]),
        None if prior is None else prior[0],
        None if prior is None else prior[1],
        spread,
    )


@dataclass
class FleetPrior:
    """A fleet prior: the model plus how it was made.

    Attributes
    ----------
    model : GreyBoxModel
        Per regime, theta = the fleet mean and cov = the predictive covariance.
    fusions : regime -> Fusion (None where no vehicle updated the regime).
    vehicles_used : regime -> vehicle keys fused.
    """

    model: GreyBoxModel
    fusions: dict[str, Fusion | None]
    vehicles_used: dict[str, list[str]] = field(default_factory=dict)

    def save(self, path) -> None:
        """Write the model file (accepted by ``gbe replay --model``)."""
        self.model.save(path)


def _posts(posteriors: list[VehiclePosterior]) -> list[VehiclePosterior]:
    posts = list(posteriors)
    if not posts:
        raise FleetError("no vehicle posteriors to combine")
    keys = [p.vehicle for p in posts]
    if len(set(keys)) != len(keys):
        raise FleetError("vehicle keys must be unique")
    return posts


def _fusion_meta(f: Fusion | None) -> dict[str, Any]:
    """A regime's entry of the fleet prior's metadata."""
    if f is None:
        return {"fused": False, "vehicles": 0}
    return {
        "fused": True,
        "vehicles": f.n,
        "common_prior": f.common_prior,
        "heterogeneity_q_minus_df": f.q_trace,
    }


def fleet_prior(
    posteriors: list[VehiclePosterior],
    base_model: GreyBoxModel | None = None,
    spread: str = "dl",
    min_updates: int = DEFAULT_MIN_UPDATES,
    common_prior: bool = True,
    exclude: Mapping[str, set[str] | list[str]] | None = None,
) -> FleetPrior:
    """Fleet prior for new vehicles of the same type (see the module docstring).

    Parameters
    ----------
    posteriors : the vehicles' final states (:class:`VehiclePosterior`).
    base_model : model whose settings (unit distance, wind switch, tail basis,
        metadata) the result inherits and whose regime is kept where no vehicle
        updated it; default: a model of the vehicles' common prior.
    spread : between-vehicle spread, ``"dl"`` / ``"empirical"`` / ``"none"``.
    min_updates : a vehicle enters a regime's fusion if it accepted this many segments in it.
    common_prior : count the vehicles' shared prior once (when they share one).
    exclude : regime -> vehicle keys left out of that regime's fusion (e.g. the
        outliers flagged by :func:`outlier_report`).

    Returns
    -------
    FleetPrior
    """
    posts = _posts(posteriors)
    theta, cov, used = {}, {}, {}
    fusions: dict[str, Fusion | None] = {}
    excl = {r: set((exclude or {}).get(r, ())) for r in REGIMES}
    for r in REGIMES:
        sel = [p for p in _used(posts, r, max(int(min_updates), 0)) if p.vehicle not in excl[r]]
        used[r] = [p.vehicle for p in sel]
        if sel:
            f = _fuse_regime(sel, r, spread, common_prior)
            fusions[r] = f
            theta[r], cov[r] = f.mean, _sym(f.cov)
            continue
        fusions[r] = None
        prior = _common_prior(posts, r)
        if base_model is not None:
            theta[r], cov[r] = base_model.theta[r].copy(), base_model.cov[r].copy()
        elif prior is not None:
            theta[r], cov[r] = prior[0].copy(), prior[1].copy()
        else:
            raise FleetError(f"no vehicle updated the {r!r} regime and no base model or common prior to keep")
    meta: dict[str, Any] = dict(base_model.metadata) if base_model is not None else {}
    meta["fleet_prior"] = {
        "vehicles": len(posts),
        "spread": spread,
        "min_updates": int(min_updates),
        "excluded": {r: sorted(excl[r]) for r in REGIMES},
        "regimes": {r: _fusion_meta(fusions[r]) for r in REGIMES},
    }
    kw: dict[str, Any] = {}
    if base_model is not None:
        kw = {
            "unit_distance_m": base_model.unit_distance_m,
            "wind_switch_ms": base_model.wind_switch_ms,
            "hysteresis_ms": base_model.hysteresis_ms,
            "tail_basis": base_model.tail_basis,
        }
    return FleetPrior(GreyBoxModel(theta, cov, metadata=meta, **kw), fusions, used)


# -- outliers ------------------------------------------------------------------------------
@dataclass(frozen=True)
class OutlierRow:
    """One vehicle's distance from the fleet in one regime.

    Attributes
    ----------
    vehicle, regime : which.
    d2 : squared Mahalanobis distance of theta_i from the (leave-one-out) fleet.
    df : degrees of freedom (free sub-parameters).
    p_value : chi-square survival function of d2.
    threshold : chi-square quantile at 1 - alpha.
    flagged : d2 > threshold.
    leave_one_out : whether the fleet was fused without this vehicle.
    top : the sub-parameters deviating most, as (name, standardised deviation).
    """

    vehicle: str
    regime: str
    d2: float
    df: int
    p_value: float
    threshold: float
    flagged: bool
    leave_one_out: bool
    top: tuple[tuple[str, float], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "vehicle": self.vehicle,
            "regime": self.regime,
            "d2": self.d2,
            "df": self.df,
            "p_value": self.p_value,
            "threshold": self.threshold,
            "flagged": self.flagged,
            "leave_one_out": self.leave_one_out,
            "top": [[n, z] for n, z in self.top],
        }


def mahalanobis2(theta: ArrayLike, cov: ArrayLike, ref: Fusion) -> tuple[float, np.ndarray]:
    """(d^2 of theta from the fleet ``ref`` under ``cov + ref.cov``, per-parameter z) on the free sub-parameters."""
    a = np.flatnonzero(ref.active)
    th = np.asarray(theta, dtype=float)
    V = np.asarray(cov, dtype=float) + ref.cov
    d = (th - ref.mean)[a]
    Va = _sym(V[np.ix_(a, a)])
    s = np.sqrt(np.diag(Va))
    ds, Vs = d / s, Va / np.outer(s, s)
    z = np.zeros(len(th))
    z[a] = ds
    return float(ds @ _inv_cov(Vs) @ ds), z


def outlier_report(
    posteriors: list[VehiclePosterior],
    spread: str = "dl",
    alpha: float = DEFAULT_ALPHA,
    min_updates: int = DEFAULT_MIN_UPDATES,
    leave_one_out: bool = True,
    common_prior: bool = True,
    top_k: int = 3,
) -> list[OutlierRow]:
    """Per-vehicle Mahalanobis distances from the fleet, per regime, with a chi-square test.

    A vehicle is compared with the fleet fused without it when ``leave_one_out``
    and at least two other vehicles updated the regime; otherwise with the whole
    fleet.  Vehicles that did not update a regime get no row for it.
    """
    from scipy.stats import chi2

    if not (0.0 < float(alpha) < 1.0):
        raise InputError(f"alpha must be in (0, 1), got {alpha!r}")
    posts = _posts(posteriors)
    rows: list[OutlierRow] = []
    for r in REGIMES:
        sel = _used(posts, r, max(int(min_updates), 0))
        if len(sel) < 2:
            continue
        full = _fuse_regime(sel, r, spread, common_prior)
        for i, p in enumerate(sel):
            loo = leave_one_out and len(sel) >= 3
            ref = _fuse_regime(sel[:i] + sel[i + 1 :], r, spread, common_prior) if loo else full
            d2, z = mahalanobis2(p.theta[r], p.cov[r], ref)
            df = int(ref.active.sum())
            thr = float(chi2.ppf(1.0 - alpha, df))
            order = np.argsort(-np.abs(z))[: max(int(top_k), 0)]
            top = tuple((PARAM_NAMES[j], float(z[j])) for j in order if z[j] != 0.0)
            pv = float(chi2.sf(d2, df)) if math.isfinite(d2) else 0.0
            rows.append(OutlierRow(p.vehicle, r, d2, df, pv, thr, bool(d2 > thr), loo, top))
    return rows
