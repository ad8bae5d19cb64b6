"""Driving environment over the network: temperature, mass, wind (paper Section V.C).

Wind is given as a speed and the compass direction it blows *from*
(meteorological convention: ``wind_from="N"`` or ``0`` is the paper's "north to
south"; parsing and the headwind formula are :mod:`gbe_filters.wind`'s).  On an
edge with mean tangent u = chord / shape length (x east, y north) the model's
w (positive = headwind) is ``|u| W cos(from - heading(u))``: a car driving
north into a north wind has w = +W, and on a curved edge w is the
length-average of the headwind along it (the chord carries the integral of
the unit tangent).

A *local field* (paper: "updated within a limited area centred at the eco
vehicle, 2 km radius") applies one environment to the edges whose mid point is
within ``radius_m`` of a centre and the base environment elsewhere.  The mass
is the vehicle's and always applies everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import InputError
from ..wind import bearing, parse_direction
from ..wind import headwind as _headwind

DEFAULT_LOCAL_RADIUS_M = 2000.0
"""Radius of the local field, as in the paper's case study."""


@dataclass(frozen=True)
class Environment:
    """Conditions for routing.

    Attributes
    ----------
    temperature_c : ambient temperature, deg C
    mass_kg : vehicle mass, kg
    wind_ms : wind speed, m/s (>= 0)
    wind_from_deg : direction the wind blows from, degrees clockwise from north
    """

    temperature_c: float = 20.0
    mass_kg: float = 1000.0
    wind_ms: float = 0.0
    wind_from_deg: float = 0.0

    @classmethod
    def make(
        cls,
        temperature_c: float = 20.0,
        mass_kg: float = 1000.0,
        wind_ms: float = 0.0,
        wind_from: str | float = 0.0,
    ) -> Environment:
        """Build with ``wind_from`` as a compass name or degrees."""
        return cls(float(temperature_c), float(mass_kg), float(wind_ms), parse_direction(wind_from))

    def updated(self, **changes) -> Environment:
        """A copy with fields changed; ``wind_from`` (name or degrees) is accepted too."""
        if "wind_from" in changes:
            changes["wind_from_deg"] = parse_direction(changes.pop("wind_from"))
        unknown = set(changes) - {"temperature_c", "mass_kg", "wind_ms", "wind_from_deg"}
        if unknown:
            raise InputError(f"unknown environment field(s): {sorted(unknown)}")
        return replace(self, **{k: float(v) for k, v in changes.items() if v is not None})

    def check(self) -> None:
        """Reject NaN/inf and a negative wind speed (direction carries the sign)."""
        vals = (self.temperature_c, self.mass_kg, self.wind_ms, self.wind_from_deg)
        if not all(np.isfinite(vals)):
            raise InputError(f"environment has a NaN or inf value: {self}")
        if self.wind_ms < 0:
            raise InputError("wind speed must be >= 0 (give the direction it blows from with wind_from)")



def headwind(direction: np.ndarray, env: Environment) -> np.ndarray:
    """Headwind w (m/s, positive against the motion) averaged along edges with mean tangents (n, 2).

    ``|u| W cos(from - heading)``: :func:`gbe_filters.wind.headwind` times the
    straightness |u| <= 1 of the edge (chord / shape length).
    """
    straight = np.hypot(direction[:, 0], direction[:, 1])
    return straight * _headwind(env.wind_ms, env.wind_from_deg, bearing(direction[:, 0], direction[:, 1]))


@dataclass(frozen=True)
class LocalField:
    """An environment applied within ``radius_m`` of ``center_xy``."""

    env: Environment
    center_xy: tuple[float, float]
    radius_m: float = DEFAULT_LOCAL_RADIUS_M

    def mask(self, points_xy: np.ndarray) -> np.ndarray:
        c = np.asarray(self.center_xy, dtype=float)
        return np.hypot(points_xy[:, 0] - c[0], points_xy[:, 1] - c[1]) <= self.radius_m


def edge_conditions(
    direction: np.ndarray, midpoint_xy: np.ndarray, base: Environment, local: LocalField | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per-edge temperature and headwind (the mass is global: ``base.mass_kg``)."""
    temp = np.full(direction.shape[0], base.temperature_c)
    wind = headwind(direction, base)
    if local is not None:
        inside = local.mask(midpoint_xy)
        temp[inside] = local.env.temperature_c
        wind[inside] = headwind(direction[inside], local.env)
    return temp, wind
