"""Online estimators of the 21 sub-parameters: RLS (paper Section IV.A) and Kalman filters.

:mod:`.protocol` declares the :class:`Estimator` protocol every estimator
follows (the library's and a user's); :func:`check_estimator` tests an object
against it.  :mod:`.registry` is the one list of estimator kinds
(``rls``, ``kf``, ``kf-rw``); :mod:`.square_root` holds the numerics the
built-in kinds share, :mod:`.priors` the priors from the offline fit.
"""

from ..errors import EstimatorStateError
from .check import check_estimator
from .kalman import KalmanEstimator
from .priors import DEFAULT_PRIOR_REL_STD, prior_from_model
from .protocol import BatchResult, Estimator, UpdateResult
from .registry import (
    EstimatorSettings,
    estimator_kinds,
    make_estimator,
    register_estimator,
    restore_estimator,
)
from .rls import RLS
from .square_root import DEFAULT_VAR_BOUND, SquareRootEstimator

__all__ = [
    "DEFAULT_PRIOR_REL_STD",
    "DEFAULT_VAR_BOUND",
    "RLS",
    "BatchResult",
    "Estimator",
    "EstimatorSettings",
    "EstimatorStateError",
    "KalmanEstimator",
    "SquareRootEstimator",
    "UpdateResult",
    "check_estimator",
    "estimator_kinds",
    "make_estimator",
    "prior_from_model",
    "register_estimator",
    "restore_estimator",
]
