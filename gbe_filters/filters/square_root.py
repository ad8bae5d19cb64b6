"""The square-root estimator core shared by RLS and the Kalman filters (paper Section IV.A).

:class:`SquareRootEstimator` implements the :class:`~gbe_filters.filters.protocol.Estimator`
protocol for ``y = phi^T theta + noise``; :class:`~gbe_filters.filters.rls.RLS`
and :class:`~gbe_filters.filters.kalman.KalmanEstimator` add their update
step (eq 14-16, and its Kalman equivalents).  Beyond the protocol it offers
``update_batch`` (information form, fleet logs and offline replays), counters
of accepted, rejected, saturated and variance-bounded updates, and exact
``state_dict`` / ``from_state_dict``.

Numerics (documented choices)
-----------------------------
*Internal scaling.*  The 21 sub-parameters span eight orders of magnitude
(``b_m1_1`` ~ 8.5e5, ``b_m1_6`` ~ 1e-2) and so do the regressor entries
(``T^5/v`` up to ~6e7, ``m`` ~ 1e3).  Each sub-parameter j is measured in
units of its prior standard deviation ``s_j = sqrt(P0_jj)``:
``theta_s = theta / s``, ``phi_s = phi * s``, ``P_s = P / (s s^T)`` (``P0_s`` is
the prior *correlation* matrix, unit diagonal).  Every step that is not
invariant to this scaling -- Cholesky factorisations, inversions of the
information form, the variance bound -- works on ``P_s``; the public
``theta`` and ``P`` are in paper units.

*Square-root (Potter) form.*  The covariance is kept as a factor,
``P_s = S_s S_s^T``, updated by Potter's square-root measurement update.  ``P``
is therefore symmetric and positive semi-definite *by construction* (no
symmetrisation or Joseph form needed) and numerically conditioned like
``sqrt(P)``; the update factor ``I - gamma f f^T / D`` has determinant
``sqrt(lambda r / D) > 0``, so the rank -- positive definiteness on the free
sub-parameters -- is preserved.  An update whose ``lambda r / D`` falls below
``1e-28`` (a measurement so precise relative to the prior that the factor
would become numerically singular) is rejected and counted.  The Potter step
is invariant to a row scaling of the factor (row j of every quantity is
multiplied by ``s_j``), so the factor is stored row-scaled,
``S = diag(s) S_s`` with ``P = S S^T``, next to ``theta`` in one array
``M = [S | theta]``; the hot path then needs no per-update unit conversion.

The uniform part of the forgetting is kept as a scalar,
``P = kappa^2 S S^T`` (``kappa`` grows by ``lambda^-1/2`` per update and is
folded back into ``S`` whenever the variance bound may bite or ``kappa``
grows large), so an RLS update costs two matrix-vector products and one BLAS
rank-1 update of ``M`` (``dger``), about 3x faster than filterpy's
predict+update (``benchmarks/bench_estimators.py``).

*Anti wind-up: per-parameter variance bound.*  With lambda < 1 and poorly
exciting data (constant speed and environment), plain RLS inflates ``P`` by
``1/lambda`` per update in every direction the data do not reach, without
limit.  We bound each sub-parameter's variance by ``var_bound`` times its
prior variance: the forgetting (and, for the Kalman filter, the process noise)
of sub-parameter j is reduced -- row j of the factor is scaled by
``d_j in [1, lambda^-1/2]`` -- just enough that ``P_jj`` stays within the
bound.  This keeps ``P = D (P^+/lambda) D`` positive definite, never shrinks
``P`` below the no-forgetting value, leaves well-excited directions
(where ``P`` is small) with the full forgetting of the paper, and bounds every
entry (``|P_ij| <= sqrt(P_ii P_jj)``).  It does not bind on exciting data, where
the estimators equal textbook RLS / Kalman exactly.

*Saturation (paper).*  Each sub-parameter stays within
``theta_ref * (1 +- saturation)`` (``theta_ref`` = the prior value); the
result says when it bit.  By default (``saturation_mode="project"``) a
violating sub-parameter is set to its bound and the correlated ones are moved
to their conditional mean given it (estimate projection in the metric of
``P``), so the estimate stays consistent with the data; plain per-component
clipping (``"clip"``) leaves the others where they were, which biases them
when sub-parameters are strongly correlated (it made RLS erratic on the
``ageing`` scenario).  A sub-parameter whose prior is 0 is pinned at 0 while
saturation is on.

*Rejection.*  NaN/inf in ``phi``, ``y`` or ``noise_var``, a non-positive
``noise_var``, or an update that would make the factor singular or ``theta``
non-finite is rejected: the state is not touched, the reason is counted.

*Fixed sub-parameters.*  A sub-parameter with zero prior variance, or listed in
``fixed``, is held at its prior value (its row and column of the factor are 0).
In the main wind regime ``b3_1`` is fixed this way: its regressor entry
``(v+w)^3`` is 0 there, so it is never excited.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import blas, lapack

from gbe_filters.checks import number, optional_number
from gbe_filters.errors import EstimatorStateError, InputError
from gbe_filters.filters.protocol import (
    REJECT_REASONS,
    BatchResult,
    UpdateResult,
    as_regressor,
    floats,
    measurement_variance,
)
from gbe_filters.filters.settings import DEFAULT_VAR_BOUND, check_saturation

MIN_Q2 = 1e-28
"""Smallest admissible ``lambda r / D`` of an update (see the module docstring)."""

STATE_VERSION = 1
_dger = blas.dger

SATURATION_MODES = ("project", "clip")


def _as_matrix(a: ArrayLike, n: int, name: str) -> np.ndarray:
    try:
        m = np.array(a, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: not numeric") from None
    if m.shape != (n, n):
        raise InputError(f"{name}: expected shape ({n}, {n}), got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise InputError(f"{name}: contains NaN or inf")
    return m


def _as_vector(a: ArrayLike, n: int | None, name: str) -> np.ndarray:
    try:
        v = np.array(a, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: not numeric") from None
    if v.ndim != 1 or (n is not None and v.shape[0] != n):
        raise InputError(f"{name}: expected a 1-D array of length {n}, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise InputError(f"{name}: contains NaN or inf")
    return v


def _check_lambda(forgetting: float) -> float:
    return number(forgetting, "forgetting", lo=0.0, hi=1.0, lo_open=True)


def _check_var_bound(var_bound: float | None) -> float | None:
    return optional_number(var_bound, "var_bound", lo=1.0, must=">= 1 (a multiple of the prior variance)")


def cholesky_lower(a: np.ndarray) -> np.ndarray | None:
    """Lower Cholesky factor of a symmetric matrix, or None if not positive definite."""
    c, info = lapack.dpotrf(a, lower=1, clean=1, overwrite_a=0)
    return c if info == 0 else None


class SquareRootEstimator:
    """Base class: square-root estimator of ``y = phi^T theta + noise``.

    Parameters
    ----------
    theta0 : array (n,)
        Prior estimate (paper units).
    P0 : array (n, n)
        Prior covariance; must be symmetric positive definite on the
        sub-parameters that are not fixed.
    forgetting : float
        lambda in (0, 1].
    saturation : float or None
        Each sub-parameter stays within ``theta0 * (1 +- saturation)``; None: off.
    var_bound : float or None
        Bound of each variance as a multiple of its prior variance (anti
        wind-up, see the module docstring); None: off.
    fixed : array of bool (n,) or sequence of int, optional
        Sub-parameters held at ``theta0``.  Those with ``P0_jj == 0`` are fixed too.
    saturation_mode : {"project", "clip"}
        How the saturation band is enforced (see the module docstring).
    """

    kind: ClassVar[str] = "base"

    def __init__(
        self,
        theta0: ArrayLike,
        P0: ArrayLike,
        forgetting: float = 1.0,
        saturation: float | None = None,
        var_bound: float | None = DEFAULT_VAR_BOUND,
        fixed: ArrayLike | None = None,
        saturation_mode: str = "project",
    ) -> None:
        th = _as_vector(theta0, None, "theta0")
        n = th.shape[0]
        p0 = _as_matrix(P0, n, "P0")
        if not np.allclose(p0, p0.T, rtol=1e-10, atol=0.0):
            raise InputError("P0 is not symmetric")
        self._n = n
        self._shape = (n,)
        self._set_forgetting(forgetting)
        saturation = check_saturation(saturation)
        var_bound = _check_var_bound(var_bound)
        fx = np.zeros(n, dtype=bool)
        if fixed is not None:
            f = np.asarray(fixed)
            if f.dtype == bool:
                if f.shape != (n,):
                    raise InputError(f"fixed: boolean mask must have shape ({n},)")
                fx |= f
            else:
                try:
                    fx[f.astype(int)] = True
                except (IndexError, ValueError, TypeError):
                    raise InputError("fixed: indices out of range or not integers") from None
        diag = np.diag(p0).copy()
        if np.any(diag < 0.0):
            raise InputError("P0 has a negative variance on its diagonal")
        fx |= diag == 0.0
        active = ~fx
        scale = np.where(active, np.sqrt(np.where(active, diag, 1.0)), 1.0)
        ps = p0 / np.outer(scale, scale)
        ps[fx, :] = 0.0
        ps[:, fx] = 0.0
        S = np.zeros((n, n))
        if active.any():
            L = cholesky_lower(np.ascontiguousarray(ps[np.ix_(active, active)]))
            if L is None:
                raise InputError("P0 is not positive definite on the sub-parameters that are not fixed")
            S[np.ix_(active, active)] = L
        self._scale = scale
        self._active = active
        self._theta_ref = th.copy()
        if saturation_mode not in SATURATION_MODES:
            raise InputError(f"saturation_mode must be one of {SATURATION_MODES}, got {saturation_mode!r}")
        self._sat_mode = saturation_mode
        self._saturation = saturation
        self._var_bound = var_bound
        self._pmax = math.inf if var_bound is None else var_bound
        # M = [diag(s) S_s | theta]: the factor is stored row-scaled, P = kappa^2 M_S M_S^T (see docs).
        self._M = np.column_stack([S * scale[:, None], th])
        self._smax = float(scale.max())
        self._kappa = 1.0
        self._mub = float(np.einsum("ij,ij->i", S, S).max(initial=0.0))
        self._set_band()
        self.n_updates = 0
        self.n_saturated = 0
        self.n_bounded = 0
        self.rejected_by: dict[str, int] = dict.fromkeys(REJECT_REASONS, 0)

    # -- configuration -------------------------------------------------------
    def _set_forgetting(self, forgetting: float) -> None:
        self._lam = _check_lambda(forgetting)
        self._inv_lam = 1.0 / self._lam
        self._inv_sqrt_lam = 1.0 / math.sqrt(self._lam)

    def _set_band(self) -> None:
        if self._saturation is None:
            self._lo = self._hi = self._mid = self._half = None
            return
        half = self._saturation * np.abs(self._theta_ref)
        self._lo = self._theta_ref - half
        self._hi = self._theta_ref + half
        self._mid = self._theta_ref.copy()
        self._half = half

    # -- public state --------------------------------------------------------
    @property
    def n_params(self) -> int:
        """Number of sub-parameters n."""
        return self._n

    @property
    def forgetting(self) -> float:
        """Forgetting factor lambda."""
        return self._lam

    @property
    def saturation(self) -> float | None:
        """Saturation fraction (None: off)."""
        return self._saturation

    @property
    def var_bound(self) -> float | None:
        """Variance bound as a multiple of the prior variance (None: off)."""
        return self._var_bound

    @property
    def theta(self) -> np.ndarray:
        """Current estimate, paper units (a copy)."""
        return self._M[:, self._n].copy()

    @property
    def P(self) -> np.ndarray:
        """Current covariance, paper units (a copy); rows/columns of fixed sub-parameters are 0."""
        S = self._M[:, : self._n]
        return (S @ S.T) * self._kappa**2

    @property
    def theta_ref(self) -> np.ndarray:
        """Prior value the saturation band is centred on (a copy)."""
        return self._theta_ref.copy()

    @property
    def fixed(self) -> np.ndarray:
        """Boolean mask of the sub-parameters held fixed (a copy)."""
        return ~self._active

    @property
    def prior_scale(self) -> np.ndarray:
        """Each sub-parameter's prior standard deviation (1 where fixed): the units the factor is kept in (a copy)."""
        return self._scale.copy()

    @property
    def n_rejected(self) -> int:
        """Total number of rejected updates."""
        return sum(self.rejected_by.values())

    def counters(self) -> dict[str, Any]:
        """Accepted / rejected (by reason) / saturated / bounded update counts."""
        return {
            "n_updates": self.n_updates,
            "n_rejected": self.n_rejected,
            "rejected_by": dict(self.rejected_by),
            "n_saturated": self.n_saturated,
            "n_bounded": self.n_bounded,
        }

    # -- prediction ----------------------------------------------------------
    def predict(self, phi: ArrayLike) -> tuple[Any, Any]:
        """Mean ``phi^T theta`` and variance ``phi^T P phi`` for one or many regressors.

        ``phi`` has shape (n,) or (..., n); the variance is that of the
        estimate (parameter uncertainty), without measurement noise.
        """
        ph = floats(phi, "phi")
        if ph.shape[-1:] != (self._n,):
            raise InputError(f"phi must have last dimension {self._n}, got shape {ph.shape}")
        fa = ph @ self._M
        mean = fa[..., self._n]
        f = fa[..., : self._n]
        var = np.einsum("...i,...i->...", f, f) * self._kappa**2
        if ph.ndim == 1:
            return float(mean), float(var)
        return mean, var

    def predict_mean(self, phi: np.ndarray) -> float:
        """``phi^T theta`` for one regressor (fast path of :meth:`predict`, no checks)."""
        return float(np.dot(phi, self._M[:, self._n]))

    # -- helpers for the update steps -----------------------------------------
    def _reject(self, reason: str, e: float = math.nan, var: float = math.nan) -> UpdateResult:
        self.rejected_by[reason] += 1
        return UpdateResult(False, e, var, False, 0, False, reason)

    def _regressor(self, phi: ArrayLike) -> np.ndarray:
        """Regressor as a float array (shape checked; NaN/inf are caught later)."""
        return as_regressor(phi, self._shape)

    def _forget(self, M: np.ndarray, kappa: float, mub: float) -> tuple[np.ndarray, float, float, bool]:
        """Forgetting ``P -> P / lambda`` with the per-parameter variance bound.

        The uniform part is kept as the scalar ``kappa`` (``P = kappa^2 S S^T``),
        so the common case costs nothing; ``mub`` is an upper bound of the
        largest variance, and only when it may exceed the bound (or grows
        large) are the exact variances computed and the factor rescaled row by
        row.  Returns (M, kappa, mub, bounded); M is a new array when changed.
        """
        if self._lam == 1.0:
            return M, kappa, mub, False
        mub2 = mub * self._inv_lam
        if mub2 <= self._pmax and mub2 < 1e200 and kappa < 1e100:
            return M, kappa * self._inv_sqrt_lam, mub2, False
        n = self._n
        S = M[:, :n] * kappa
        p = np.einsum("ij,ij->i", S, S) / self._scale**2  # variances in scaled units
        with np.errstate(divide="ignore"):
            d = np.sqrt(self._pmax / p)
        np.clip(d, 1.0, self._inv_sqrt_lam, out=d)
        bounded = bool(np.any((d < self._inv_sqrt_lam) & (p > 0.0)))
        M2 = M.copy()
        M2[:, :n] = S * d[:, None]
        return M2, 1.0, float((p * d * d).max()), bounded

    def _potter(
        self, M: np.ndarray, kappa: float, mub: float, ps: np.ndarray, y: float, r: float
    ) -> tuple[np.ndarray, float, float] | str:
        """Potter square-root measurement update of ``P = kappa^2 S S^T`` (``M = [S | theta]``).

        ``D = r + phi^T P phi`` (RLS passes ``r = lambda r_i``, eq 15).
        Returns (M updated in place, innovation e, D) or a rejection reason
        (M untouched).
        """
        n = self._n
        fa = np.dot(ps, M)  # [S^T phi_s, phi^T theta]
        e = y - float(fa[n])
        if not math.isfinite(e):  # NaN/inf anywhere in phi or y lands here (NaN*0 is NaN)
            return "nonfinite_input"
        k2 = kappa * kappa
        f = fa[:n]
        D = r + k2 * float(np.dot(f, f))
        if not math.isfinite(D):
            return "nonfinite_input"
        q2 = r / D
        if not q2 > MIN_Q2:
            return "ill_conditioned"
        # |step of theta_j| <= s_j sqrt(P_s,jj) |e| / sqrt(D) (Cauchy-Schwarz): keep it finite.
        if not abs(e) * math.sqrt(mub / D) * self._smax < 1e300:
            return "nonfinite_state"
        Sf = np.dot(M[:, :n], f)  # K = Sf * kappa^2 / D
        fa *= 1.0 / (1.0 + math.sqrt(q2))
        fa[n] = -e
        # M -= K [gamma f, -e]^T, i.e. S - gamma K f^T and theta + K e; one BLAS rank-1
        # update in place (nothing after this point can reject the update).
        M = _dger(-k2 / D, fa, Sf, a=M.T, overwrite_a=1).T
        return M, e, D

    def _saturate(self, M: np.ndarray) -> int:
        """Apply the saturation band to theta (column n of M, in place); number of parameters held.

        ``"project"``: the violating sub-parameters are set to their bound and
        the others moved to the conditional mean given that (estimate
        projection in the metric of P, growing the active set until no other
        bound is crossed), so the estimate stays consistent with the data seen;
        ``"clip"``: plain clipping, component by component.
        """
        if self._lo is None:
            return 0
        # _set_band() sets _lo, _hi, _mid and _half together
        assert self._hi is not None and self._mid is not None and self._half is not None
        n = self._n
        th = M[:, n]
        mid, half = self._mid, self._half
        J = np.abs(th - mid) > half
        nclip = int(np.count_nonzero(J))
        if not nclip:
            return 0
        if self._sat_mode == "project":
            cand = th.copy()
            S = M[:, :n]
            bound = np.where(cand > mid, self._hi, self._lo)
            for _ in range(n):
                idx = np.flatnonzero(J)
                SJ = S[idx]
                try:
                    mult = np.linalg.solve(SJ @ SJ.T, cand[idx] - bound[idx])
                except np.linalg.LinAlgError:
                    break
                new = cand - S @ (SJ.T @ mult)
                new[idx] = bound[idx]
                more = (np.abs(new - mid) > half) & ~J
                th[:] = new
                if not more.any():
                    break
                bound[more] = np.where(new[more] > mid[more], self._hi[more], self._lo[more])
                J |= more
            nclip = int(np.count_nonzero(J))
        np.clip(th, self._lo, self._hi, out=th)
        return nclip

    def _commit(self, M: np.ndarray, kappa: float, mub: float, bounded: bool) -> int:
        nclip = self._saturate(M)
        self._M = M
        self._kappa = kappa
        self._mub = mub
        self.n_updates += 1
        if nclip:
            self.n_saturated += 1
        if bounded:
            self.n_bounded += 1
        return nclip

    def _noise(self, noise_var: float | None) -> float | str:
        return measurement_variance(noise_var)

    # -- protocol --------------------------------------------------------------
    def update(self, phi: ArrayLike, y: float, noise_var: float | None = None) -> UpdateResult:
        """Absorb one measurement ``y = phi^T theta + noise`` (see subclasses)."""
        raise NotImplementedError

    def update_batch(self, Phi: ArrayLike, y: ArrayLike, noise_var: ArrayLike | None = None) -> BatchResult:
        """Absorb many measurements at once, information form.

        Equals ``len(y)`` sequential :meth:`update` calls (in exact arithmetic,
        saturation applied once at the end) while the variance bound does not
        bind: with ``Y = P^-1`` and ``b = Y theta``::

            Y_N = lambda^N Y_0 + sum_i lambda^(N-i) phi_i phi_i^T / r_i
            b_N = lambda^N b_0 + sum_i lambda^(N-i) phi_i y_i / r_i,   theta_N = Y_N^-1 b_N

        If forgetting over the batch would take a variance past the bound, the
        batch is absorbed without forgetting the information held before it
        (``lambda^N -> 1`` for ``Y_0``, ``b_0``), which keeps ``P_N <= P_0``.
        Rows with NaN/inf or a non-positive noise variance are skipped and
        counted.  Subclasses with process noise override this.
        """
        Phi, yv, r = self._batch_inputs(Phi, y, noise_var)
        # NaN/inf anywhere in a row propagates into its row sum (one BLAS pass).
        ok = np.isfinite(Phi @ np.ones(self._n)) & np.isfinite(yv) & np.isfinite(r) & (r > 0.0)
        n_bad = int(ok.size - np.count_nonzero(ok))
        if n_bad:
            self.rejected_by["nonfinite_input"] += n_bad
            Phi, yv, r = Phi[ok], yv[ok], r[ok]
        n = yv.shape[0]
        a = self._active
        if n == 0 or not a.any():
            return BatchResult(0, n_bad, False, 0, False)
        N = self._n
        sc = self._scale
        theta = self._M[:, N]
        Sa = self._M[np.ix_(a, np.append(a, False))] * (self._kappa / sc[a][:, None])  # scaled factor
        tha = theta[a] / sc[a]
        fixed = ~a
        y_eff = yv - Phi[:, fixed] @ theta[fixed] if fixed.any() else yv
        # Information of the data, exponentially weighted, accumulated in chunks
        # (all columns, fixed ones zeroed by their scale, active block taken at the end).
        lam = self._lam
        s_act = np.where(a, sc, 0.0)
        Yd = np.zeros((N, N))
        bd = np.zeros(N)
        chunk = 1 << 14
        for start in range(0, n, chunk):
            stop = min(n, start + chunk)
            m = stop - start
            w = 1.0 / r[start:stop]
            if lam != 1.0:
                w *= lam ** np.arange(m - 1, -1, -1, dtype=float)
                decay = lam**m
                Yd *= decay
                bd *= decay
            sw = np.sqrt(w)
            Z = Phi[start:stop] * s_act
            Z *= sw[:, None]
            Yd += Z.T @ Z
            bd += Z.T @ (y_eff[start:stop] * sw)
        Yd = Yd[np.ix_(a, a)]
        bd = bd[a]
        scale_a = sc[a]
        # Prior information from the current factor: Y0 = (S S^T)^-1 = S^-T S^-1.
        Sinv = np.linalg.inv(Sa)
        Y0 = Sinv.T @ Sinv
        b0 = Y0 @ tha
        bounded = False
        decay_all = lam**n
        res = self._solve_info(decay_all * Y0 + Yd, decay_all * b0 + bd)
        if res is None or (self._var_bound is not None and float(res[2].max()) > self._pmax):
            bounded = decay_all != 1.0
            res = self._solve_info(Y0 + Yd, b0 + bd)
        if res is None:
            self.rejected_by["not_spd"] += n
            return BatchResult(0, n_bad + n, False, 0, False)
        th_a, S_a, p_a = res
        M = np.zeros_like(self._M)
        M[np.ix_(a, np.append(a, False))] = S_a * scale_a[:, None]
        M[:, N] = theta
        M[a, N] = th_a * scale_a
        nclip = self._saturate(M)
        self._M, self._kappa, self._mub = M, 1.0, float(p_a.max())
        self.n_updates += n
        if nclip:
            self.n_saturated += 1
        if bounded:
            self.n_bounded += 1
        return BatchResult(n, n_bad, nclip > 0, nclip, bounded)

    def _batch_inputs(
        self, Phi: ArrayLike, y: ArrayLike, noise_var: ArrayLike | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        Phi = floats(Phi, "Phi")
        yv = floats(y, "y").reshape(-1)
        if Phi.ndim != 2 or Phi.shape[1] != self._n or Phi.shape[0] != yv.shape[0]:
            raise InputError(f"Phi must have shape (N, {self._n}) and y (N,); got {Phi.shape} and {yv.shape}")
        r = (
            np.ones_like(yv)
            if noise_var is None
            else np.broadcast_to(floats(noise_var, "noise_var"), yv.shape)
        )
        return Phi, yv, r

    @staticmethod
    def _solve_info(Y: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """theta = Y^-1 b and an upper factor S with S S^T = Y^-1 (None if Y is not SPD)."""
        Y = 0.5 * (Y + Y.T)
        L = cholesky_lower(Y)
        if L is None:
            return None
        Linv, info = lapack.dtrtri(L, lower=1)
        if info != 0:
            return None
        S = Linv.T  # (L^-T)(L^-1) = Y^-1
        th = S @ (Linv @ b)
        if not (np.all(np.isfinite(th)) and np.all(np.isfinite(S))):
            return None
        return th, S, np.einsum("ij,ij->i", S, S)

    # -- save / restore ----------------------------------------------------------
    def _config_dict(self) -> dict[str, Any]:
        return {}

    def state_dict(self) -> dict[str, Any]:
        """Complete state as plain JSON-serialisable Python objects.

        Floats keep full precision (Python's ``repr`` round-trips), so
        :meth:`from_state_dict` restores an estimator that continues
        bit-identically.
        """
        return {
            "kind": self.kind,
            "version": STATE_VERSION,
            "n": self._n,
            "forgetting": self._lam,
            "saturation": self._saturation,
            "saturation_mode": self._sat_mode,
            "var_bound": self._var_bound,
            "active": [bool(x) for x in self._active],
            "scale": self._scale.tolist(),
            "theta_ref": self._theta_ref.tolist(),
            "theta": self._M[:, self._n].tolist(),
            "factor": self._M[:, : self._n].tolist(),
            "kappa": self._kappa,
            "mub": self._mub,
            "config": self._config_dict(),
            "counters": {
                "n_updates": self.n_updates,
                "n_saturated": self.n_saturated,
                "n_bounded": self.n_bounded,
                "rejected_by": dict(self.rejected_by),
            },
        }

    @classmethod
    def from_state_dict(cls, d: Any) -> SquareRootEstimator:
        """Restore an estimator saved by :meth:`state_dict`.

        Called on :class:`SquareRootEstimator` it dispatches on ``d["kind"]``.  Raises
        :class:`~gbe_filters.errors.EstimatorStateError` on a malformed dict.
        """
        if not isinstance(d, dict):
            raise EstimatorStateError("estimator state is not a JSON object")
        kind = d.get("kind")
        if not isinstance(kind, str):
            raise EstimatorStateError(f"estimator state has no valid kind ({kind!r})")
        target = _subclass_of_kind(kind) if cls is SquareRootEstimator else cls
        if target is None or target.kind != kind:
            raise EstimatorStateError(f"estimator state of kind {kind!r} cannot be restored as {cls.kind!r}")
        if d.get("version") != STATE_VERSION:
            raise EstimatorStateError(f"unknown estimator state version {d.get('version')!r}")
        try:
            n = int(d["n"])
            obj = target.__new__(target)
            obj._n = n
            obj._shape = (n,)
            obj._set_forgetting(float(d["forgetting"]))
            obj._saturation = check_saturation(d["saturation"])
            vb = _check_var_bound(d["var_bound"])
            obj._sat_mode = str(d.get("saturation_mode", "project"))
            if obj._sat_mode not in SATURATION_MODES:
                raise ValueError(f"unknown saturation_mode {obj._sat_mode!r}")
            obj._var_bound = vb
            obj._pmax = math.inf if vb is None else vb
            obj._active = np.array(d["active"], dtype=bool)
            obj._scale = np.array(d["scale"], dtype=float)
            obj._theta_ref = np.array(d["theta_ref"], dtype=float)
            th_s = np.array(d["theta"], dtype=float)
            S = np.array(d["factor"], dtype=float)
            obj._kappa = float(d["kappa"])
            obj._mub = float(d["mub"])
            c = d["counters"]
            obj.n_updates = int(c["n_updates"])
            obj.n_saturated = int(c["n_saturated"])
            obj.n_bounded = int(c["n_bounded"])
            obj.rejected_by = dict.fromkeys(REJECT_REASONS, 0)
            obj.rejected_by.update({str(k): int(v) for k, v in c["rejected_by"].items()})
            cfg = d.get("config") or {}
            if not isinstance(cfg, dict):
                raise ValueError("config is not an object")
            obj._restore_config(cfg)
        except EstimatorStateError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError, InputError) as exc:
            raise EstimatorStateError(f"malformed estimator state ({type(exc).__name__}: {exc})") from None
        shapes_ok = (
            obj._active.shape == (n,)
            and obj._scale.shape == (n,)
            and obj._theta_ref.shape == (n,)
            and th_s.shape == (n,)
            and S.shape == (n, n)
        )
        if not shapes_ok:
            raise EstimatorStateError(f"malformed estimator state (array shapes do not match n = {n})")
        arrays = (obj._scale, obj._theta_ref, th_s, S, np.array([obj._kappa, obj._mub]))
        if not all(np.all(np.isfinite(x)) for x in arrays) or np.any(obj._scale <= 0) or obj._kappa <= 0:
            raise EstimatorStateError("malformed estimator state (NaN/inf, non-positive scale or kappa)")
        obj._M = np.column_stack([S, th_s])
        obj._smax = float(obj._scale.max())
        obj._set_band()
        return obj

    def _restore_config(self, cfg: dict[str, Any]) -> None:
        pass

    def copy(self) -> SquareRootEstimator:
        """An independent copy (via the state dict)."""
        return type(self).from_state_dict(self.state_dict())

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(n={self._n}, forgetting={self._lam:g}, saturation={self._saturation}, "
            f"updates={self.n_updates}, rejected={self.n_rejected})"
        )


def _subclass_of_kind(kind: str) -> type[SquareRootEstimator] | None:
    """The subclass that declares ``kind`` itself (breadth first; subclasses inheriting a kind do not count).

    The class hierarchy is the lookup: there is no second registry beside
    :mod:`gbe_filters.filters.registry`, whose kinds name factories, not state classes.
    """
    todo = list(SquareRootEstimator.__subclasses__())
    while todo:
        c = todo.pop(0)
        if c.__dict__.get("kind") == kind:
            return c
        todo.extend(c.__subclasses__())
    return None
