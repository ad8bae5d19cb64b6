"""A third party's estimator, as one would write it: a plain Kalman filter on the sub-parameters.

The five protocol members (and ``from_state_dict`` to resume checkpoints),
nothing inherited from the library.  Used by ``test_plugin_estimator.py`` and,
copied into a package of its own, by ``test_plugin_package.py``.
"""

from __future__ import annotations

import numpy as np

from gbe_filters.filters import UpdateResult


class TextbookKF:
    """theta_k = theta_(k-1) (no process noise); y = phi^T theta + v, v ~ N(0, r)."""

    def __init__(self, theta0, P0) -> None:
        self._theta = np.array(theta0, dtype=float)
        self._P = np.array(P0, dtype=float)
        self.seen = 0

    @property
    def theta(self) -> np.ndarray:
        return self._theta.copy()

    @property
    def P(self) -> np.ndarray:
        return self._P.copy()

    def predict(self, phi):
        phi = np.asarray(phi, dtype=float)
        return float(phi @ self._theta), float(phi @ self._P @ phi)

    def update(self, phi, y, noise_var=None):
        phi = np.asarray(phi, dtype=float)
        r = 1.0 if noise_var is None else float(noise_var)
        if not (np.all(np.isfinite(phi)) and np.isfinite(y) and np.isfinite(r) and r > 0):
            return UpdateResult(False, float("nan"), float("nan"), reason="bad_input")
        Pphi = self._P @ phi
        s = float(phi @ Pphi) + r
        k = Pphi / s
        e = float(y) - float(phi @ self._theta)
        self._theta = self._theta + k * e
        P = self._P - np.outer(k, Pphi)
        self._P = 0.5 * (P + P.T)
        self.seen += 1
        return UpdateResult(True, e, s)

    def state_dict(self) -> dict:
        return {"theta": self._theta.tolist(), "P": self._P.tolist(), "seen": self.seen}

    @classmethod
    def from_state_dict(cls, d: dict) -> TextbookKF:
        obj = cls(d["theta"], d["P"])
        obj.seen = int(d["seen"])
        return obj
