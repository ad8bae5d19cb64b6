"""Online estimators of the 21 sub-parameters: RLS (paper Section IV.A) and Kalman filters.

See :mod:`gbe_filters.filters.base` for the shared protocol and numerics.
"""

from ..errors import EstimatorStateError
from .base import (
    DEFAULT_PRIOR_REL_STD,
    DEFAULT_VAR_BOUND,
    BatchResult,
    Estimator,
    UpdateResult,
    prior_from_model,
)
from .kalman import KalmanEstimator
from .rls import RLS

__all__ = [
    "DEFAULT_PRIOR_REL_STD",
    "DEFAULT_VAR_BOUND",
    "BatchResult",
    "Estimator",
    "EstimatorStateError",
    "KalmanEstimator",
    "RLS",
    "UpdateResult",
    "prior_from_model",
]
