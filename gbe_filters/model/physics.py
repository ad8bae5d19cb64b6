"""Physics baseline of the paper, Section II (eq 1-5, 11, 21, Table I).

All functions are vectorised: every argument broadcasts against the others.
Units: speed and wind in m/s (wind positive = headwind), temperature in deg C,
mass in kg, road grade in degrees, energy in J, power in W.

The paper vehicle preset
------------------------
The paper prints ``c1 = 0.015, c2 = 0.0095, c3 = 0.001`` and omits C_D, rho, A.
With v in m/s, ``c2 = 0.0095`` gives a rolling coefficient of
``0.015 + 0.0095 * 13**2 = 1.62`` at 13 m/s -- a misprint (it only makes sense
with speed in units of 100 km/h).  We keep c1 and c3 as printed and infer the
two unknowns ``c2`` (in s^2/m^2) and ``k = 0.5 * C_D * rho * A`` from the four
Baseline cells of Tables VI and VII (500 m at 13 m/s, m = 1000 kg, grade 0):

====================  =========
cell                  Baseline
====================  =========
T = 15 C, w = 0       131.2 kJ
T = -5 C, w = 0       177.7 kJ
T = 15 C, w = -12     122.0 kJ
T = 15 C, w = 5       141.9 kJ
====================  =========

Each cell is linear in (c2, k) once the HVAC power is fixed (eq 11), so a
relative least-squares fit of the 4x2 system gives ``c2 = 1.6082e-5 s^2/m^2``
(= 0.0124 per (100 km/h)^2, the same order as the printed 0.0095 per
(100 km/h)^2) and ``k = 0.12293 kg/m``.  The cells are then reproduced to within
0.94% (see ``tests/test_physics.py``).  Only the product C_D*rho*A is
identifiable; we split it as rho = 1.225 kg/m^3 (ISA sea level) and C_D = 0.28
(Nissan Leaf), giving A = 0.7168 m^2.

The simple model (eq 21) has a fixed rolling coefficient ``f_r`` and no HVAC
or wind.  Tables VI and VII print 110.1 and 108.4 kJ for the same conditions
(they should be equal); least squares over both gives ``f_r = 0.020153``, which
reproduces each within 0.8%.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import InputError
from gbe_filters.model.parameters import UNIT_DISTANCE_M

G = 9.81
"""Gravitational acceleration (m/s^2)."""


HvacMethod = Literal["eq11", "table1"]

AirDensityLaw = Literal["constant", "ideal-gas"]
AIR_DENSITY_LAWS: tuple[str, ...] = ("constant", "ideal-gas")
"""How the air density of eq (3) depends on the ambient temperature (see :func:`air_density_ratio`)."""

AIR_REFERENCE_C = 15.0
"""Temperature (deg C) at which a vehicle's ``rho`` holds under the ``"ideal-gas"`` law (the ISA's 15 C)."""

ZERO_C_K = 273.15
"""0 deg C in kelvin."""


def air_density_ratio(temperature: ArrayLike, law: str = "constant") -> np.ndarray:
    """rho(T) / rho at :data:`AIR_REFERENCE_C`: 1 for ``"constant"``, ``T_ref / T`` (kelvin) for ``"ideal-gas"``.

    The ideal gas at a fixed pressure (``rho = p / (R_s T)``): 11 % denser at -5 C than at 25 C.  The
    paper's eq (3) takes rho constant (and its car keeps it, Tables VI-VII); the pressure's change with
    altitude and weather is not modelled (a constant offset the online estimator takes up).
    """
    t = np.asarray(temperature, dtype=float)
    if law == "constant":
        return np.ones_like(t)
    if law == "ideal-gas":
        return (ZERO_C_K + AIR_REFERENCE_C) / (ZERO_C_K + t)
    raise InputError(f"unknown air density law {law!r} (use one of {', '.join(AIR_DENSITY_LAWS)})")


@dataclass(frozen=True)
class VehicleParams:
    """Physical constants of the baseline model (eq 2, 3).

    Attributes
    ----------
    c1, c2, c3 : float
        Rolling-resistance constants of eq (2): f = (c1 + c2 v^2)(1 - c3 T),
        c2 in s^2/m^2.
    cd, rho, area : float
        Drag coefficient, air density (kg/m^3) and frontal area (m^2) of eq (3).
    hvac : {"eq11", "table1"}
        Which HVAC power law the baseline uses (eq 11 by default).
    air_density_law : {"constant", "ideal-gas"}
        ``rho`` everywhere, or ``rho`` at 15 C scaled by :func:`air_density_ratio` (our extension).
    """

    c1: float = 0.015
    c2: float = 1.6082274e-05
    c3: float = 0.001
    cd: float = 0.28
    rho: float = 1.225
    area: float = 0.7167678
    hvac: HvacMethod = "eq11"
    air_density_law: AirDensityLaw = "constant"

    @property
    def k_aero(self) -> float:
        """Aerodynamic constant 0.5 * C_D * rho * A (kg/m)."""
        return 0.5 * self.cd * self.rho * self.area

    def to_dict(self) -> dict:
        d = asdict(self)
        if self.air_density_law == "constant":  # as before the law existed (model files, cache keys)
            del d["air_density_law"]
        return d


PAPER_VEHICLE = VehicleParams()
"""The paper vehicle with c2 and C_D*rho*A inferred from Tables VI-VII."""

SIMPLE_ROLLING_COEFF = 0.0201528
"""Fixed rolling coefficient f_r of the simple model (eq 21), fitted to 110.1/108.4 kJ."""


def hvac_power(temperature: ArrayLike, method: HvacMethod = "eq11") -> np.ndarray:
    """HVAC power P_d in W as a function of ambient temperature (deg C).

    ``"eq11"`` is the paper's 5th-order fit (eq 11), continuous over [-20, 50];
    ``"table1"`` the piecewise quadratics of Table I.  Both are printed in kW.
    """
    t = np.asarray(temperature, dtype=float)
    if method == "eq11":
        kw = 1.7 - 0.07 * t - 1e-4 * t**2 + 9.6e-5 * t**3 + 2.6e-7 * t**4 - 2.8e-8 * t**5
    elif method == "table1":
        kw = np.where(
            t < 5.0,
            1.8 - 0.063 * t - 0.0015 * t**2,
            np.where(t < 35.0, 2.0 - 0.13 * t + 0.004 * t**2, -3.8 + 0.27 * t - 0.0027 * t**2),
        )
    else:
        raise InputError(f"unknown HVAC method {method!r} (use 'eq11' or 'table1')")
    return 1000.0 * kw


# eq (11) as polynomial coefficients in T (W), lowest order first; used by the grey-box.
HVAC_EQ11_COEFFS_W = 1000.0 * np.array([1.7, -0.07, -1e-4, 9.6e-5, 2.6e-7, -2.8e-8])


def drag_force(
    speed: ArrayLike,
    wind: ArrayLike,
    params: VehicleParams = PAPER_VEHICLE,
    temperature: ArrayLike | None = None,
) -> np.ndarray:
    """Aerodynamic force of eq (3) with the physical sign: ``0.5 C_D rho A v_r |v_r|``.

    A tailwind faster than the car (v_r < 0) pushes it (negative force).  ``temperature`` (deg C):
    the air's, for ``params.air_density_law``; None = the reference density ``rho``.
    """
    vr = np.asarray(speed, dtype=float) + np.asarray(wind, dtype=float)
    force = params.k_aero * vr * np.abs(vr)
    if temperature is None or params.air_density_law == "constant":
        return force
    return force * air_density_ratio(temperature, params.air_density_law)


def baseline_energy(
    speed: ArrayLike,
    temperature: ArrayLike,
    mass: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    params: VehicleParams = PAPER_VEHICLE,
    distance: float = UNIT_DISTANCE_M,
    hvac: HvacMethod | None = None,
) -> np.ndarray:
    """Steady-state energy (J) to drive ``distance`` at constant speed, eq (5).

    E = [m g (f cos(th) + sin(th)) + 0.5 C_D rho A v_r|v_r| + P_d / v] d,
    f = (c1 + c2 v^2)(1 - c3 T)  (eq 2), P_d from eq (11) or Table I.
    """
    v = np.asarray(speed, dtype=float)
    force = road_load_force(v, temperature, mass, grade_deg, wind, params)
    pd = hvac_power(np.asarray(temperature, dtype=float), hvac or params.hvac)
    return (force + pd / v) * distance  # eq (4)-(5)


def road_load_force(
    speed: ArrayLike,
    temperature: ArrayLike,
    mass: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    params: VehicleParams = PAPER_VEHICLE,
) -> np.ndarray:
    """Steady-state propulsion force F_p of eq (1): rolling (eq 2), gravity and drag (eq 3), in N."""
    v = np.asarray(speed, dtype=float)
    t = np.asarray(temperature, dtype=float)
    m = np.asarray(mass, dtype=float)
    th = np.deg2rad(np.asarray(grade_deg, dtype=float))
    f = (params.c1 + params.c2 * v**2) * (1.0 - params.c3 * t)  # eq (2)
    return m * G * (f * np.cos(th) + np.sin(th)) + drag_force(v, wind, params, t)  # eq (1), (3)


def simple_energy(
    speed: ArrayLike,
    mass: ArrayLike,
    grade_deg: ArrayLike,
    params: VehicleParams = PAPER_VEHICLE,
    rolling_coeff: float = SIMPLE_ROLLING_COEFF,
    distance: float | np.ndarray = UNIT_DISTANCE_M,  # one, or one per speed
) -> np.ndarray:
    """The "simple model" of eq (21): fixed rolling coefficient, no HVAC, no wind."""
    v = np.asarray(speed, dtype=float)
    m = np.asarray(mass, dtype=float)
    th = np.deg2rad(np.asarray(grade_deg, dtype=float))
    return (m * G * (rolling_coeff * np.cos(th) + np.sin(th)) + params.k_aero * v**2) * distance


def physics_theta(params: VehicleParams = PAPER_VEHICLE, distance: float = UNIT_DISTANCE_M) -> np.ndarray:
    """Exact main-regime sub-parameters (eq 12) implied by the baseline (eq 5, 8).

    Table II gives the term of each order of v; with cos(th) = 1 and the HVAC
    law of eq (11) the 21 sub-parameters (order of
    :data:`gbe_filters.model.greybox.PARAM_NAMES`) are::

        b_-1i = d * P_d coefficients (eq 11)
        b_01 = g c1 d,  b_02 = -g c1 c3 d,  b_03 = g d,  b_06 = k d
        b_12 = 2 k d
        b_21 = g c2 d,  b_22 = -g c2 c3 d,  b_23 = k d
        all others (b_04, b_05, b_11, b_13, b_24, b_25, b_31) = 0

    with k = 0.5 C_D rho A.  Useful as a reference and for fast tests; the
    trained model comes from :mod:`gbe_filters.fit.training`.
    """
    d = float(distance)
    k = params.k_aero
    th = np.zeros(21)
    th[0:6] = HVAC_EQ11_COEFFS_W * d
    th[6] = G * params.c1 * d
    th[7] = -G * params.c1 * params.c3 * d
    th[8] = G * d
    th[11] = k * d
    th[13] = 2.0 * k * d
    th[15] = G * params.c2 * d
    th[16] = -G * params.c2 * params.c3 * d
    th[17] = k * d
    return th
