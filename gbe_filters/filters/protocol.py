"""The estimator protocol: what replay, streaming, the comparison API and the router rely on.

In the spirit of scikit-learn's estimator API, every online estimator of the
sub-parameters -- :class:`~gbe_filters.filters.rls.RLS` (eq 13-16), its
Kalman equivalent and the random-walk Kalman filter
(:class:`~gbe_filters.filters.kalman.KalmanEstimator`), and any estimator a
user writes -- is one object with five members:

``update(phi, y, noise_var=None) -> UpdateResult``
    Absorb one scalar measurement ``y = phi^T theta + noise`` (``noise_var``:
    its variance; None = 1, plain RLS weighting).  A measurement the estimator
    cannot use (NaN/inf, a non-positive variance, a numerically singular
    step) is *rejected*: the state is left untouched and the result says so.
``predict(phi) -> (mean, variance)``
    ``phi^T theta`` and the variance of that estimate (``phi^T P phi`` for a
    Gaussian estimator), for one regressor of shape ``(n,)``.
``theta``
    The current estimate, shape ``(n,)``, paper units.
``P``
    Its covariance, shape ``(n, n)``, symmetric positive semi-definite.
``state_dict() -> dict``
    The complete state as JSON-serialisable Python objects.

Optional members the library uses when present: ``from_state_dict(d)``
(a classmethod restoring a saved state exactly -- needed to resume a
checkpoint), ``counters()`` (a dict of update counts for summaries),
``predict_mean(phi)`` (a fast ``phi^T theta`` without the variance),
``n_params``, ``noise_model`` (a class attribute, ``"adaptive"`` or
``"fixed"``: the segment noise model :class:`~gbe_filters.filters.online.OnlineModel`
picks for it under ``noise_model="auto"``) and

``advance(distance_km) -> None``
    The vehicle drove ``distance_km`` (>= 0) since the last call: let the
    state's uncertainty grow accordingly (process noise per km driven, not per
    accepted update).  ``OnlineModel`` calls it with each driven segment's
    distance -- updated or not -- before predicting it.  It must leave
    ``theta`` as it is (up to rounding), must not shrink ``P``, ``advance(0)``
    is a no-op, and a negative or non-finite distance raises a
    :class:`~gbe_filters.errors.GbeError` with the state untouched.
    Estimators without it (the paper's RLS and Kalman filters) advance per
    update, as before.

:func:`~gbe_filters.filters.check.check_estimator` tests an object (or a factory)
against this protocol.

An estimator serves one wind regime of a :class:`~gbe_filters.model.greybox.GreyBoxModel`
(``n = 21`` sub-parameters); :class:`~gbe_filters.filters.online.OnlineModel` holds one
per regime and builds them from a kind name (:mod:`gbe_filters.filters.registry`),
a factory ``(model, regime, settings) -> estimator``, or ready instances.  The
estimators of the two regimes may share state (the ``imm`` kind's two views of
one correction); each still follows the protocol on its own, and a class
whose views share state restores them together with an optional classmethod
``from_state_dicts({regime: state}) -> {regime: estimator}``.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, NoReturn, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import InputError

F64 = np.dtype(np.float64)
"""float64, the dtype the estimators keep their state in (a regressor of it is used without a copy)."""


def as_regressor(phi: ArrayLike, shape: tuple[int]) -> np.ndarray:
    """``phi`` as a float array of ``shape`` (raises :class:`~gbe_filters.errors.InputError`; NaN/inf are the update's)."""
    if type(phi) is np.ndarray and phi.dtype is F64:
        ph = phi
    else:
        try:
            ph = np.asarray(phi, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"phi must be {shape[0]} numbers (got {type(phi).__name__})") from None
    if ph.shape != shape:
        raise InputError(f"phi must have shape ({shape[0]},), got {ph.shape}")
    return ph


def floats(x: ArrayLike, what: str) -> np.ndarray:
    """``x`` as a float array; anything that is not numbers is an :class:`~gbe_filters.errors.InputError` naming ``what``."""
    try:
        return np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be numbers (got {type(x).__name__})") from None


def not_a_number(name: str, x: Any) -> NoReturn:
    """Raise the :class:`~gbe_filters.errors.InputError` of an update input that is not a number."""
    raise InputError(f"{name} must be a number (got {type(x).__name__} {str(x)[:40]!r})")


def measurement(y: float) -> float:
    """The measured energy ``y`` of an update as a float (raises :class:`~gbe_filters.errors.InputError`; NaN/inf are the update's)."""
    try:
        return float(y)
    except (TypeError, ValueError):
        not_a_number("y", y)


def measurement_variance(noise_var: float | None) -> float | str:
    """The ``noise_var`` of an update (None: 1), or why it is rejected (``"bad_noise_var"``, ``"nonfinite_input"``)."""
    if noise_var is None:
        return 1.0
    try:
        r = float(noise_var)
    except (TypeError, ValueError):
        not_a_number("noise_var", noise_var)
    if 0.0 < r < math.inf:
        return r
    return "bad_noise_var" if math.isfinite(r) else "nonfinite_input"


REJECT_REASONS = ("nonfinite_input", "bad_noise_var", "ill_conditioned", "nonfinite_state", "not_spd")
"""Why the built-in estimators reject an update (counted by reason)."""


@runtime_checkable
class Estimator(Protocol):
    """The five members every online estimator has (see the module docstring)."""

    @property
    def theta(self) -> np.ndarray: ...

    @property
    def P(self) -> np.ndarray: ...

    def update(self, phi: ArrayLike, y: float, noise_var: float | None = None) -> UpdateResult: ...

    def predict(self, phi: ArrayLike) -> tuple[float, float]: ...

    def state_dict(self) -> dict[str, Any]: ...


PROTOCOL_MEMBERS = ("update", "predict", "theta", "P", "state_dict")


def is_estimator(obj: Any) -> bool:
    """Whether ``obj`` has the five members of the protocol (:data:`PROTOCOL_MEMBERS`)."""
    return all(hasattr(obj, m) for m in PROTOCOL_MEMBERS)


"""Names of the protocol's members."""

OPTIONAL_MEMBERS = (
    "from_state_dict",
    "from_state_dicts",
    "counters",
    "predict_mean",
    "n_params",
    "noise_model",
    "advance",
)
"""Optional members the library uses when present (see the module docstring)."""


class UpdateResult(NamedTuple):
    """Outcome of one ``update`` (:class:`Estimator` protocol).

    Attributes
    ----------
    accepted : bool
        False if the update was rejected (state untouched).
    innovation : float
        ``y - phi^T theta`` before the update (NaN if the input was not finite).
    innovation_var : float
        Predicted variance of ``y``: ``phi^T P_pred phi + noise_var``.
    saturated : bool
        The saturation clipped at least one sub-parameter.
    n_clipped : int
        How many sub-parameters it clipped.
    bounded : bool
        The variance bound limited the forgetting / process noise.
    reason : str or None
        Why the update was rejected (``"nonfinite_input"``, ``"bad_noise_var"``,
        ``"ill_conditioned"``, ``"nonfinite_state"``, ``"not_spd"``).
    """

    accepted: bool
    innovation: float
    innovation_var: float
    saturated: bool = False
    n_clipped: int = 0
    bounded: bool = False
    reason: str | None = None

    @property
    def rejected(self) -> bool:
        """True if the update was rejected."""
        return not self.accepted


class BatchResult(NamedTuple):
    """Outcome of ``update_batch`` of the built-in estimators.

    Attributes
    ----------
    n_used : int
        Rows absorbed.
    n_rejected : int
        Rows skipped (NaN/inf or bad noise variance), counted.
    saturated : bool
        The saturation clipped at least one sub-parameter after the batch.
    n_clipped : int
        How many sub-parameters it clipped.
    bounded : bool
        The variance bound was reached, so the batch was absorbed without
        forgetting the information held before it.
    """

    n_used: int
    n_rejected: int
    saturated: bool
    n_clipped: int
    bounded: bool
