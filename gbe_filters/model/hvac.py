"""Auxiliary-device power P_d(T) of a vehicle: the paper's laws (eq 11, Table I) or a parametrised one.

The paper assumes the HVAC power depends on the ambient temperature only
(Section II.A) and gives two laws for its Nissan-Leaf-derived curve: the
piecewise quadratics of Table I and their 5th-order fit, eq (11).  A real car
heats and cools towards a cabin set-point; :class:`HvacLaw` with
``law="parametric"`` models that as

    P_d(T) = base_w + heating_w_per_k * S(setpoint_c - T) + cooling_w_per_k * S(T - setpoint_c)

with ``S(x) = s log(1 + exp(x / s))`` a smoothed ``max(x, 0)`` of width
``s = smoothing_k`` kelvin (the controller's dead band and the gradual switch
from heating to ventilation to cooling).  The grey-box represents P_d by a
quintic in T (eq 12, ``b_-1i``), so a smooth law is what it can follow: with
``s`` >= 5 K the quintic fit over [-20, 50] C stays within about 2% of the
law's range (``tests/test_vehicle.py`` measures it per preset).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import VehicleError
from gbe_filters.model.physics import hvac_power

HVAC_LAWS = ("eq11", "table1", "parametric", "none")
HvacLawName = Literal["eq11", "table1", "parametric", "none"]


def smooth_ramp(x: ArrayLike, width: float) -> np.ndarray:
    """``width * log(1 + exp(x / width))``: max(x, 0) with the corner rounded over ~``width``."""
    z = np.asarray(x, dtype=float) / width
    return width * np.logaddexp(0.0, z)


HVAC_LIMITS = {
    "setpoint_c": 60.0,
    "heating_w_per_k": 10_000.0,
    "cooling_w_per_k": 10_000.0,
    "base_w": 100_000.0,
    "smoothing_k": 100.0,
}
"""Largest magnitude of each parameter of a parametric law (a bus's HVAC draws below 100 kW)."""


@dataclass(frozen=True)
class HvacLaw:
    """Auxiliary-device power as a function of ambient temperature (see module docstring).

    Attributes
    ----------
    law : {"eq11", "table1", "parametric", "none"}
        ``eq11``/``table1`` are the paper's laws (Section II.A, Table I, eq 11);
        ``parametric`` the set-point law above; ``none`` is zero power.
    setpoint_c : float
        Cabin set-point (deg C), parametric law.
    heating_w_per_k, cooling_w_per_k : float
        Electrical power per kelvin below / above the set-point (W/K, >= 0).
    base_w : float
        Power at the set-point (fans, electronics of the climate system), W >= 0.
    smoothing_k : float
        Width of the smoothed switch between heating and cooling (K, > 0).
    """

    law: HvacLawName = "eq11"
    setpoint_c: float = 21.0
    heating_w_per_k: float = 0.0
    cooling_w_per_k: float = 0.0
    base_w: float = 0.0
    smoothing_k: float = 6.0

    def __post_init__(self) -> None:
        if self.law not in HVAC_LAWS:
            raise VehicleError(f"hvac law must be one of {', '.join(HVAC_LAWS)} (got {self.law!r})")
        for name in ("setpoint_c", "heating_w_per_k", "cooling_w_per_k", "base_w", "smoothing_k"):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not np.isfinite(x):
                raise VehicleError(f"hvac {name} must be a finite number (got {x!r})")
            object.__setattr__(self, name, float(x))
        for name in ("heating_w_per_k", "cooling_w_per_k", "base_w"):
            if getattr(self, name) < 0:
                raise VehicleError(f"hvac {name} must be >= 0 (got {getattr(self, name):g})")
        if self.smoothing_k <= 0:
            raise VehicleError(f"hvac smoothing_k must be > 0 K (got {self.smoothing_k:g})")
        for name, hi in HVAC_LIMITS.items():  # finite is not enough: 1e300 W/K makes every model NaN
            if abs(getattr(self, name)) > hi:
                raise VehicleError(f"hvac {name} must be within +-{hi:g} (got {getattr(self, name):g})")

    def power(self, temperature: ArrayLike) -> np.ndarray:
        """P_d in W at ambient temperature ``temperature`` (deg C)."""
        t = np.asarray(temperature, dtype=float)
        if self.law in ("eq11", "table1"):
            return hvac_power(t, self.law)
        if self.law == "none":
            return np.zeros_like(t)
        s = self.smoothing_k
        return (
            self.base_w
            + self.heating_w_per_k * smooth_ramp(self.setpoint_c - t, s)
            + self.cooling_w_per_k * smooth_ramp(t - self.setpoint_c, s)
        )

    def to_dict(self) -> dict:
        return asdict(self)
