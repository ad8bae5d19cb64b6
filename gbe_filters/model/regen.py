"""The regeneration link: how much of a negative road-load energy reaches the battery ("no free downhill").

A grey-box model of a real vehicle is trained on the battery-side baseline in
*traction* (:mod:`gbe_filters.model.battery`): there the battery sees the wheel
energy divided by eta_t, so eq (10)/(12) holds exactly with every
sub-parameter absorbing 1/eta_t.  Its road-load part -- everything but the
device terms ``b_-1i`` (HVAC and auxiliaries, which never pass the drivetrain) --
is then ``E_road,t = E_wheel / eta_t``.  Once the wheel energy turns negative
(downhill, a pushing tailwind, braking) the battery sees
``eta_r * E_wheel = eta_t * eta_r * E_road,t`` instead, at most the
regeneration power limit, and nothing below the regeneration cut-off speed
(friction brakes): a kink no polynomial of eq (12) has.  :class:`RegenLimits`
applies it after the polynomial, to the road-load part only:

* E_road >= 0: unchanged (traction);
* E_road < 0: ``max(efficiency * E_road, -max_power_w * t)`` with t the time
  driven, and 0 when v < ``cutoff_speed_ms``;

``efficiency = eta_t * eta_r`` (:meth:`RegenLimits.from_vehicle`).  The
paper's vehicle is lossless (efficiency 1, no limit, no cut-off): the link is
the identity and every result is the paper's.

The bound is monotone in E_road and never below it, so a router's edge never
becomes cheaper than the lossless model: the gravity potentials of
:mod:`gbe_filters.router.search` stay valid and the negative-edge handling
stays exact.  A route's total is the sum of its bounded edges.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gbe_filters.errors import InputError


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

    @classmethod
    def from_vehicle(cls, vehicle: Any) -> RegenLimits:
        """The link of a :class:`~gbe_filters.model.vehicle.Vehicle` (efficiency eta_t * eta_r, its limit and cut-off)."""
        return cls(
            float(vehicle.eta_traction) * float(vehicle.eta_regen),
            float(vehicle.regen_max_w),
            float(vehicle.regen_min_speed_ms),
        )

    @property
    def lossless(self) -> bool:
        """True for the paper's behaviour (every joule of negative energy is returned)."""
        return self.efficiency == 1.0 and self.max_power_w == math.inf and self.cutoff_speed_ms == 0.0

    def bound(self, energy_j: np.ndarray, time_s: np.ndarray, speed_ms: np.ndarray) -> np.ndarray:
        """Battery energy (J) of road-load energies ``energy_j`` driven in ``time_s`` at ``speed_ms`` (module docstring)."""
        e = np.asarray(energy_j, dtype=float)
        if self.lossless:
            return e
        regen = np.maximum(self.efficiency * e, self._cap(time_s))
        regen = np.where(np.asarray(speed_ms) < self.cutoff_speed_ms, 0.0, regen)
        return np.where(e < 0.0, regen, e)

    def slope(self, energy_j: np.ndarray, time_s: np.ndarray, speed_ms: np.ndarray) -> np.ndarray:
        """d(bounded energy) / d(road-load energy): 1, ``efficiency`` or 0 (linearisation, std)."""
        e = np.asarray(energy_j, dtype=float)
        if self.lossless:
            return np.ones_like(e)
        capped = (self.efficiency * e < self._cap(time_s)) | (np.asarray(speed_ms) < self.cutoff_speed_ms)
        return np.where(e < 0.0, np.where(capped, 0.0, self.efficiency), 1.0)

    def _cap(self, time_s: np.ndarray) -> np.ndarray:
        """Most negative energy the power limit allows in ``time_s`` (-inf without a limit)."""
        if math.isinf(self.max_power_w):
            return np.full(np.shape(time_s), -np.inf)
        return -self.max_power_w * np.asarray(time_s, dtype=float)

    def to_dict(self) -> dict:
        return {
            "efficiency": self.efficiency,
            "max_power_w": self.max_power_w if math.isfinite(self.max_power_w) else None,
            "cutoff_speed_ms": self.cutoff_speed_ms,
        }


LOSSLESS = RegenLimits()
"""The paper's link: every joule of negative road-load energy returns to the battery."""
