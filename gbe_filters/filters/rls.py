"""Recursive least squares with forgetting, paper Section IV.A (eq 13-16).

RLS minimises (eq 13), here with a measurement variance ``r_i`` per sample
(``r_i = 1`` gives the paper's unweighted loss) and the prior as the initial
information::

    L = 1/2 sum_i lambda^(n-i) (Y(i) - phi(i)^T theta)^2 / r_i

and the recursion is (eq 14, 15 and eq 16 as it should read)::

    theta(i) = theta(i-1) + K(i) [Y(i) - phi(i)^T theta(i-1)]          (14)
    K(i)     = P(i-1) phi(i) / (lambda r_i + phi(i)^T P(i-1) phi(i))   (15)
    P(i)     = (I - K(i) phi(i)^T) P(i-1) / lambda                     (16)

The paper prints eq (16) as ``P(i-1)[I - phi^T K] / lambda``, which is
dimensionally wrong (``phi^T K`` is a scalar); the form above is the standard
one.  Unlike the paper's ``P0 = 1e-10 I``, the prior comes from the offline
fit (:meth:`RLS.from_model`).  The numerics -- internal scaling, Potter
square-root form of eq (16), the anti wind-up variance bound, saturation and
rejection -- are described in :mod:`gbe_filters.filters.square_root`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import InputError
from gbe_filters.filters.priors import DEFAULT_PRIOR_REL_STD, prior_from_model
from gbe_filters.filters.protocol import F64, UpdateResult, as_regressor, not_a_number
from gbe_filters.filters.square_root import DEFAULT_VAR_BOUND, SquareRootEstimator


class RLS(SquareRootEstimator):
    """Recursive least squares with forgetting factor (eq 13-16) and saturation.

    Parameters
    ----------
    theta0 : array (n,)
        Prior sub-parameters (paper units).
    P0 : array (n, n)
        Their covariance (symmetric positive definite on the free sub-parameters).
    forgetting : float
        lambda in (0, 1]; 1 for fitting, 0.9999 for the online update (paper).
    saturation : float or None
        Each sub-parameter stays within ``theta0 * (1 +- saturation)``
        (the paper's 0.1); None: off.
    var_bound : float or None
        Anti wind-up bound of each variance, a multiple of its prior variance.
    fixed : mask or indices, optional
        Sub-parameters held at their prior value.
    saturation_mode : {"project", "clip"}
        How the band is enforced (see :mod:`gbe_filters.filters.square_root`).

    Examples
    --------
    >>> import numpy as np
    >>> est = RLS(np.zeros(2), np.eye(2), forgetting=0.99)
    >>> res = est.update([1.0, 2.0], 3.0)
    >>> res.accepted
    True
    """

    kind = "rls"

    def update(self, phi: ArrayLike, y: float, noise_var: float | None = None) -> UpdateResult:
        """One step of eq (14)-(16); see :class:`~gbe_filters.filters.protocol.UpdateResult`."""
        # The hot path is written out (no helper calls) -- it is what the 3x-filterpy goal measures.
        ph = phi if type(phi) is np.ndarray and phi.dtype is F64 else as_regressor(phi, self._shape)
        if ph.shape != self._shape:
            raise InputError(f"phi must have shape ({self._n},), got {ph.shape}")
        if noise_var is None:
            r = 1.0
        else:
            try:
                r = float(noise_var)
            except (TypeError, ValueError):
                not_a_number("noise_var", noise_var)
            if not 0.0 < r < math.inf:
                return self._reject("bad_noise_var" if math.isfinite(r) else "nonfinite_input")
        try:
            yf = float(y)
        except (TypeError, ValueError):
            not_a_number("y", y)
        out = self._potter(self._M, self._kappa, self._mub, ph, yf, self._lam * r)  # eq (14), (15)
        if isinstance(out, str):  # narrows (``type(x) is str`` does not for mypy)
            return self._reject(out)
        M, e, D = out
        # The 1/lambda of eq (16): a scalar unless the variance bound may bite.
        kappa, mub = self._kappa, self._mub
        bounded = False
        if self._lam != 1.0:
            mub2 = mub * self._inv_lam
            if mub2 <= self._pmax and mub2 < 1e200 and kappa < 1e100:
                kappa, mub = kappa * self._inv_sqrt_lam, mub2
            else:
                M, kappa, mub, bounded = self._forget(M, kappa, mub)
        nclip = 0 if self._lo is None else self._saturate(M)
        self._M, self._kappa, self._mub = M, kappa, mub
        self.n_updates += 1
        if nclip:
            self.n_saturated += 1
        if bounded:
            self.n_bounded += 1
        return UpdateResult(True, e, D * self._inv_lam, nclip > 0, nclip, bounded, None)

    @classmethod
    def from_model(
        cls,
        model: Any,
        regime: str = "main",
        forgetting: float = 0.9999,
        prior_rel_std: float | None = DEFAULT_PRIOR_REL_STD,
        saturation: float | None = None,
        var_bound: float | None = DEFAULT_VAR_BOUND,
        saturation_mode: str = "project",
    ) -> RLS:
        """RLS primed by a fitted model: theta and covariance of ``regime`` plus the
        prior-uncertainty term of :func:`~gbe_filters.filters.priors.prior_from_model`."""
        theta0, P0, fixed = prior_from_model(model, regime, prior_rel_std)
        return cls(
            theta0,
            P0,
            forgetting=forgetting,
            saturation=saturation,
            var_bound=var_bound,
            fixed=fixed,
            saturation_mode=saturation_mode,
        )
