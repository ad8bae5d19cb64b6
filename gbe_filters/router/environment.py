"""The environment over the network: per-edge temperature and headwind (paper Section V.C).

The environment is :class:`gbe_filters.model.environment.Environment` (wind as a
speed and the compass direction it blows *from*: ``wind_from="N"`` is the
paper's "north to south").  On an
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

from dataclasses import dataclass

import numpy as np

from gbe_filters.model.environment import Environment
from gbe_filters.model.wind import bearing
from gbe_filters.model.wind import headwind as _headwind

DEFAULT_LOCAL_RADIUS_M = 2000.0
"""Radius of the local field, as in the paper's case study."""


def headwind(direction: np.ndarray, env: Environment) -> np.ndarray:
    """Headwind w (m/s, positive against the motion) averaged along edges with mean tangents (n, 2).

    ``|u| W cos(from - heading)``: :func:`gbe_filters.model.wind.headwind` times the
    straightness ``|u| <= 1`` of the edge (chord / shape length).  With
    heading = atan2(u_x, u_y) this is the dot product
    ``W (u_x sin(from) + u_y cos(from))`` -- no per-edge trigonometry.
    """
    phi = np.deg2rad(env.wind_from_deg)
    return env.wind_speed_ms * (direction[:, 0] * np.sin(phi) + direction[:, 1] * np.cos(phi))


def headwind_reference(direction: np.ndarray, env: Environment) -> np.ndarray:
    """:func:`headwind` through :func:`gbe_filters.model.wind.headwind` and the edge bearings (for tests)."""
    straight = np.hypot(direction[:, 0], direction[:, 1])
    return straight * _headwind(
        env.wind_speed_ms, env.wind_from_deg, bearing(direction[:, 0], direction[:, 1])
    )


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
