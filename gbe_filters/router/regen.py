"""How much of a downhill edge's negative energy reaches the battery ("no free downhill").

The grey-box model (eq 10, 12) is lossless: on a steep downhill edge its
energy is negative and the whole of it counts as regenerated.  A real vehicle
recovers only part of it: a regeneration efficiency, a power limit of the
motor/battery, and no recuperation below a cut-off speed.  :class:`RegenLimits`
is the router's hook for those three numbers; the default is the paper's
lossless behaviour.  The vehicle description of issue 12 (``Vehicle``) is to
feed it -- the router only needs these three fields.

For an edge (or internal lane) driven at speed v in time t = L / v with model
energy E:

* E >= 0: unchanged (traction);
* E < 0: ``max(efficiency * E, -max_regen_power_w * t)``, and 0 when
  v < ``cutoff_speed_ms``.

The bound is monotone in E, so it never makes an edge cheaper than the
lossless model: the gravity potentials of :mod:`.search` stay valid and the
negative-edge handling stays exact.  A route's total is the sum of its bounded
edges, so it is bounded the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class RegenLimits:
    """Regeneration efficiency, power limit and cut-off speed (default: lossless, the paper's model).

    Attributes
    ----------
    efficiency : fraction in [0, 1] of the model's negative energy that reaches the battery
    max_power_w : largest regenerative power, W (> 0; ``inf`` = no limit)
    cutoff_speed_ms : no regeneration below this speed, m/s (>= 0)
    """

    efficiency: float = 1.0
    max_power_w: float = math.inf
    cutoff_speed_ms: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.efficiency <= 1.0:
            raise InputError(f"regen efficiency must be in [0, 1], got {self.efficiency}")
        if not self.max_power_w > 0:  # also rejects NaN
            raise InputError(f"max regen power must be > 0 W, got {self.max_power_w}")
        if not (math.isfinite(self.cutoff_speed_ms) and self.cutoff_speed_ms >= 0):
            raise InputError(f"regen cut-off speed must be >= 0 m/s, got {self.cutoff_speed_ms}")

    @property
    def lossless(self) -> bool:
        """True for the paper's behaviour (every joule of negative energy is returned)."""
        return self.efficiency == 1.0 and self.max_power_w == math.inf and self.cutoff_speed_ms == 0.0

    def bound(self, energy_j: np.ndarray, time_s: np.ndarray, speed_ms: np.ndarray) -> np.ndarray:
        """Energy (J) the battery sees for segments of model energy ``energy_j`` (see the module docstring)."""
        e = np.asarray(energy_j, dtype=float)
        if self.lossless:
            return e
        regen = np.maximum(self.efficiency * e, self._cap(time_s))
        regen = np.where(np.asarray(speed_ms) < self.cutoff_speed_ms, 0.0, regen)
        return np.where(e < 0.0, regen, e)

    def slope(self, energy_j: np.ndarray, time_s: np.ndarray, speed_ms: np.ndarray) -> np.ndarray:
        """d(bounded energy) / d(model energy) per segment: 1, ``efficiency`` or 0 (for the std)."""
        e = np.asarray(energy_j, dtype=float)
        if self.lossless:
            return np.ones_like(e)
        capped = (self.efficiency * e < self._cap(time_s)) | (
            np.asarray(speed_ms) < self.cutoff_speed_ms
        )
        return np.where(e < 0.0, np.where(capped, 0.0, self.efficiency), 1.0)

    def _cap(self, time_s: np.ndarray) -> np.ndarray:
        """Most negative energy the power limit allows in ``time_s`` (-inf without a limit)."""
        if math.isinf(self.max_power_w):
            return np.full(np.shape(time_s), -np.inf)
        return -self.max_power_w * np.asarray(time_s, dtype=float)

    def to_dict(self) -> dict:
        return {"efficiency": self.efficiency, "max_power_w": self.max_power_w if math.isfinite(self.max_power_w)
                else None, "cutoff_speed_ms": self.cutoff_speed_ms}  # fmt: skip
