"""Stochastic Kriging of one environment set, paper Section IV.B (eq 6, 17-20).

Model of the observed outputs ``y`` at speeds ``x`` (eq 6, 19)::

    y = F beta + z + eps,   Cov(y) = R = tau^2 Corr + gamma^2 I,
    Corr(j, k) = exp(-sigma |x_j - x_k|^2)                       (eq 18)

with the regression basis f(x) = [1/x, 1, x, x^2] (eq 17: the cubic wind term
is removed from ``y`` beforehand).  Writing ``R = tau^2 (Corr + eta I)`` with
the noise ratio ``eta = gamma^2 / tau^2``, the log-likelihood (eq 20) is
maximised with

* ``beta`` by generalised least squares for given (sigma, eta),
* ``tau^2`` profiled out in closed form, ``tau^2 = r^T K^-1 r / n``,
* (sigma, eta) by a bounded search of the profile likelihood.

Why hand-written: no Python package fits a custom regression basis together
with a nugget MLE (pydacefit fixes the jitter; SMT's KRG only offers
constant/linear/quadratic trends; scikit-learn's GPR has no mean function).

Speed: for a fixed sigma, ``Corr = Q diag(lam) Q^T`` (one symmetric
eigen-decomposition), after which ``K^-1``, ``log det K`` and the GLS for *every*
eta cost O(n) each -- so the eta search is a vectorised grid plus a parabolic
refinement, and only the 1-D sigma search needs eigen-decompositions (a coarse
grid, then successive parabolic interpolation).  Everything is batched over environment sets.

The fit runs with one BLAS thread (threadpoolctl, for the call only): its
linear algebra is many small (50 x 50) batched problems, which a threaded
OpenBLAS makes about 2x slower at every batch size on a 2-core machine
(``benchmarks/bench_kriging.py``).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import InputError

LOG_SIGMA_BOUNDS = (np.log(1e-1), np.log(1e4))
"""Search range of sigma for speeds scaled to [0, 1] over the set's span."""
LOG_ETA_BOUNDS = (np.log(1e-8), np.log(1e4))
"""Search range of the noise ratio eta = gamma^2 / tau^2."""

_N_SIGMA_GRID = 6
_N_PARABOLIC = 3
_ETA_GRID = np.linspace(*LOG_ETA_BOUNDS, 19)


@dataclass(frozen=True)
class KrigingFit:
    """Result of a stochastic Kriging fit (one environment set).

    Attributes
    ----------
    beta : (4,) coefficients of [1/x, 1, x, x^2]
    beta_cov : (4, 4) GLS covariance tau^2 (F^T K^-1 F)^-1 of beta
    tau2 : process (extrinsic) variance tau^2
    gamma2 : intrinsic noise variance gamma^2 = eta tau^2
    sigma : correlation parameter of eq (18), in 1/(unit of x)^2
    loglik : maximised log-likelihood (eq 20)
    """

    beta: np.ndarray
    beta_cov: np.ndarray
    tau2: float
    gamma2: float
    sigma: float
    loglik: float


def basis(x: ArrayLike) -> np.ndarray:
    """f(x) = [1/x, 1, x, x^2] of eq (17), shape (..., 4)."""
    x = np.asarray(x, dtype=float)
    return np.stack([1.0 / x, np.ones_like(x), x, x * x], axis=-1)


def _check(x: np.ndarray, y: np.ndarray) -> None:
    if x.ndim != 2 or y.shape != x.shape:
        raise InputError(f"x and y must both have shape (n_sets, n_points); got {x.shape} and {y.shape}")
    if x.shape[1] < 6:
        raise InputError(
            f"need at least 6 points per set for 4 coefficients and 2 hyper-parameters, got {x.shape[1]}"
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise InputError("x and y must be finite")
    if np.any(x <= 0):
        raise InputError("speeds must be > 0 (the basis has 1/x)")
    span = x.max(axis=1) - x.min(axis=1)
    if np.any(span <= 0):
        raise InputError("each set needs at least two distinct speeds")


class _Batch:
    """Pre-computed, scaled quantities for a batch of sets."""

    def __init__(self, x: np.ndarray, y: np.ndarray) -> None:
        self.n = x.shape[1]
        lo = x.min(axis=1, keepdims=True)
        self.span = x.max(axis=1, keepdims=True) - lo
        u = (x - lo) / self.span
        self.d2 = (u[:, :, None] - u[:, None, :]) ** 2  # (S, n, n)
        # Basis in x / s (s = set's max speed) for conditioning; beta mapped back later.
        self.s = x.max(axis=1)
        self.f = basis(x / self.s[:, None])  # (S, n, 4)
        self.yscale = np.maximum(np.sqrt(np.mean(y * y, axis=1)), 1e-300)
        self.y = y / self.yscale[:, None]

    def eig(self, log_sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        corr = np.exp(-np.exp(log_sigma)[:, None, None] * self.d2)
        lam, q = np.linalg.eigh(corr)
        lam = np.maximum(lam, 0.0)
        qt = np.swapaxes(q, 1, 2)
        return lam, qt @ self.f, np.einsum("sij,sj->si", qt, self.y)

    def profile(
        self, lam: np.ndarray, ft: np.ndarray, yt: np.ndarray, log_eta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """-2 log L (up to n log 2pi + n) for each set and eta; log_eta shape (S, G)."""
        d = lam[:, None, :] + np.exp(log_eta)[:, :, None]  # (S, G, n) eigenvalues of K
        w = 1.0 / d
        ftw = ft[:, None, :, :] * w[..., None]  # (S, G, n, 4)
        a = np.swapaxes(ftw, -1, -2) @ ft[:, None, :, :]
        b = np.swapaxes(ftw, -1, -2) @ yt[:, None, :, None]
        beta = np.linalg.solve(a, b)[..., 0]
        r = yt[:, None, :] - (ft[:, None, :, :] @ beta[..., None])[..., 0]
        q = np.sum(w * r * r, axis=2)
        tau2 = np.maximum(q / self.n, 1e-24)
        nll = self.n * np.log(tau2) + np.sum(np.log(d), axis=2)
        return nll, beta, tau2, a

    def best_eta(self, log_sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Profile over eta for each set's sigma: returns (nll, log_eta)."""
        lam, ft, yt = self.eig(log_sigma)
        s = lam.shape[0]
        grid = np.broadcast_to(_ETA_GRID, (s, _ETA_GRID.size))
        nll, *_ = self.profile(lam, ft, yt, grid)
        i = np.clip(np.argmin(nll, axis=1), 1, _ETA_GRID.size - 2)
        rows = np.arange(s)
        y0, y1, y2 = nll[rows, i - 1], nll[rows, i], nll[rows, i + 1]
        h = _ETA_GRID[1] - _ETA_GRID[0]
        denom = y0 - 2.0 * y1 + y2
        shift = np.where(denom > 0, 0.5 * (y0 - y2) / np.where(denom > 0, denom, 1.0), 0.0)
        le = np.clip(_ETA_GRID[i] + np.clip(shift, -1.0, 1.0) * h, *LOG_ETA_BOUNDS)
        cand = np.stack([le, _ETA_GRID[np.argmin(nll, axis=1)]], axis=1)
        nll2, *_ = self.profile(lam, ft, yt, cand)
        j = np.argmin(nll2, axis=1)
        return nll2[rows, j], cand[rows, j]


_BLAS: list = []


def _one_blas_thread():
    """A context with one BLAS thread (restored afterwards); a no-op without threadpoolctl."""
    if not _BLAS:
        try:
            from threadpoolctl import ThreadpoolController

            _BLAS.append(ThreadpoolController())
        except Exception:  # noqa: BLE001 - not installed or no BLAS found: run as is
            _BLAS.append(None)
    ctl = _BLAS[0]
    return ctl.limit(limits=1, user_api="blas") if ctl is not None else contextlib.nullcontext()


def fit_kriging_batch(x: ArrayLike, y: ArrayLike) -> list[KrigingFit]:
    """Fit one stochastic Kriging model per row of ``x``/``y`` (n_sets, n_points)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    _check(x, y)
    with _one_blas_thread():
        return _fit_batch(x, y)


def _fit_batch(x: np.ndarray, y: np.ndarray) -> list[KrigingFit]:
    bt = _Batch(x, y)
    n_sets = x.shape[0]
    rows = np.arange(n_sets)
    # 1) coarse grid over log sigma (eta profiled at each point)
    grid = np.linspace(*LOG_SIGMA_BOUNDS, _N_SIGMA_GRID)
    nll_grid = np.empty((n_sets, grid.size))
    le_grid = np.empty((n_sets, grid.size))
    for k, ls in enumerate(grid):
        nll_grid[:, k], le_grid[:, k] = bt.best_eta(np.full(n_sets, ls))
    i = np.clip(np.argmin(nll_grid, axis=1), 1, grid.size - 2)
    # three bracketing points per set, refined by successive parabolic steps
    px = np.stack([grid[i - 1], grid[i], grid[i + 1]], axis=1)
    py = np.stack([nll_grid[rows, i - 1], nll_grid[rows, i], nll_grid[rows, i + 1]], axis=1)
    pe = np.stack([le_grid[rows, i - 1], le_grid[rows, i], le_grid[rows, i + 1]], axis=1)
    for _ in range(_N_PARABOLIC):
        order = np.argsort(py, axis=1)
        px = np.take_along_axis(px, order, axis=1)
        py = np.take_along_axis(py, order, axis=1)
        pe = np.take_along_axis(pe, order, axis=1)
        x0, x1, x2 = px[:, 0], px[:, 1], px[:, 2]
        y0, y1, y2 = py[:, 0], py[:, 1], py[:, 2]
        num = (x0 - x1) ** 2 * (y0 - y2) - (x0 - x2) ** 2 * (y0 - y1)
        den = (x0 - x1) * (y0 - y2) - (x0 - x2) * (y0 - y1)
        ok = np.abs(den) > 1e-12
        step = np.where(ok, 0.5 * num / np.where(ok, den, 1.0), 0.0)
        lo, hi = px.min(axis=1), px.max(axis=1)
        cand = np.clip(x0 - step, lo, hi)
        # avoid re-evaluating an existing point: fall back to the midpoint of the wider side
        near = np.min(np.abs(px - cand[:, None]), axis=1) < 1e-3 * (hi - lo + 1e-12)
        mid_side = np.where(np.abs(x1 - x0) > np.abs(x2 - x0), 0.5 * (x0 + x1), 0.5 * (x0 + x2))
        cand = np.where(near, mid_side, cand)
        fc, ec = bt.best_eta(cand)
        px[:, 2], py[:, 2], pe[:, 2] = cand, fc, ec  # replace the worst point
    j = np.argmin(py, axis=1)
    best_ls, best_le = px[rows, j], pe[rows, j]
    # 3) final quantities at the optimum
    lam, ft, yt = bt.eig(best_ls)
    nll, beta_u, tau2_u, a = bt.profile(lam, ft, yt, best_le[:, None])
    nll, beta_u, tau2_u, a = nll[:, 0], beta_u[:, 0], tau2_u[:, 0], a[:, 0]
    cov_u = tau2_u[:, None, None] * np.linalg.inv(a)
    # map back: basis in u = x/s -> beta_x = beta_u * [s, 1, 1/s, 1/s^2]; y scale
    m = np.stack([bt.s, np.ones(n_sets), 1.0 / bt.s, 1.0 / bt.s**2], axis=1) * bt.yscale[:, None]
    beta = beta_u * m
    cov = cov_u * m[:, :, None] * m[:, None, :]
    ys2 = bt.yscale**2
    tau2 = tau2_u * ys2
    gamma2 = tau2 * np.exp(best_le)
    sigma = np.exp(best_ls) / bt.span[:, 0] ** 2
    n = bt.n
    loglik = -0.5 * (nll + n * np.log(2.0 * np.pi) + n) - n * np.log(bt.yscale)
    return [
        KrigingFit(
            beta[k],
            0.5 * (cov[k] + cov[k].T),
            float(tau2[k]),
            float(gamma2[k]),
            float(sigma[k]),
            float(loglik[k]),
        )
        for k in range(n_sets)
    ]


def fit_kriging(x: ArrayLike, y: ArrayLike) -> KrigingFit:
    """Fit the stochastic Kriging model of eq (6)/(19) to one environment set."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim != 1 or y.shape != x.shape:
        raise InputError(f"x and y must be 1-D arrays of equal length; got {x.shape} and {y.shape}")
    return fit_kriging_batch(x[None, :], y[None, :])[0]


def predict_mean(fit: KrigingFit, x: ArrayLike) -> np.ndarray:
    """Regression part f(x)^T beta (the paper sets z(x) = 0 when predicting)."""
    return basis(x) @ fit.beta
