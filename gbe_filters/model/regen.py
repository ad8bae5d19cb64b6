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

*State of charge* (our extension, issue 22).  A lithium-ion battery accepts
less charge current the fuller it is: the charge current is held so that the
cell voltage, open-circuit voltage plus the current times the internal
resistance, stays below the charge limit, and the open-circuit voltage climbs
towards that limit as the cells fill.  The battery management reports a
largest charge power that shrinks towards zero near full charge, and the
vehicle regenerates no more than that (Nissan: "VCM determines the
regenerative charging amount from the Li-ion battery maximum chargeable power
signal ... when the Li-ion battery is in the fully charged state, VCM stops the
regenerative charge control", 2011 Leaf service manual, EV control system,
motor regeneration control).  With ``soc_taper_pct = (start, end)`` the power
limit is scaled by

    1 at SOC <= start,  linear in between,  ``soc_taper_fraction`` at SOC >= end,

and a caller that knows the state of charge passes it (``soc_pct`` of
:meth:`RegenLimits.bound` / :meth:`RegenLimits.slope`, per element; None or
NaN = unknown: no taper).  A taper needs a finite power limit to scale.

The bound is monotone in E_road and never below it -- at any state of charge:
the taper only moves the power limit towards 0 -- so a router's edge never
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
    soc_taper_pct : (start, end) state of charge in percent, 0 <= start < end <= 100, over which the
        power limit falls linearly to ``soc_taper_fraction`` of itself; None = no taper (module docstring)
    soc_taper_fraction : fraction in [0, 1] of the power limit left at ``end`` and above
    """

    efficiency: float = 1.0
    max_power_w: float = math.inf
    cutoff_speed_ms: float = 0.0
    soc_taper_pct: tuple[float, float] | None = None
    soc_taper_fraction: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.efficiency <= 1.0:
            raise InputError(f"regen efficiency must be in [0, 1], got {self.efficiency}")
        if not self.max_power_w > 0:  # also rejects NaN
            raise InputError(f"max regen power must be > 0 W, got {self.max_power_w}")
        if not (math.isfinite(self.cutoff_speed_ms) and self.cutoff_speed_ms >= 0):
            raise InputError(f"regen cut-off speed must be >= 0 m/s, got {self.cutoff_speed_ms}")
        if not 0.0 <= self.soc_taper_fraction <= 1.0:  # also rejects NaN
            raise InputError(f"regen SOC taper fraction must be in [0, 1], got {self.soc_taper_fraction}")
        if self.soc_taper_pct is not None:
            try:
                lo, hi = (float(x) for x in self.soc_taper_pct)
            except (TypeError, ValueError):
                raise InputError(
                    f"regen SOC taper must be a pair [start, end] of percentages, got {self.soc_taper_pct!r}"
                ) from None
            if not 0.0 <= lo < hi <= 100.0:  # also rejects NaN
                raise InputError(
                    f"regen SOC taper must be [start, end] with 0 <= start < end <= 100 %, got [{lo:g}, {hi:g}]"
                )
            if math.isinf(self.max_power_w):
                raise InputError("a regen SOC taper scales the regen power limit: give a finite max_power_w")
            object.__setattr__(self, "soc_taper_pct", (lo, hi))

    @classmethod
    def from_vehicle(cls, vehicle: Any) -> RegenLimits:
        """The link of a :class:`~gbe_filters.model.vehicle.Vehicle` (efficiency eta_t * eta_r, its limit and cut-off)."""
        taper = getattr(vehicle, "regen_soc_taper_pct", None)
        return cls(
            float(vehicle.eta_traction) * float(vehicle.eta_regen),
            float(vehicle.regen_max_w),
            float(vehicle.regen_min_speed_ms),
            None if taper is None else (float(taper[0]), float(taper[1])),
            float(getattr(vehicle, "regen_soc_taper_fraction", 0.0)),
        )

    @property
    def lossless(self) -> bool:
        """True for the paper's behaviour (every joule of negative energy is returned)."""
        return self.efficiency == 1.0 and self.max_power_w == math.inf and self.cutoff_speed_ms == 0.0

    def bound(
        self,
        energy_j: np.ndarray,
        time_s: np.ndarray,
        speed_ms: np.ndarray,
        soc_pct: np.ndarray | float | None = None,
    ) -> np.ndarray:
        """Battery energy (J) of road-load energies ``energy_j`` driven in ``time_s`` at ``speed_ms`` (module docstring).

        ``soc_pct``: the state of charge (percent) per element, for the taper; None or NaN = unknown (no taper).
        """
        e = np.asarray(energy_j, dtype=float)
        if self.lossless:
            return e
        regen = np.maximum(self.efficiency * e, self._cap(time_s, soc_pct))
        regen = np.where(np.asarray(speed_ms) < self.cutoff_speed_ms, 0.0, regen)
        return np.where(e < 0.0, regen, e)

    def slope(
        self,
        energy_j: np.ndarray,
        time_s: np.ndarray,
        speed_ms: np.ndarray,
        soc_pct: np.ndarray | float | None = None,
    ) -> np.ndarray:
        """d(bounded energy) / d(road-load energy): 1, ``efficiency`` or 0 (linearisation, std); ``soc_pct`` as in :meth:`bound`."""
        e = np.asarray(energy_j, dtype=float)
        if self.lossless:
            return np.ones_like(e)
        capped = (self.efficiency * e < self._cap(time_s, soc_pct)) | (
            np.asarray(speed_ms) < self.cutoff_speed_ms
        )
        return np.where(e < 0.0, np.where(capped, 0.0, self.efficiency), 1.0)

    def taper_fraction_slope(
        self,
        energy_j: np.ndarray,
        time_s: np.ndarray,
        speed_ms: np.ndarray,
        soc_pct: np.ndarray | float | None,
    ) -> np.ndarray:
        """d(bounded energy) / d(``soc_taper_fraction``) (J per unit fraction, <= 0): ``-max_power_w x time_s`` where the
        tapered limit holds (``x`` the state of charge's place in the taper, 0 at ``start``, 1 at ``end`` and above),
        0 elsewhere, without a taper, and for None or NaN.  Raising the fraction left at the end lowers the limit's
        hold by that much: what an online estimator learns the fraction from (linearised, issue 22)."""
        e = np.asarray(energy_j, dtype=float)
        if self.soc_taper_pct is None or soc_pct is None or self.lossless:
            return np.zeros(np.broadcast(e, np.asarray(time_s)).shape)
        lo, hi = self.soc_taper_pct
        s = np.asarray(soc_pct, dtype=float)
        with np.errstate(invalid="ignore"):
            x = np.where(np.isnan(s), 0.0, np.clip((s - lo) / (hi - lo), 0.0, 1.0))
        t = np.asarray(time_s, dtype=float)
        held = (
            (e < 0.0)
            & (self.efficiency * e < self._cap(t, soc_pct))
            & (np.asarray(speed_ms) >= self.cutoff_speed_ms)
        )
        return np.where(held, -self.max_power_w * x * t, 0.0)

    def taper(self, soc_pct: np.ndarray | float | None) -> np.ndarray | float:
        """The fraction of the power limit left at ``soc_pct`` (1 without a taper, for None and for NaN)."""
        if self.soc_taper_pct is None or soc_pct is None:
            return 1.0
        lo, hi = self.soc_taper_pct
        s = np.asarray(soc_pct, dtype=float)
        x = np.clip((s - lo) / (hi - lo), 0.0, 1.0)
        f = 1.0 - (1.0 - self.soc_taper_fraction) * x
        return np.where(np.isnan(s), 1.0, f)

    def _cap(self, time_s: np.ndarray, soc_pct: np.ndarray | float | None = None) -> np.ndarray:
        """Most negative energy the (SOC-tapered) power limit allows in ``time_s`` (-inf without a limit)."""
        if math.isinf(self.max_power_w):
            return np.full(np.shape(time_s), -np.inf)
        return -self.max_power_w * self.taper(soc_pct) * np.asarray(time_s, dtype=float)

    def to_dict(self) -> dict:
        d: dict[str, Any] = {
            "efficiency": self.efficiency,
            "max_power_w": self.max_power_w if math.isfinite(self.max_power_w) else None,
            "cutoff_speed_ms": self.cutoff_speed_ms,
        }
        if self.soc_taper_pct is not None:
            d["soc_taper_pct"] = list(self.soc_taper_pct)
            d["soc_taper_fraction"] = self.soc_taper_fraction
        return d


LOSSLESS = RegenLimits()
"""The paper's link: every joule of negative road-load energy returns to the battery."""
