"""Priors of the online estimators from the offline fit (the paper's P0 = 1e-10 I is not one).

The offline Kriging fit (Section IV.B, S1-S5) supplies theta_0 and its
covariance; :func:`prior_from_model` adds a documented prior-uncertainty term.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gbe_filters.errors import InputError
from gbe_filters.filters.settings import DEFAULT_PRIOR_REL_STD
from gbe_filters.filters.square_root import cholesky_lower


def prior_from_model(
    model: Any, regime: str = "main", prior_rel_std: float | None = DEFAULT_PRIOR_REL_STD
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Prior (theta0, P0, fixed) of one regime of a fitted :class:`~gbe_filters.model.greybox.GreyBoxModel`.

    ``P0 = C_fit + diag((prior_rel_std * theta0)^2)``.

    The offline covariance ``C_fit`` only measures the fit noise of the
    training data: it says how well the nominal model is known, not how far a
    real vehicle -- another unit of the series, an aged one, other tyres --
    sits from it.  The prior-uncertainty term lets each sub-parameter move by
    about ``prior_rel_std`` of its value (3% by default, "a few percent from
    nominal") at the prior's weight, so that a 1% deviation (paper Fig. 6) is
    learnt within tens of segments instead of being held back by a prior that
    is far too confident.  ``prior_rel_std=None`` or 0 gives the bare fit
    covariance.

    In the main wind regime ``b3_1`` is fixed (its regressor ``(v+w)^3`` is 0
    there).  If ``C_fit`` is singular on the remaining sub-parameters, a jitter
    of 1e-12 of each variance is added.
    """
    from gbe_filters.model.greybox import PARAM_NAMES

    if regime not in model.theta:
        raise InputError(f"unknown regime {regime!r}")
    theta0 = np.array(model.theta[regime], dtype=float)
    cov = np.array(model.cov[regime], dtype=float)
    cov = 0.5 * (cov + cov.T)
    rel = 0.0 if prior_rel_std is None else float(prior_rel_std)
    if not (rel >= 0.0 and math.isfinite(rel)):
        raise InputError(f"prior_rel_std must be >= 0, got {prior_rel_std!r}")
    P0 = cov + np.diag((rel * theta0) ** 2)
    fixed = np.zeros(theta0.shape[0], dtype=bool)
    if regime == "main":
        fixed[PARAM_NAMES.index("b3_1")] = True
    active = ~fixed & (np.diag(P0) > 0.0)
    if active.any():
        d = np.sqrt(np.diag(P0)[active])
        sub = P0[np.ix_(active, active)] / np.outer(d, d)
        if cholesky_lower(np.ascontiguousarray(sub)) is None:
            P0 = P0 + np.diag(1e-12 * np.diag(P0))
    return theta0, P0, fixed
