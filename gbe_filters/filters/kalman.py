"""Kalman filter on the sub-parameters: the RLS-equivalent form and a random walk.

State model: ``theta_k = theta_(k-1) + w_k``, ``w_k ~ N(0, Q)`` (F = I), and
measurement ``y_k = phi_k^T theta_k + v_k``, ``v_k ~ N(0, r_k)`` (H = phi^T).
As in filterpy's ``KalmanFilter``, the prediction is ``P = alpha^2 P + Q``
(fading memory ``alpha``), the update is the standard one.

* ``Q = 0`` and ``alpha = 1/sqrt(lambda)`` gives exactly RLS with forgetting
  lambda (eq 14-16): the prediction ``P / lambda`` followed by the update with
  gain ``P phi / (r + phi^T P phi / lambda)`` is eq (15)-(16) rearranged.  This
  is ``KalmanEstimator(theta0, P0, forgetting=lambda)``.
* ``Q = diag(process_noise)`` (``forgetting=1``) is the random-walk variant: each
  sub-parameter may drift by ``sqrt(Q_jj)`` per update.  It is not equivalent
  to RLS: forgetting inflates ``P`` in proportion to itself (every direction
  loses the same fraction of its information per update), the random walk
  adds a fixed amount (relatively more where the data are informative, and
  linearly -- not exponentially -- growing where they are not).

Implementation choice (by benchmark, ``benchmarks/bench_estimators.py``): a
lean square-root implementation sharing the numerics of
:mod:`gbe_filters.filters.square_root`, tested against filterpy's ``KalmanFilter`` to
1e-12 in ``tests/test_filters.py``; wrapping filterpy would cost its ~27 us per
predict+update at n = 21 and keep ``P`` as a plain matrix.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import InputError
from gbe_filters.filters.priors import DEFAULT_PRIOR_REL_STD, prior_from_model
from gbe_filters.filters.protocol import BatchResult, UpdateResult, measurement
from gbe_filters.filters.square_root import (
    DEFAULT_VAR_BOUND,
    SquareRootEstimator,
    cholesky_lower,
)


class KalmanEstimator(SquareRootEstimator):
    """Kalman filter with F = I, H = phi^T, fading memory and optional random walk.

    Parameters
    ----------
    theta0, P0 : prior mean (n,) and covariance (n, n), paper units.
    forgetting : float
        lambda in (0, 1]; the fading-memory factor is ``alpha = 1/sqrt(lambda)``.
    saturation : float or None
        Each sub-parameter stays within ``theta0 * (1 +- saturation)``; None: off.
    process_noise : array (n,) or float or None
        Random-walk variance per update of each sub-parameter (paper units);
        None: no process noise.
    var_bound : float or None
        Anti wind-up bound of each variance, a multiple of its prior variance;
        limits both the fading memory and the process noise.
    fixed : mask or indices, optional
        Sub-parameters held at their prior value.
    saturation_mode : {"project", "clip"}
        How the band is enforced (see :mod:`gbe_filters.filters.square_root`).
    """

    kind = "kf"

    def __init__(
        self,
        theta0: ArrayLike,
        P0: ArrayLike,
        forgetting: float = 1.0,
        saturation: float | None = None,
        process_noise: ArrayLike | float | None = None,
        var_bound: float | None = DEFAULT_VAR_BOUND,
        fixed: ArrayLike | None = None,
        saturation_mode: str = "project",
    ) -> None:
        super().__init__(
            theta0,
            P0,
            forgetting=forgetting,
            saturation=saturation,
            var_bound=var_bound,
            fixed=fixed,
            saturation_mode=saturation_mode,
        )
        self._set_q(process_noise)

    def _set_q(self, process_noise: ArrayLike | float | None) -> None:
        self._aidx = np.flatnonzero(self._active)
        self._ixa = np.ix_(self._aidx, self._aidx)
        if process_noise is None:
            self._q = None
            return
        try:
            q = np.broadcast_to(np.asarray(process_noise, dtype=float), (self._n,)).copy()
        except (TypeError, ValueError):
            raise InputError(f"process_noise must be None, a float or an array of length {self._n}") from None
        if not (np.all(np.isfinite(q)) and np.all(q >= 0.0)):
            raise InputError("process_noise must be finite and >= 0")
        qs = np.where(self._active, q / self._scale**2, 0.0)
        self._q = qs if qs.any() else None

    @property
    def alpha(self) -> float:
        """filterpy's fading-memory factor ``1/sqrt(lambda)``."""
        return self._inv_sqrt_lam

    @property
    def process_noise(self) -> np.ndarray | None:
        """Random-walk variance per update (paper units), or None."""
        return None if self._q is None else self._q * self._scale**2

    def _predict_cov(self) -> tuple[np.ndarray, float, float, bool] | None:
        """Prediction ``P = P / lambda + Q`` with the variance bound (None if not SPD).

        With process noise the factor is rebuilt by a Cholesky factorisation of
        the predicted covariance of the free sub-parameters (in paper units:
        Cholesky is invariant to diagonal scaling up to rounding).
        """
        if self._q is None:
            return self._forget(self._M, self._kappa, self._mub)
        n, a, ix = self._n, self._aidx, self._ixa
        sa = self._scale[a]
        qa = self._q[a] * (sa * sa)  # paper units
        Sa = self._M[a, :n]
        Pa = Sa @ Sa.T
        Pa *= self._kappa**2
        p = np.diagonal(Pa) / (sa * sa)  # scaled variances
        bounded = False
        if self._var_bound is not None and float(p.max()) * self._inv_lam + float(self._q.max()) > self._pmax:
            over = p * self._inv_lam + self._q[a] > self._pmax
            if over.any():
                bounded = True
                d = np.where(over, 1.0, self._inv_sqrt_lam)
                with np.errstate(divide="ignore", invalid="ignore"):
                    c = np.where(over, np.nan_to_num(np.clip((self._pmax - p) / self._q[a], 0.0, 1.0)), 1.0)
                Pa *= np.outer(d, d)
                qa = qa * c
            else:
                Pa *= self._inv_lam
        else:
            Pa *= self._inv_lam
        Pa.reshape(-1)[:: Pa.shape[0] + 1] += qa  # diagonal (Pa is a fresh C-contiguous array)
        L = cholesky_lower(Pa)
        if L is None:
            return None
        M = np.zeros((n, n + 1))
        M[ix] = L
        M[:, n] = self._M[:, n]
        mub = float((np.einsum("ij,ij->i", L, L) / (sa * sa)).max())
        return M, 1.0, mub, bounded

    def update(self, phi: ArrayLike, y: float, noise_var: float | None = None) -> UpdateResult:
        """filterpy-equivalent ``predict(); update(y, R=noise_var, H=phi^T)``."""
        ps = self._regressor(phi)
        r = self._noise(noise_var)
        if isinstance(r, str):  # narrows (``type(x) is str`` does not for mypy)
            return self._reject(r)
        pred = self._predict_cov()
        if pred is None:
            return self._reject("not_spd")
        M, kappa, mub, bounded = pred
        out = self._potter(M, kappa, mub, ps, measurement(y), r)
        if isinstance(out, str):  # narrows (``type(x) is str`` does not for mypy)
            return self._reject(out)
        M, e, D = out
        nclip = self._commit(M, kappa, mub, bounded)
        return UpdateResult(True, e, D, nclip > 0, nclip, bounded, None)

    def update_batch(self, Phi: ArrayLike, y: ArrayLike, noise_var: ArrayLike | None = None) -> BatchResult:
        """Information form as for RLS when there is no process noise; with a
        random walk (no closed information form) the rows are absorbed one by one."""
        if self._q is None:
            return super().update_batch(Phi, y, noise_var)
        Phi, yv, r = self._batch_inputs(Phi, y, noise_var)
        n_used = n_bad = n_clip = 0
        sat = bounded = False
        for i in range(yv.shape[0]):
            res = self.update(Phi[i], yv[i], r[i])
            if res.accepted:
                n_used += 1
                sat |= res.saturated
                bounded |= res.bounded
                n_clip = max(n_clip, res.n_clipped)
            else:
                n_bad += 1
        return BatchResult(n_used, n_bad, sat, n_clip, bounded)

    def _config_dict(self) -> dict[str, Any]:
        return {"q_s": None if self._q is None else self._q.tolist()}

    def _restore_config(self, cfg: dict[str, Any]) -> None:
        q = cfg.get("q_s")
        self._aidx = np.flatnonzero(self._active)
        self._ixa = np.ix_(self._aidx, self._aidx)
        if q is None:
            self._q = None
            return
        qs = np.array(q, dtype=float)
        if qs.shape != (self._n,) or not np.all(np.isfinite(qs)) or np.any(qs < 0):
            raise ValueError("q_s must be n finite values >= 0")
        self._q = qs

    @classmethod
    def from_model(
        cls,
        model: Any,
        regime: str = "main",
        forgetting: float = 1.0,
        prior_rel_std: float | None = DEFAULT_PRIOR_REL_STD,
        saturation: float | None = None,
        process_noise: ArrayLike | float | None = None,
        process_noise_rel: float | None = None,
        var_bound: float | None = DEFAULT_VAR_BOUND,
        saturation_mode: str = "project",
    ) -> KalmanEstimator:
        """Kalman filter primed by a fitted model (see :func:`~gbe_filters.filters.priors.prior_from_model`).

        ``process_noise_rel`` sets the random walk relative to the prior:
        ``Q = process_noise_rel^2 * diag(P0)``, i.e. each sub-parameter drifts
        by ``process_noise_rel`` prior standard deviations per update.
        ``process_noise`` (paper units) takes precedence.
        """
        theta0, P0, fixed = prior_from_model(model, regime, prior_rel_std)
        q = process_noise
        if q is None and process_noise_rel is not None:
            rel = float(process_noise_rel)
            if not (rel >= 0.0 and math.isfinite(rel)):
                raise InputError(f"process_noise_rel must be >= 0, got {process_noise_rel!r}")
            q = rel**2 * np.diag(P0)
        return cls(
            theta0,
            P0,
            forgetting=forgetting,
            saturation=saturation,
            process_noise=q,
            var_bound=var_bound,
            fixed=fixed,
            saturation_mode=saturation_mode,
        )
