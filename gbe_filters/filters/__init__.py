"""Online estimators of the 21 sub-parameters: RLS (paper Section IV.A) and Kalman filters.

:mod:`.protocol` declares the :class:`~gbe_filters.filters.protocol.Estimator` protocol every estimator
follows (the library's and a user's); :func:`~gbe_filters.filters.check.check_estimator` tests an object
against it.  :mod:`.registry` is the one list of estimator kinds
(``imm``, the default, ``rls``, ``kf``, ``kf-rw``, ``none``); :mod:`.imm` is the
structured two-mode IMM, :mod:`.square_root` holds the numerics the paper's
kinds share, :mod:`.priors` the priors from the offline fit.

Names are imported lazily (PEP 562): ``gbe --help`` reads the kinds from
:mod:`.registry` without loading numpy and scipy.
"""

from __future__ import annotations

from gbe_filters._lazy import lazy_exports

_EXPORTS: dict[str, str] = {
    "DEFAULT_PRIOR_REL_STD": ".settings",
    "DEFAULT_VAR_BOUND": ".settings",
    "RLS": ".rls",
    "BatchResult": ".protocol",
    "Estimator": ".protocol",
    "EstimatorSettings": ".settings",
    "EstimatorStateError": "gbe_filters.errors",
    "FrozenPrior": ".frozen",
    "ImmCorrection": ".imm",
    "ImmEstimator": ".imm",
    "ImmSettings": ".imm",
    "KalmanEstimator": ".kalman",
    "SquareRootEstimator": ".square_root",
    "UpdateResult": ".protocol",
    "check_estimator": ".check",
    "default_noise_model": ".registry",
    "estimator_kinds": ".registry",
    "make_estimator": ".registry",
    "make_estimators": ".registry",
    "prior_from_model": ".priors",
    "register_estimator": ".registry",
    "restore_estimator": ".registry",
    "restore_estimators": ".registry",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
