"""Online learning of a device law's temperature coefficients from measured HVAC power (issue 22).

A vehicle with a device law (:mod:`gbe_filters.model.device`) draws
``P_hvac = max(U(v) [H, H^2, C, C^2] . g, 0)``; the law is linear in ``g``.
Where a log measures the HVAC power, a trace-integrated segment carries the
law's basis integrated over the measured intervals (``law_measured_regressor``)
and the measured HVAC energy there (``law_measured_j``): one linear
measurement of ``g``.  :class:`DeviceLawLearner` is recursive least squares
with forgetting on it -- the law's own estimator group, apart from the
road-load and drivetrain groups that battery segments update -- and gives
every segment the correction of its law energy, ``(g - g_0) . law_regressor``
(``g_0``: the coefficients the segmenter integrated the law with).

The update of RLS with forgetting (Section IV, eq 14-16 with eq 16 as it
should read)::

    K = P phi / (lambda r + phi^T P phi)          # eq (15), measurement variance r
    g = g + K (y - phi^T g)                       # eq (14)
    P = (I - K phi^T) P / lambda                  # eq (16)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gbe_filters.errors import EstimatorStateError

FORGETTING = 0.999
"""Forgetting factor per measured segment (memory of about 1000 segments, 500 km)."""
PRIOR_REL = 0.3
"""Prior standard deviation of each coefficient, relative to its offline value."""
NOISE_REL = 0.05
"""Measurement standard deviation, relative to the measured HVAC energy (plus :data:`NOISE_FLOOR_J`)."""
NOISE_FLOOR_J = 2000.0
"""Measurement standard deviation floor (J): about 100 W over a 20 s stretch."""


class DeviceLawLearner:
    """RLS with forgetting of a device law's coefficients ``g`` (module docstring).

    Parameters
    ----------
    g0 : the law's offline coefficients (4,): the prior mean and the segmenter's.
    """

    def __init__(self, g0: Any) -> None:
        self.g0 = np.asarray(g0, dtype=float).reshape(4)
        self.g = self.g0.copy()
        scale = PRIOR_REL * np.maximum(np.abs(self.g0), 1e-3 * max(float(np.max(np.abs(self.g0))), 1.0))
        self.P = np.diag(scale * scale)
        self.n_updates = 0

    def correction_j(self, law_regressor: Any) -> float:
        """Energy (J) to add to a segment's prediction: ``(g - g_0) . law_regressor`` (0 before learning)."""
        if law_regressor is None:
            return 0.0
        return float(np.dot(self.g - self.g0, np.asarray(law_regressor, dtype=float)))

    def update(self, phi: Any, y: float) -> bool:
        """One measured stretch: basis ``phi`` (4,), measured HVAC energy ``y`` (J); False if nothing to learn."""
        phi = np.asarray(phi, dtype=float)
        if phi.shape != (4,) or not (np.isfinite(phi).all() and math.isfinite(y)) or not np.any(phi):
            return False
        r = (NOISE_REL * abs(y) + NOISE_FLOOR_J) ** 2
        pphi = self.P @ phi
        k = pphi / (FORGETTING * r + float(phi @ pphi))  # eq (15)
        self.g = self.g + k * (y - float(phi @ self.g))  # eq (14)
        p = (self.P - np.outer(k, pphi)) / FORGETTING  # eq (16)
        self.P = 0.5 * (p + p.T)
        self.n_updates += 1
        return True

    def state_dict(self) -> dict[str, Any]:
        return {
            "g0": self.g0.tolist(),
            "g": self.g.tolist(),
            "P": self.P.tolist(),
            "n_updates": self.n_updates,
        }

    @classmethod
    def from_state_dict(cls, d: Any) -> DeviceLawLearner:
        try:
            out = cls(d["g0"])
            out.g = np.asarray(d["g"], dtype=float).reshape(4)
            out.P = np.asarray(d["P"], dtype=float).reshape(4, 4)
            out.n_updates = int(d["n_updates"])
        except (KeyError, TypeError, ValueError) as exc:
            raise EstimatorStateError(f"malformed device-law state ({type(exc).__name__}: {exc})") from None
        if not (np.isfinite(out.g).all() and np.isfinite(out.P).all()):
            raise EstimatorStateError("malformed device-law state (non-finite values)")
        return out

    def stats(self) -> dict[str, Any]:
        return {"n_updates": self.n_updates, "temperature_coeffs": self.g.tolist()}
