"""Device power as its own law: HVAC power over time in ambient temperature and speed, and cabin warm-up.

Our extension of the paper (issue 22).  The paper's eq (10)-(12) puts the
auxiliary devices into the road-load polynomial as ``b_-1(T) / v`` -- a power
that depends on temperature only.  A real cabin loses heat by forced
convection, so its HVAC power grows with speed, and it has a value of its own
at standstill; a grey-box trained on battery energy then pushes the
speed-dependent heat into the road-load sub-parameters (``b0_2 m T``,
``b2_2 m T``) and a measured HVAC column counts it twice.  A
:class:`DeviceLaw` keeps it apart:

    P_hvac(T, v) = U(v) * g(T),   g(T) = a_h H + b_h H^2 + a_c C + b_c C^2

with ``H = S(T_set - T)`` and ``C = S(T - T_set)`` the heating and cooling
ramps around the cabin set-point (``S`` a smoothed ``max(x, 0)``, width
``smoothing_k``; a resistance heater is linear in the temperature difference,
a vapour-compression cooler's coefficient of performance falls as the
difference grows, hence the squares) and ``U(v)`` the cabin's relative heat
conductance against speed: piecewise linear on :attr:`DeviceLaw.speed_knots_ms`,
1 at the reference knot, and its own value ``standstill_shape`` below
``stop_speed_ms`` (the stopped car's natural convection is not the limit of
the moving car's forced convection -- FASTSim's cabin has a separate
heat-transfer coefficient for it).  No closed form of ``U`` is assumed: the
flat-plate correlations behind it switch from laminar to turbulent flow
with speed, so the law keeps a table.

The law is trained from the plant's HVAC power alone
(:func:`fit_device_law`), separately from propulsion: a model with a device
law has its road-load sub-parameters trained on battery power minus device
power, so they carry no HVAC.  In a replay the law gives the HVAC power of
every sample that has no measured HVAC power; where the log measures it, the
measurement replaces the law (nothing is counted twice).  The vehicle's
auxiliary base power ``aux_w`` is drawn beside either.

Cabin warm-up: a cabin that starts below its set-point must first be heated.
:class:`WarmUp` draws the energy ``capacity_j_per_k * (T_set - T_cabin,0)``
(electrical joules per kelvin: the cabin's heat capacity over the heater's
efficiency) at ``power_w`` on top of the law from the trip's start until it
is spent.  The cabin's start temperature comes from the log where it has one
(:attr:`gbe_filters.drivers.telemetry.Telemetry.cabin_c`; its first reading
within :data:`WARMUP_LOOKAHEAD_S` of the trip's start, the warm-up starting there), else the ambient
temperature after a pause in the telemetry of at least :data:`WARMUP_PARK_S`,
else the set-point (no warm-up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import VehicleError

SPEED_KNOTS_MS = (1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 18.0, 28.0)
"""Default knots of the speed shape ``U(v)`` (m/s); constant beyond the last one."""
REFERENCE_SPEED_MS = 8.0
"""``U`` is 1 at this knot: ``g(T)`` is the HVAC power at 8 m/s (29 km/h)."""
STOP_SPEED_MS = 0.85
"""Default speed below which the car counts as standing (m/s, ~3 km/h; FASTSim 3.1's cabin switches to its
standing heat-transfer coefficient between 0.8 and 0.9 m/s, measured)."""

WARMUP_PARK_S = 7200.0
"""A pause in the telemetry at least this long (s) is a park after which the cabin is at ambient temperature.

Two hours: the time constant of a parked cabin is its heat capacity over its standing
conductance (FASTSim's 2016 Leaf: 75 kJ/K over ~136 W/K, about 9 minutes), so after two
hours the cabin has reached ambient whatever it started at (sunshine aside)."""

WARMUP_LOOKAHEAD_S = 60.0
"""A trip whose first sample has no cabin temperature takes the first reading within this many seconds (s)."""


def _finite(name: str, x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
        raise VehicleError(f"device {name} must be a finite number (got {x!r})")
    return float(x)


def ramps(temperature: ArrayLike, setpoint_c: float, smoothing_k: float) -> np.ndarray:
    """``[H, H^2, C, C^2]`` per temperature, shape (..., 4) (module docstring)."""
    t = np.asarray(temperature, dtype=float)
    s = smoothing_k
    h = s * np.logaddexp(0.0, (setpoint_c - t) / s)
    c = s * np.logaddexp(0.0, (t - setpoint_c) / s)
    return np.stack([h, h * h, c, c * c], axis=-1)


@dataclass(frozen=True)
class DeviceLaw:
    """HVAC power in ambient temperature and speed (module docstring); validated on construction.

    Attributes
    ----------
    setpoint_c : float
        Cabin set-point (deg C).
    smoothing_k : float
        Width of the smoothed switch between heating and cooling (K, > 0).
    temperature_coeffs : (float, float, float, float)
        ``a_h`` (W/K), ``b_h`` (W/K^2), ``a_c`` (W/K), ``b_c`` (W/K^2): g(T) at the reference speed.
    speed_knots_ms : tuple of float
        Knots of ``U(v)`` (m/s, increasing, > ``stop_speed_ms``).
    speed_shape : tuple of float
        ``U`` at the knots (>= 0).
    standstill_shape : float
        ``U`` while standing (>= 0).
    stop_speed_ms : float
        Below this speed the car counts as standing (m/s, >= 0).
    """

    setpoint_c: float = 22.0
    smoothing_k: float = 1.0
    temperature_coeffs: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    speed_knots_ms: tuple[float, ...] = SPEED_KNOTS_MS
    speed_shape: tuple[float, ...] = tuple(1.0 for _ in SPEED_KNOTS_MS)
    standstill_shape: float = 1.0
    stop_speed_ms: float = STOP_SPEED_MS

    def __post_init__(self) -> None:
        for name in ("setpoint_c", "smoothing_k", "standstill_shape", "stop_speed_ms"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        for name in ("temperature_coeffs", "speed_knots_ms", "speed_shape"):
            x = getattr(self, name)
            if not isinstance(x, (list, tuple)):
                raise VehicleError(f"device {name} must be a list of numbers (got {x!r})")
            object.__setattr__(self, name, tuple(_finite(f"{name}[{i}]", v) for i, v in enumerate(x)))
        if len(self.temperature_coeffs) != 4:
            raise VehicleError(
                f"device temperature_coeffs must have 4 entries (got {len(self.temperature_coeffs)})"
            )
        k, u = self.speed_knots_ms, self.speed_shape
        if len(k) < 2 or len(u) != len(k):
            raise VehicleError(
                f"device speed_knots_ms and speed_shape need >= 2 entries each, equally many (got {len(k)}, {len(u)})"
            )
        if any(b <= a for a, b in zip(k, k[1:])) or k[0] <= self.stop_speed_ms:
            raise VehicleError("device speed_knots_ms must increase and start above stop_speed_ms")
        if min(u) < 0 or self.standstill_shape < 0:
            raise VehicleError("device speed_shape and standstill_shape must be >= 0")
        if self.smoothing_k <= 0 or self.stop_speed_ms < 0:
            raise VehicleError("device smoothing_k must be > 0 K and stop_speed_ms >= 0 m/s")
        # physical bounds: a car's HVAC, not a power station (keeps every prediction finite)
        bounds = (
            (-40.0 <= self.setpoint_c <= 60.0, "setpoint_c must lie in [-40, 60] C"),
            (
                self.smoothing_k <= 20.0 and self.stop_speed_ms <= 5.0,
                "smoothing_k must be <= 20 K and stop_speed_ms <= 5 m/s",
            ),
            (
                max(map(abs, self.temperature_coeffs)) <= 1e5,
                "temperature_coeffs must lie within +-1e5 (W/K, W/K^2)",
            ),
            (k[-1] <= 100.0, "speed_knots_ms must be <= 100 m/s"),
            (
                max(u) <= 100.0 and self.standstill_shape <= 100.0,
                "speed_shape and standstill_shape must be <= 100",
            ),
        )
        for ok, msg in bounds:
            if not ok:
                raise VehicleError(f"device {msg}")

    def shape(self, speed: ArrayLike) -> np.ndarray:
        """``U(v)``: piecewise linear on the knots, flat outside them, ``standstill_shape`` below the stop speed."""
        v = np.asarray(speed, dtype=float)
        moving = np.interp(v, self.speed_knots_ms, self.speed_shape)
        return np.where(v < self.stop_speed_ms, self.standstill_shape, moving)

    def temperature_power(self, temperature: ArrayLike) -> np.ndarray:
        """``g(T)``: HVAC power (W) at ``U = 1``."""
        r = ramps(temperature, self.setpoint_c, self.smoothing_k)
        return np.maximum(r @ np.asarray(self.temperature_coeffs), 0.0)

    def basis(self, temperature: ArrayLike, speed: ArrayLike) -> np.ndarray:
        """``U(v) [H, H^2, C, C^2]``, shape (..., 4): the law is ``max(basis @ temperature_coeffs, 0)``.

        Linear in the coefficients: what an online estimator learns them through.
        """
        r = ramps(temperature, self.setpoint_c, self.smoothing_k)
        return self.shape(speed)[..., None] * r

    def power(self, temperature: ArrayLike, speed: ArrayLike) -> np.ndarray:
        """HVAC power (W) at ambient ``temperature`` (deg C) and ``speed`` (m/s), broadcast."""
        return self.shape(speed) * self.temperature_power(temperature)

    def to_dict(self) -> dict:
        return {
            "setpoint_c": self.setpoint_c,
            "smoothing_k": self.smoothing_k,
            "temperature_coeffs": list(self.temperature_coeffs),
            "speed_knots_ms": list(self.speed_knots_ms),
            "speed_shape": list(self.speed_shape),
            "standstill_shape": self.standstill_shape,
            "stop_speed_ms": self.stop_speed_ms,
        }

    @classmethod
    def from_dict(cls, d: Any) -> DeviceLaw:
        if not isinstance(d, dict):
            raise VehicleError("device must be an object")
        known = {
            "setpoint_c",
            "smoothing_k",
            "temperature_coeffs",
            "speed_knots_ms",
            "speed_shape",
            "standstill_shape",
            "stop_speed_ms",
        }
        unknown = sorted(set(d) - known)
        if unknown:
            raise VehicleError(f"unknown device field(s): {', '.join(unknown)}")
        return cls(**d)


WARMUP_MAX_J_PER_K = 1e7
"""Largest accepted warm-up capacity (J/K): 100 times a car cabin's (65-75 kJ/K in FASTSim's)."""
WARMUP_MAX_W = 1e6
"""Largest accepted warm-up power (W)."""


@dataclass(frozen=True)
class WarmUp:
    """Cabin warm-up: extra electrical energy per kelvin the cabin starts below its set-point.

    Attributes
    ----------
    capacity_j_per_k : float
        Electrical energy per kelvin of warm-up (J/K, >= 0): the cabin's heat capacity over the heater's efficiency.
    power_w : float
        Power at which it is drawn on top of the steady law (W, > 0).
    """

    capacity_j_per_k: float = 0.0
    power_w: float = 4000.0

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "capacity_j_per_k", _finite("warmup capacity_j_per_k", self.capacity_j_per_k)
        )
        object.__setattr__(self, "power_w", _finite("warmup power_w", self.power_w))
        if not (0 <= self.capacity_j_per_k <= WARMUP_MAX_J_PER_K and 0 < self.power_w <= WARMUP_MAX_W):
            raise VehicleError(
                f"warmup capacity_j_per_k must be in [0, {WARMUP_MAX_J_PER_K:g}] J/K and power_w in "
                f"(0, {WARMUP_MAX_W:g}] W"
            )

    def energy_j(self, cabin_start_c: float, setpoint_c: float) -> float:
        """Warm-up energy (J) of a cabin starting at ``cabin_start_c`` (0 at or above the set-point, or unknown)."""
        if not math.isfinite(cabin_start_c):
            return 0.0
        return self.capacity_j_per_k * max(setpoint_c - cabin_start_c, 0.0)

    def drawn_j(self, total_j: float, elapsed_s: ArrayLike) -> np.ndarray:
        """Warm-up energy drawn (J) by ``elapsed_s`` seconds after the start: ``min(total, power * t)``."""
        return np.minimum(total_j, self.power_w * np.maximum(np.asarray(elapsed_s, dtype=float), 0.0))

    def to_dict(self) -> dict:
        return {"capacity_j_per_k": self.capacity_j_per_k, "power_w": self.power_w}


def fit_device_law(
    temperature_c: ArrayLike,
    speed_ms: ArrayLike,
    hvac_w: ArrayLike,
    *,
    setpoint_c: float,
    smoothing_k: float,
    speed_knots_ms: tuple[float, ...] = SPEED_KNOTS_MS,
    stop_speed_ms: float = STOP_SPEED_MS,
    iterations: int = 30,
) -> tuple[DeviceLaw, float]:
    """Least-squares :class:`DeviceLaw` of measured HVAC power samples; returns (law, RMS residual in W).

    ``U(v) g(T)`` is bilinear: alternating least squares (g with U fixed,
    then U with g fixed: each step linear), U normalised to 1 at
    :data:`REFERENCE_SPEED_MS` (or the knot nearest to it).  The samples
    should span the temperature range at standstill and at speeds over the
    knots (the FASTSim plant's :func:`gbe_filters.fit.fastsim_plant.device_samples`).
    """
    t = np.asarray(temperature_c, dtype=float).ravel()
    v = np.asarray(speed_ms, dtype=float).ravel()
    y = np.asarray(hvac_w, dtype=float).ravel()
    if not (t.size == v.size == y.size) or t.size < 12:
        raise VehicleError("fit_device_law needs at least 12 samples of equal length")
    knots = np.asarray(speed_knots_ms, dtype=float)
    stop = v < stop_speed_ms
    # hat functions of the knots (moving samples), one column per knot, plus the standstill column
    hats = np.zeros((v.size, knots.size + 1))
    vm = np.clip(v, knots[0], knots[-1])
    idx = np.clip(np.searchsorted(knots, vm, side="right") - 1, 0, knots.size - 2)
    w = (vm - knots[idx]) / (knots[idx + 1] - knots[idx])
    rows = np.flatnonzero(~stop)
    hats[rows, idx[rows]] = 1.0 - w[rows]
    hats[rows, idx[rows] + 1] += w[rows]
    hats[stop, knots.size] = 1.0
    r = ramps(t, setpoint_c, smoothing_k)
    u = np.ones(knots.size + 1)
    g = np.zeros(4)
    ref = int(np.argmin(np.abs(knots - REFERENCE_SPEED_MS)))
    for _ in range(iterations):
        shape = hats @ u
        g = np.linalg.lstsq(r * shape[:, None], y, rcond=None)[0]
        gt = r @ g
        u = np.linalg.lstsq(hats * gt[:, None], y, rcond=None)[0]
        u = np.maximum(u, 0.0)
        if u[ref] > 0:
            g, u = g * u[ref], u / u[ref]
    resid = y - (hats @ u) * np.maximum(r @ g, 0.0)
    law = DeviceLaw(
        setpoint_c=setpoint_c,
        smoothing_k=smoothing_k,
        temperature_coeffs=tuple(float(x) for x in g),  # type: ignore[arg-type]  # four entries
        speed_knots_ms=tuple(float(k) for k in knots),
        speed_shape=tuple(float(x) for x in u[:-1]),
        standstill_shape=float(u[-1]),
        stop_speed_ms=stop_speed_ms,
    )
    return law, float(np.sqrt(np.mean(resid**2)))
