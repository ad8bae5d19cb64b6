"""The frozen prior (kind ``none``): the offline model, never updated -- the baseline of every comparison."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import EstimatorStateError, InputError
from gbe_filters.filters.priors import DEFAULT_PRIOR_REL_STD, prior_from_model
from gbe_filters.filters.protocol import UpdateResult, as_regressor, floats, measurement

STATE_VERSION = 1


class FrozenPrior:
    """An estimator that keeps its prior: ``predict`` is the offline model, ``update`` absorbs nothing.

    Every update is reported as not accepted with the reason ``"frozen"``
    (the state is untouched), so summaries show 0 updates.
    """

    kind = "none"

    def __init__(self, theta0: ArrayLike, P0: ArrayLike) -> None:
        th = np.array(theta0, dtype=float)
        P = np.array(P0, dtype=float)
        if (
            th.ndim != 1
            or P.shape != (th.shape[0],) * 2
            or not (np.all(np.isfinite(th)) and np.all(np.isfinite(P)))
        ):
            raise InputError("FrozenPrior: theta0 must be (n,) and P0 (n, n), finite")
        self._theta = th
        self._P = 0.5 * (P + P.T)
        self.n_frozen = 0

    @classmethod
    def from_model(
        cls, model: Any, regime: str = "main", prior_rel_std: float | None = DEFAULT_PRIOR_REL_STD
    ) -> FrozenPrior:
        """The prior of one regime of a fitted model (:func:`~gbe_filters.filters.priors.prior_from_model`)."""
        theta0, P0, _ = prior_from_model(model, regime, prior_rel_std)
        return cls(theta0, P0)

    @property
    def n_params(self) -> int:
        return int(self._theta.shape[0])

    @property
    def theta(self) -> np.ndarray:
        return self._theta.copy()

    @property
    def P(self) -> np.ndarray:
        return self._P.copy()

    def predict(self, phi: ArrayLike) -> tuple[float, float]:
        ph = floats(phi, "phi")
        return float(ph @ self._theta), float(ph @ self._P @ ph)

    def predict_mean(self, phi: np.ndarray) -> float:
        return float(np.dot(phi, self._theta))

    def update(self, phi: ArrayLike, y: float, noise_var: float | None = None) -> UpdateResult:
        e = measurement(y) - float(np.dot(as_regressor(phi, self._theta.shape), self._theta))
        self.n_frozen += 1
        return UpdateResult(False, e, math.nan, reason="frozen")

    def counters(self) -> dict[str, Any]:
        return {"n_updates": 0, "n_rejected": self.n_frozen, "rejected_by": {"frozen": self.n_frozen}}

    def state_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "version": STATE_VERSION,
            "theta": self._theta.tolist(),
            "P": self._P.tolist(),
            "n_frozen": self.n_frozen,
        }

    @classmethod
    def from_state_dict(cls, d: Any) -> FrozenPrior:
        if not isinstance(d, dict) or d.get("kind") != cls.kind or d.get("version") != STATE_VERSION:
            raise EstimatorStateError("not a frozen-prior estimator state of this version")
        try:
            obj = cls(d["theta"], d["P"])
            obj.n_frozen = int(d["n_frozen"])
        except (KeyError, TypeError, ValueError, InputError) as exc:
            raise EstimatorStateError(f"malformed frozen-prior state ({type(exc).__name__}: {exc})") from None
        return obj
