"""Battery-side baseline: eq (1)-(5) with a drivetrain between battery and wheel.

The paper's baseline (eq 5, :func:`gbe_filters.model.physics.baseline_energy`) is
the energy at the wheel plus the HVAC energy, with regeneration counted as
fully recovered.  What a battery (and its CAN current sensor) sees is::

    F_w  = m g (f cos th + sin th) + 0.5 C_D rho A v_r|v_r| + b v          eq (1)-(3)
    P_w  = F_w v                                                           wheel power
    P_b  = P_w / eta_t                                   if P_w >= 0     (traction)
         = max(eta_r P_w, -P_regen_max)                  if P_w < 0, v >= v_cut
         = 0                                             if P_w < 0, v < v_cut (friction brakes)
    E_b  = (P_b + P_aux + P_d(T)) d / v                                     eq (4)-(5)

with f the rolling coefficient of eq (2) and b the vehicle's speed-linear
road-load term.  For the paper vehicle (efficiencies 1, no limit, no
auxiliary power, eq 11) this is eq (5) exactly, bit for bit.

Where the grey-box is exact and where it approximates
-----------------------------------------------------
In traction (F_w >= 0) the battery energy is eq (5) divided by eta_t plus the
constant P_aux d / v: the grey-box structure of eq (10)/(12) holds exactly with
every sub-parameter divided by eta_t and ``b_-11`` raised by ``P_aux d`` (the
speed-linear term goes to ``b_11``).  Once the wheel power changes sign -- downhill
grades steeper than the rolling and drag forces, or a tailwind pushing -- the
battery sees eta_r P_w instead of P_w / eta_t: a kink in the energy as a
function of grade, speed, mass and wind that no polynomial of eq (12) has.
Regeneration limits and the low-speed cut-off add further kinks.  The
validation (:mod:`gbe_filters.fit.validation`) therefore reports the traction
region (exact up to cos th = 1 and the quintic HVAC fit) apart from the
regeneration region, where the fitted polynomial is a least-squares
compromise between the two slopes.
"""

from __future__ import annotations

from typing import cast

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.model.physics import UNIT_DISTANCE_M, road_load_force
from gbe_filters.model.vehicle import PAPER, Vehicle


def wheel_force(
    speed: ArrayLike,
    temperature: ArrayLike,
    mass: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    vehicle: Vehicle = PAPER,
) -> np.ndarray:
    """Steady-state propulsion force at the wheel, eq (1)-(3) plus the speed-linear road-load term (N)."""
    v = np.asarray(speed, dtype=float)
    force = road_load_force(v, temperature, mass, grade_deg, wind, vehicle.params)
    if vehicle.rolling_linear_n_per_ms != 0.0:
        force = force + vehicle.rolling_linear_n_per_ms * v
    return force


def battery_force(force: ArrayLike, speed: ArrayLike, vehicle: Vehicle = PAPER) -> np.ndarray:
    """Wheel force seen at the battery (N, = battery power / v): traction / eta_t, regeneration eta_r, limit, cut-off."""
    fw = np.asarray(force, dtype=float)
    if vehicle.lossless:
        return fw
    v = np.asarray(speed, dtype=float)
    regen = fw * vehicle.eta_regen
    if np.isfinite(vehicle.regen_max_w):
        regen = np.maximum(regen, -vehicle.regen_max_w / np.maximum(v, 1e-9))
    if vehicle.regen_min_speed_ms > 0.0:
        regen = np.where(v >= vehicle.regen_min_speed_ms, regen, 0.0)
    return np.where(fw >= 0.0, fw / vehicle.eta_traction, regen)


def device_power(temperature: ArrayLike, vehicle: Vehicle = PAPER) -> np.ndarray:
    """Auxiliary base power plus HVAC power at the ambient temperature (W)."""
    pd = vehicle.hvac.power(temperature)
    return pd + vehicle.aux_w if vehicle.aux_w != 0.0 else pd


def battery_energy(
    speed: ArrayLike,
    temperature: ArrayLike,
    mass: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    vehicle: Vehicle = PAPER,
    distance: float = UNIT_DISTANCE_M,
) -> np.ndarray:
    """Steady-state battery energy (J, discharge positive) to drive ``distance`` at constant speed.

    Eq (1)-(5) with the drivetrain of the module docstring; equals
    :func:`gbe_filters.model.physics.baseline_energy` for a lossless vehicle with
    the paper's laws.
    """
    v = np.asarray(speed, dtype=float)
    fb = battery_force(wheel_force(v, temperature, mass, grade_deg, wind, vehicle), v, vehicle)
    return (fb + device_power(temperature, vehicle) / v) * distance  # eq (4)-(5)


def battery_power(
    speed: ArrayLike,
    temperature: ArrayLike,
    mass: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    vehicle: Vehicle = PAPER,
) -> np.ndarray:
    """Steady-state battery power (W) at ``speed`` (>= 0; at standstill only the devices draw)."""
    v = np.asarray(speed, dtype=float)
    fb = battery_force(wheel_force(v, temperature, mass, grade_deg, wind, vehicle), v, vehicle)
    return fb * v + device_power(temperature, vehicle)


def traction_region(
    speed: ArrayLike,
    temperature: ArrayLike,
    mass: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    vehicle: Vehicle = PAPER,
) -> np.ndarray:
    """True where the wheel force is >= 0 (the battery energy is then exactly polynomial in v)."""
    return wheel_force(speed, temperature, mass, grade_deg, wind, vehicle) >= 0.0


def traction_speed_floor(
    temperature: ArrayLike,
    mass: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    speed_range: tuple[float, float],
    vehicle: Vehicle = PAPER,
    iterations: int = 40,
) -> np.ndarray:
    """Lowest speed in ``speed_range`` with wheel force >= 0 per environment (NaN if none).

    The steady-state wheel force grows with speed (rolling, drag and the
    speed-linear term all do), so the traction speeds of an environment are
    an interval [floor, v_max]; the floor is found by bisection.
    """
    lo_v, hi_v = (float(x) for x in speed_range)
    env = cast(  # the 4 environment arrays, one shape
        tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (temperature, mass, grade_deg, wind))),
    )
    lo = np.full(env[0].shape, lo_v)
    hi = np.full(env[0].shape, hi_v)
    ok_lo = wheel_force(lo, *env, vehicle) >= 0.0
    ok_hi = wheel_force(hi, *env, vehicle) >= 0.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        up = wheel_force(mid, *env, vehicle) >= 0.0
        hi = np.where(up, mid, hi)
        lo = np.where(up, lo, mid)
    return np.where(ok_lo, lo_v, np.where(ok_hi, hi, np.nan))
