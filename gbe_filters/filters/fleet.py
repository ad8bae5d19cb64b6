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
excited contribute ~0, so the test is conservative.  The n leave-one-out
fusions are not formed one by one (O(n^2): 400 vehicles took 15-27 s):
:func:`leave_one_out_fusions` sums the fleet once and subtracts each vehicle's
terms (the fixed-effect mean, Q and the DerSimonian-Laird B, whose
``sum_j W_j S^-1 W_j`` is a sum of ``W_j (x) W_j``), so every ``T_-i`` costs
O(1) in n; only the others' weights ``(I + J_j T_-i)^-1`` depend on ``T_-i``
and are formed per vehicle, in q x q systems of each vehicle's data rank q
(3,000 vehicles: 2.4 s).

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

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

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


def _sym_stack(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def _inv_cov_stack(a: np.ndarray) -> np.ndarray:
    """:func:`_inv_cov` of every matrix of an (n, k, k) stack."""
    w, u = np.linalg.eigh(_sym_stack(a))
    top = w.max(axis=-1, initial=0.0)
    if not np.all(top > 0.0):
        raise FleetError("a covariance matrix is zero or not positive definite on the free sub-parameters")
    w = np.maximum(w, _EIG_FLOOR * top[..., None])
    return _sym_stack((u / w[..., None, :]) @ np.swapaxes(u, -1, -2))


@dataclass(frozen=True)
class _Scaled:
    """A fleet on its free sub-parameters in units of the prior std, centred (see :func:`fuse_posteriors`).

    Attributes
    ----------
    a : indices of the free sub-parameters (k of them).
    s : (k,) their scale (prior, or median posterior, standard deviation).
    centre : (k,) the origin: the common prior, or the median vehicle.
    z : (n, k) the vehicles' thetas.
    W : (n, k, k) the vehicles' posterior information.
    J : (n, k, k) their data information (posterior minus the common prior's).
    h : (n, k) their data information vectors.
    J0 : (k, k) the common prior's information, or None.
    """

    a: np.ndarray
    s: np.ndarray
    centre: np.ndarray
    z: np.ndarray
    W: np.ndarray
    J: np.ndarray
    h: np.ndarray
    J0: np.ndarray | None


def _scaled(
    th: np.ndarray, cv: np.ndarray, active: np.ndarray, scale_var: np.ndarray, prior: tuple | None
) -> _Scaled:
    """The fleet (thetas ``th``, symmetric covariances ``cv``) in the coordinates every fusion step uses."""
    a = np.flatnonzero(active)
    s = np.sqrt(scale_var[a])
    ss = np.outer(s, s)
    # centred on the prior (or the median vehicle): information vectors stay small, no cancellation
    centre = prior[0][a] / s if prior is not None else np.median(th[:, a], axis=0) / s
    z = th[:, a] / s - centre
    W = _inv_cov_stack(cv[:, a[:, None], a[None, :]] / ss)
    Wz = np.einsum("nij,nj->ni", W, z)
    if prior is None:
        return _Scaled(a, s, centre, z, W, W, Wz, None)
    J0 = _inv_cov(prior[1][np.ix_(a, a)] / ss)
    # data information of each vehicle: posterior minus the common prior, its positive part
    w, u = np.linalg.eigh(_sym_stack(W - J0))
    uk = u * (w > 0.0)[:, None, :]
    J = _sym_stack((uk * w[:, None, :]) @ np.swapaxes(uk, 1, 2))
    h = np.einsum("nij,nkj,nk->ni", uk, uk, Wz)  # projected onto those directions
    return _Scaled(a, s, centre, z, W, J, h, J0)


def _spread_raw(z: np.ndarray, W: np.ndarray, method: str) -> tuple[np.ndarray | None, float]:
    """The spread T before its truncation to positive semi-definite (None: T = 0), and the heterogeneity indicator."""
    n, p = z.shape
    S = W.sum(axis=0)
    Sinv = _inv_cov(S)
    m = Sinv @ np.einsum("nij,nj->i", W, z)
    d = z - m
    Q = np.einsum("nij,nj,nk->ik", W, d, d)
    q_trace = float(np.trace(Q) - (n - 1) * p) if n > 1 else 0.0
    if n < 2 or method == "none":
        return None, q_trace
    if method == "empirical":
        return d.T @ d / (n - 1), q_trace
    B = S - np.einsum("nij,jk,nkl->il", W, Sinv, W)
    return _solve_spread(B, Q - (n - 1) * np.eye(p)), q_trace


def _solve_spread(B: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``B^-1 rhs`` of the DerSimonian-Laird spread (least squares where B is singular)."""
    try:
        return np.linalg.solve(B, rhs)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(B, rhs, rcond=None)[0]


def _truncated(T: np.ndarray | None, k: int) -> np.ndarray:
    """The spread: the positive semi-definite part of a raw T (zero for None)."""
    return np.zeros((k, k)) if T is None else _psd_part(T)[0]


def _terms(J: np.ndarray, h: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each vehicle's data with the spread added: ``(I + J_i T)^-1 J_i`` (symmetrised) and ``(I + J_i T)^-1 h_i``."""
    G = np.eye(T.shape[0]) + J @ T
    M = _sym_stack(np.linalg.solve(G, J))
    g = np.linalg.solve(G, h[..., None])[..., 0]
    return M, g


def _fusion(
    sc: _Scaled,
    lam: np.ndarray,
    eta: np.ndarray,
    T: np.ndarray,
    p: int,
    base_mean: np.ndarray,
    n: int,
    spread: str,
    q_trace: float,
    active: np.ndarray,
) -> Fusion:
    """The :class:`Fusion` of the information ``lam`` and vector ``eta`` (scaled units) and the spread T."""
    a, s = sc.a, sc.s
    ss = np.outer(s, s)
    mean, cov_mean, between = base_mean.copy(), np.zeros((p, p)), np.zeros((p, p))
    mean[a] = (np.linalg.solve(lam, eta) + sc.centre) * s
    cov_mean[np.ix_(a, a)] = _inv_cov(lam) * ss
    between[np.ix_(a, a)] = T * ss
    return Fusion(mean, cov_mean, between, cov_mean + between, n, active, spread, sc.J0 is not None, q_trace)


def _structure(
    th: np.ndarray, cv: np.ndarray, prior: tuple | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(symmetric covariances, free sub-parameters, their scale variances) of a fleet."""
    cv = 0.5 * (cv + np.swapaxes(cv, 1, 2))
    diag = np.diagonal(cv, axis1=1, axis2=2)
    scale_var = np.diag(prior[1]) if prior is not None else np.median(diag, axis=0)
    return cv, np.all(diag > 0.0, axis=0) & (scale_var > 0.0), scale_var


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
    th, cv, prior = _checked(thetas, covs, prior_theta, prior_cov, spread)
    n, p = th.shape
    cv, active, scale_var = _structure(th, cv, prior)
    base = th.mean(axis=0) if prior is None else prior[0].copy()
    if not active.any():
        z = np.zeros((p, p))
        return Fusion(base, z, z, z, n, active, spread, prior is not None, 0.0)
    sc = _scaled(th, cv, active, scale_var, prior)
    k = len(sc.a)
    T_raw, q_trace = _spread_raw(sc.z, sc.W, spread)
    T = _truncated(T_raw, k)
    M, g = _terms(sc.J, sc.h, T)
    lam = M.sum(axis=0) + (0.0 if sc.J0 is None else sc.J0)
    return _fusion(sc, lam, g.sum(axis=0), T, p, base, n, spread, q_trace, active)


def _checked(
    thetas: ArrayLike,
    covs: ArrayLike,
    prior_theta: ArrayLike | None,
    prior_cov: ArrayLike | None,
    spread: str,
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
    """(thetas, covariances, common prior or None) of :func:`fuse_posteriors`, checked."""
    if spread not in SPREAD_METHODS:
        raise InputError(f"unknown spread method {spread!r} (use one of {', '.join(SPREAD_METHODS)})")
    th, cv = _check_stack(thetas, covs)
    if prior_theta is None or prior_cov is None:
        return th, cv, None
    t0, c0 = _check_stack(
        np.asarray(prior_theta, dtype=float)[None, :], np.asarray(prior_cov, dtype=float)[None]
    )
    if t0.shape[1] != th.shape[1]:
        raise FleetError(f"prior has {t0.shape[1]} parameters, the posteriors {th.shape[1]}")
    return th, cv, (t0[0], _sym(c0[0]))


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


# -- leave one out in O(N) ----------------------------------------------------------------------
def _contract(K: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``sum_j A_j X_i A_j`` for every matrix ``X_i`` of an (m, k, k) stack, ``K`` = ``sum_j A_j (x) A_j``
    (from :func:`_kron_sum`)."""
    k = X.shape[-1]
    return (X.reshape(len(X), k * k) @ K).reshape(len(X), k, k)


def _kron_sum(A: np.ndarray) -> np.ndarray:
    """The (k^2, k^2) matrix K with ``vec(sum_j A_j X A_j) = vec(X) K`` for symmetric A_j (row-major vec)."""
    n, k, _ = A.shape
    # (sum_j A_j X A_j)_ab = sum_cd X_cd (A_j)_ca (A_j)_db: K[(c, d), (a, b)] = sum_j (A_j)_ca (A_j)_db
    return np.einsum("jca,jdb->cdab", A, A, optimize=True).reshape(k * k, k * k)


def _loo_spreads(z: np.ndarray, W: np.ndarray, method: str) -> tuple[np.ndarray | None, np.ndarray]:
    """The raw spread of the fleet without vehicle i, for every i, by subtracting i from sums over
    the fleet (O(n)): an (n, k, k) stack (None for ``"none"``) and the heterogeneity indicators (n,).

    Sums are taken around the whole fleet's fixed-effect mean m, so the leave-one-out means m_-i
    differ from it by one vehicle's pull and nothing large cancels.
    """
    n, k = z.shape
    S = W.sum(axis=0)
    b = np.einsum("nij,nj->i", W, z)
    m = _inv_cov(S) @ b
    Si = S - W  # (n, k, k): information of the fleet without i
    Si_inv = _inv_cov_stack(Si)
    Wz = np.einsum("nij,nj->ni", W, z)
    delta = np.einsum("nij,nj->ni", Si_inv, b - Wz) - m  # m_-i - m
    u = z - m
    Wu = np.einsum("nij,nj->ni", W, u)
    # Q_-i = sum_{j != i} W_j (u_j - delta_i)(u_j - delta_i)^T, expanded into sums over all j minus j = i
    R3 = np.einsum("nac,nb->acb", W, u, optimize=True)  # sum_j W_j (x) u_j
    Q = (
        (Wu.T @ u)[None]
        - Wu[:, :, None] * u[:, None, :]
        - (Wu.sum(axis=0) - Wu)[:, :, None] * delta[:, None, :]
        - (np.einsum("acb,nc->nab", R3, delta, optimize=True) - np.einsum("nac,nc,nb->nab", W, delta, u))
        + np.einsum("nij,nj,nk->nik", Si, delta, delta)
    )
    q_trace = np.trace(Q, axis1=1, axis2=2) - (n - 2) * k
    if method == "none":
        return None, q_trace
    if method == "empirical":
        us = u.sum(axis=0)
        T = (
            (u.T @ u)[None]
            - u[:, :, None] * u[:, None, :]
            - (us - u)[:, :, None] * delta[:, None, :]
            - delta[:, :, None] * (us - u)[:, None, :]
            + (n - 1) * delta[:, :, None] * delta[:, None, :]
        )
        return T / (n - 2), q_trace
    # B_-i = S_-i - sum_{j != i} W_j S_-i^-1 W_j
    B = Si - (_contract(_kron_sum(W), Si_inv) - W @ Si_inv @ W)
    rhs = Q - (n - 2) * np.eye(k)
    try:
        return np.linalg.solve(B, rhs), q_trace
    except np.linalg.LinAlgError:  # a singular B somewhere: each on its own, least squares where needed
        return np.stack([_solve_spread(Bi, ri) for Bi, ri in zip(B, rhs)]), q_trace


def _loo_medians(x: np.ndarray) -> np.ndarray:
    """(n, p): the median over the rows of ``x`` without row i, for every i (``np.median``'s convention)."""
    n = len(x)
    order = np.argsort(x, axis=0, kind="stable")
    xs = np.take_along_axis(x, order, axis=0)
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.arange(n)[:, None].repeat(x.shape[1], axis=1), axis=0)
    m = n - 1  # the rows left; position q of them is xs[q] below the removed rank, xs[q + 1] from it on
    lo, hi = (m - 1) // 2, m // 2
    cols = np.arange(x.shape[1])[None, :]
    at_lo = xs[lo + (rank <= lo), cols]
    at_hi = xs[hi + (rank <= hi), cols]
    return 0.5 * (at_lo + at_hi)


def _factor_buckets(sc: _Scaled) -> list[tuple[np.ndarray, np.ndarray]]:
    """The vehicles' data information as ``J_j = V_j V_j^T``, ``h_j = V_j y_j``, grouped by rank q:
    a list of (V (m, k, q), y (m, q)), vehicles without data information left out."""
    if sc.J0 is None:  # J_j = W_j, h_j = W_j z_j
        w, u = np.linalg.eigh(sc.W)
        V = u * np.sqrt(np.maximum(w, 0.0))[:, None, :]
        y = np.einsum("nkq,nk->nq", V, sc.z)
    else:  # the positive part of W_j - J0, as in _scaled
        w, u = np.linalg.eigh(_sym_stack(sc.W - sc.J0))
        pos = w > 0.0
        root = np.sqrt(np.where(pos, w, 0.0))
        V = u * root[:, None, :]
        y = np.where(pos, np.einsum("nkq,nk->nq", u, sc.h) / np.where(pos, root, 1.0), 0.0)
    keep = np.any(V != 0.0, axis=1)  # (n, k): the columns that carry information
    rank = keep.sum(axis=1)
    out = []
    for q in np.unique(rank[rank > 0]):
        idx = np.flatnonzero(rank == q)
        order = np.argsort(~keep[idx], axis=1, kind="stable")[:, :q]  # the kept columns first
        Vq = np.take_along_axis(V[idx], order[:, None, :], axis=2)
        out.append((Vq, np.take_along_axis(y[idx], order, axis=1)))
    return out


def _factor_terms(V: np.ndarray, y: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sums over vehicles of :func:`_terms` from their factors (:func:`_factor_buckets`):
    ``(I + V V^T T)^-1 V V^T = V (I + V^T T V)^-1 V^T``, q x q systems instead of k x k."""
    Vt = np.swapaxes(V, 1, 2)
    C = np.eye(V.shape[2]) + Vt @ T @ V
    R = np.linalg.solve(C, np.concatenate([Vt, y[:, :, None]], axis=2))
    k = V.shape[1]
    lam = np.einsum("nkq,nqm->km", V, R[:, :, :k], optimize=True)
    return _sym(lam), np.einsum("nkq,nq->k", V, R[:, :, k])


def _prior_keys(posts: list[VehiclePosterior], regime: str) -> list[bytes | None]:
    """A key per vehicle that is equal exactly when two vehicles started from the same prior."""
    out: list[bytes | None] = []
    for p in posts:
        if p.prior_theta is None or p.prior_cov is None:
            out.append(None)
        else:
            out.append(p.prior_theta[regime].tobytes() + p.prior_cov[regime].tobytes())
    return out


def _loo_common_prior_changes(keys: list[bytes | None], shared: bool) -> np.ndarray:
    """(n,) bool: whether the vehicles without i share a prior although the whole fleet does not."""
    n = len(keys)
    if shared:
        return np.zeros(n, dtype=bool)
    counts: dict[bytes | None, int] = {}
    for key in keys:
        counts[key] = counts.get(key, 0) + 1
    if len(counts) != 2:
        return np.zeros(n, dtype=bool)
    return np.array(
        [counts[key] == 1 and any(c == n - 1 and o is not None for o, c in counts.items()) for key in keys]
    )


def leave_one_out_fusions(
    posteriors: list[VehiclePosterior], regime: str, spread: str = "dl", common_prior: bool = True
) -> list[Fusion]:
    """For every vehicle, the fleet fused without it, in O(n) (n >= 3 vehicles).

    What every leave-one-out fusion shares is summed once over the fleet and vehicle i's part
    subtracted (rank-k downdates of k x k sums, and sums of ``W_j (x) W_j`` for the
    DerSimonian-Laird B): the fixed-effect mean, Q, B and so the spread ``T_-i`` are those of
    ``fuse_posteriors`` over the other n - 1 vehicles (up to rounding).  The others' weights in the
    mean and its covariance are their random-effects weights in the whole fleet,
    ``(I + J_j T)^-1 J_j``, i.e. their weights in the fleet prior: with ``T_-i`` there they would
    depend on i non-linearly and cost O(n) for each i, O(n^2) in all (27 s for 400 vehicles, over
    10 min for 3,000).  With ``spread="none"``, or where ``T_-i`` equals T, this is exactly the old
    fusion of the others; otherwise the weights differ by the relative change of T that one vehicle
    makes (``tests/test_fleet.py`` compares both).  A vehicle whose removal changes which
    sub-parameters are free, or makes the others share a prior, is fused the old way (O(n), rare).

    Parameters
    ----------
    posteriors : the vehicles of the regime (all of them fused).
    regime : ``"main"`` or ``"tail"``.
    spread : ``"dl"``, ``"empirical"`` or ``"none"``.
    common_prior : count the vehicles' shared prior once (when they share one).

    Returns
    -------
    list of Fusion
        In the order of ``posteriors``.
    """
    posts = _posts(posteriors)
    n = len(posts)
    if n < 3:
        raise FleetError(f"leave-one-out fusion needs at least 3 vehicles, got {n}")
    prior = _common_prior(posts, regime) if common_prior else None
    th, cv, prior = _checked(
        np.stack([p.theta[regime] for p in posts]),
        np.stack([p.cov[regime] for p in posts]),
        None if prior is None else prior[0],
        None if prior is None else prior[1],
        spread,
    )
    cv, active, scale_var = _structure(th, cv, prior)
    diag = np.diagonal(cv, axis1=1, axis2=2)
    zero = diag <= 0.0
    loo_scale = _loo_medians(diag) if prior is None else np.broadcast_to(scale_var, diag.shape)
    loo_active = (zero.sum(axis=0)[None, :] - zero == 0) & (loo_scale > 0.0)
    old_way = np.any(loo_active != active[None, :], axis=1) | ~active.any()
    if common_prior:
        old_way |= _loo_common_prior_changes(_prior_keys(posts, regime), prior is not None)
    out: list[Fusion] = []
    if active.any():
        out = _loo_downdated(th, cv, active, scale_var, loo_scale, prior, spread)
    return [
        _fuse_regime(posts[:i] + posts[i + 1 :], regime, spread, common_prior) if old_way[i] else out[i]
        for i in range(n)
    ]


def _loo_downdated(
    th: np.ndarray,
    cv: np.ndarray,
    active: np.ndarray,
    scale_var: np.ndarray,
    loo_scale: np.ndarray,
    prior: tuple | None,
    spread: str,
) -> list[Fusion]:
    """The leave-one-out fusions of :func:`leave_one_out_fusions` by downdating the fleet's sums."""
    n, p = th.shape
    sc = _scaled(th, cv, active, scale_var, prior)
    k = len(sc.a)
    T = _truncated(_spread_raw(sc.z, sc.W, spread)[0], k)
    loo_raw, q_trace = _loo_spreads(sc.z, sc.W, spread)
    if loo_raw is None:
        T_loo = np.zeros((n, k, k))
    else:  # truncated in each subset's own units (without a common prior the median scale moves)
        D = sc.s[None, :] / np.sqrt(loo_scale[:, sc.a])
        DD = D[:, :, None] * D[:, None, :]
        w, u = np.linalg.eigh(_sym_stack(loo_raw * DD))
        up = u * (w > 0.0)[:, None, :]
        T_loo = _sym_stack((up * w[:, None, :]) @ np.swapaxes(up, 1, 2)) / DD
    J0 = 0.0 if sc.J0 is None else sc.J0
    M, g = _terms(sc.J, sc.h, T)
    lam, eta = J0 + M.sum(axis=0) - M, g.sum(axis=0) - g
    moved = np.flatnonzero(np.any(T_loo != T[None], axis=(1, 2)))
    if len(moved):
        buckets = _factor_buckets(sc)
        for i in moved:  # the others' weights under their own spread: (I + J_j T_-i)^-1 for all j, less i's
            Mi, gi = _terms(sc.J[i : i + 1], sc.h[i : i + 1], T_loo[i])
            lam[i], eta[i] = J0 - Mi[0], -gi[0]
            for V, y in buckets:
                dl, de = _factor_terms(V, y, T_loo[i])
                lam[i] += dl
                eta[i] += de
    base = (th.sum(axis=0)[None] - th) / (n - 1) if prior is None else np.broadcast_to(prior[0], th.shape)
    return [
        _fusion(sc, lam[i], eta[i], T_loo[i], p, base[i], n - 1, spread, float(q_trace[i]), active)
        for i in range(n)
    ]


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
    base_model : model whose settings (unit distance, wind switch, tail basis, vehicle, ranges,
        plant, metadata) the result inherits and whose regime is kept where no vehicle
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
            # the car the sub-parameters describe: its drivetrain, ranges, plant, air density law
            "vehicle": base_model.vehicle,
            "ranges": base_model.ranges,
            "plant": base_model.plant,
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
        loo = leave_one_out and len(sel) >= 3
        refs = (
            leave_one_out_fusions(sel, r, spread, common_prior)
            if loo
            else [_fuse_regime(sel, r, spread, common_prior)] * len(sel)
        )
        found = [mahalanobis2(p.theta[r], p.cov[r], ref) for p, ref in zip(sel, refs)]
        dfs = np.array([int(ref.active.sum()) for ref in refs])
        d2s = np.array([d2 for d2, _ in found])
        thrs = chi2.ppf(1.0 - alpha, dfs)  # one call each for the whole regime (scipy: ~1 ms a call)
        pvs = np.where(np.isfinite(d2s), chi2.sf(np.where(np.isfinite(d2s), d2s, 0.0), dfs), 0.0)
        for p, (d2, z), df, thr, pv in zip(sel, found, dfs, thrs, pvs):
            order = np.argsort(-np.abs(z))[: max(int(top_k), 0)]
            top = tuple((PARAM_NAMES[j], float(z[j])) for j in order if z[j] != 0.0)
            rows.append(
                OutlierRow(p.vehicle, r, d2, int(df), float(pv), float(thr), bool(d2 > thr), loo, top)
            )
    return rows
