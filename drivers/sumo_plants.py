"""The two truth plants of the SUMO co-simulation: battery power from a driven speed profile.

``physics``
    The paper's baseline, eq (5) in force form, driven by SUMO's speed
    profile: ``P = F(v, T, m, th, w) v + P_d(T) + dKE/dt`` with
    ``F = m g (f cos th + sin th) + 0.5 C_D rho A v_r|v_r|`` (eq 1-3),
    ``f = (c1 + c2 v^2)(1 - c3 T)`` (eq 2) and ``P_d`` from eq (11); the
    kinetic term is the exact per-step change ``0.5 m (v_k^2 - v_{k-1}^2) / dt``
    (the segmenter's kinetic-energy correction then removes it exactly).
    Optional zero-mean Gaussian noise on the power, a recuperation efficiency
    applied to negative power (1 = lossless, the default) and an ageing drift:
    the rolling resistance (c1, c2) grows by ``ageing_per_km`` per km driven.

``fastsim``
    FASTSim 3.1 (optional, :mod:`gbe_filters.fit.fastsim_plant`) drives the
    whole recorded speed and grade trace at the ambient temperature once the
    route is done (its cabin and battery states run through the trip; hard
    braking softened to what FASTSim can regenerate,
    :func:`gbe_filters.fit.fastsim_plant.soften_braking`, and accelerations
    beyond its motor left to FASTSim's trace-miss handling); the
    wind's extra drag, which FASTSim does not model, is added with the
    FASTSim vehicle's C_D, A and air density and its traction efficiency
    (:func:`fastsim_trace_power`).

``sumo``
    SUMO's own electric model (emission class ``Energy``, battery device,
    ``getElectricityConsumption``), a plant nobody here wrote.  Its vehicle
    is configured from the paper preset wherever SUMO has the same parameter
    (:func:`sumo_energy_params`); the rest stays at SUMO's defaults and is what
    an estimator has to learn.  SUMO's model has no wind, so the wind's extra
    drag is added with SUMO's own aerodynamic parameters and efficiencies
    (:func:`sumo_wind_power`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.model.battery import battery_force, device_power, wheel_force
from gbe_filters.model.environment import Environment
from gbe_filters.model.physics import (
    PAPER_VEHICLE,
    VehicleParams,
    air_density_ratio,
    baseline_energy,
    hvac_power,
)
from gbe_filters.model.vehicle import Vehicle

SUMO_AIR_DENSITY = 1.2041
"""Air density hard-coded in SUMO's Energy model (kg/m^3)."""

SUMO_DEFAULT_EFFICIENCY = {"propulsionEfficiency": 0.98, "recuperationEfficiency": 0.96}
"""SUMO 1.28 defaults of the parameters the paper preset does not set (measured from its output)."""

SUMO_DEFAULT_VEHICLE = {
    "frontSurfaceArea": 2.6,
    "airDragCoefficient": 0.35,
    "rollDragCoefficient": 0.01,
    "constantPowerIntake": 100.0,
}
"""SUMO 1.28's default Energy vehicle (measured: 101.1 kJ per 500 m at 13 m/s, 303.3 kJ at 30 m/s, 1000 kg)."""

PLANTS = ("physics", "sumo", "fastsim")
DEFAULT_FASTSIM_VEHICLE = "2016 Nissan Leaf 30 kWh thrml"


def kinetic_power(
    speed: ArrayLike, prev_speed: ArrayLike, mass: ArrayLike, dt: float | np.ndarray
) -> np.ndarray:
    """Exact rate of change of kinetic energy over a step: 0.5 m (v^2 - v_prev^2) / dt (W)."""
    v, v0 = np.asarray(speed, dtype=float), np.asarray(prev_speed, dtype=float)
    return 0.5 * np.asarray(mass, dtype=float) * (v * v - v0 * v0) / dt


def physics_power(
    speed: ArrayLike,
    prev_speed: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    env: Environment,
    dt: float | np.ndarray,  # a step, or one per sample
    params: VehicleParams = PAPER_VEHICLE,
    rolling_scale: float = 1.0,
    regen_efficiency: float = 1.0,
    vehicle: Vehicle | None = None,
) -> np.ndarray:
    """Battery power (W, discharge +) of the physics plant, eq (5) in force form plus dKE/dt.

    ``baseline_energy`` per metre is ``F + P_d / v``; times v it is the road-load
    power ``F v + P_d`` (at v = 0 only the HVAC power remains).  ``rolling_scale``
    multiplies c1 and c2 (ageing); negative total power is scaled by
    ``regen_efficiency``.  With a ``vehicle`` that has a drivetrain the wheel
    power (road load plus the kinetic term, rotating masses included) passes
    its traction/regeneration split and the devices draw beside it
    (:mod:`gbe_filters.model.battery`).  Noise is added by the caller.
    """
    if vehicle is not None and not vehicle.lossless:
        return _vehicle_power(speed, prev_speed, grade_deg, wind, env, dt, vehicle, rolling_scale)
    v = np.maximum(np.asarray(speed, dtype=float), 1e-6)
    p = (
        params
        if rolling_scale == 1.0
        else replace(params, c1=params.c1 * rolling_scale, c2=params.c2 * rolling_scale)
    )
    road = baseline_energy(v, env.temperature_c, env.mass_kg, grade_deg, wind, p, distance=1.0) * v
    total = road + kinetic_power(speed, prev_speed, env.mass_kg, dt)
    return np.where(total < 0.0, total * regen_efficiency, total)


def _vehicle_power(
    speed: ArrayLike,
    prev_speed: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    env: Environment,
    dt: float | np.ndarray,  # a step, or one per sample
    vehicle: Vehicle,
    rolling_scale: float,
) -> np.ndarray:
    """Battery power of a vehicle with a drivetrain: devices + split(wheel road load + m_eff dv/dt) (W)."""
    veh = (
        vehicle
        if rolling_scale == 1.0
        else vehicle.with_changes(c1=vehicle.c1 * rolling_scale, c2=vehicle.c2 * rolling_scale)
    )
    v = np.maximum(np.asarray(speed, dtype=float), 1e-6)
    kin = kinetic_power(speed, prev_speed, env.mass_kg * veh.rotational_mass_factor, dt)
    f_wheel = wheel_force(v, env.temperature_c, env.mass_kg, grade_deg, wind, veh) + kin / v
    return battery_force(f_wheel, v, veh) * v + device_power(env.temperature_c, veh)


def sumo_energy_params(
    env: Environment,
    params: VehicleParams = PAPER_VEHICLE,
    vehicle: str = "paper",
    spec: Vehicle | None = None,
) -> dict[str, float]:
    """SUMO Energy-model vType parameters of the SUMO plant.

    ``vehicle="paper"``: from the paper preset -- mass, frontal area, drag
    coefficient, rolling coefficient ``c1 (1 - c3 T)`` (eq 2 without the c2 v^2
    term SUMO does not have) and the constant auxiliary power = HVAC power at
    the ambient temperature (eq 11).  SUMO's drive-train and recuperation
    efficiencies, rotating mass, radial drag and its air density stay at SUMO's
    values.  ``vehicle="default"``: SUMO's default Energy vehicle with the mass
    set (its other values, :data:`SUMO_DEFAULT_VEHICLE`, are SUMO's own).

    ``spec`` (``gbe sumo --vehicle``): the vType of that vehicle file -- its frontal
    area, drag and rolling coefficients, its auxiliary plus climate power at the
    ambient temperature as SUMO's constant power intake (SUMO has no speed-dependent
    consumer: a device law is taken at its moving shape 1; SUMO's air is constant, so a vehicle with the
    ``"ideal-gas"`` air density law has its drag coefficient scaled by rho(T) / rho(15 C)), and, for a vehicle
    with a drivetrain, its traction and regeneration efficiencies as SUMO's
    ``propulsionEfficiency`` and ``recuperationEfficiency``.
    """
    if vehicle == "default":
        return {"mass": env.mass_kg, **SUMO_DEFAULT_VEHICLE}
    if spec is not None:
        aux = float(device_power(env.temperature_c, spec))
        if spec.device is not None:
            aux += float(spec.device.temperature_power(env.temperature_c))
        out = {
            "mass": env.mass_kg,
            "frontSurfaceArea": spec.area_m2,
            "airDragCoefficient": spec.cd * float(air_density_ratio(env.temperature_c, spec.air_density_law)),
            "rollDragCoefficient": spec.c1 * (1.0 - spec.c3 * env.temperature_c),
            "constantPowerIntake": aux,
        }
        if not spec.lossless:
            out |= {"propulsionEfficiency": spec.eta_traction, "recuperationEfficiency": spec.eta_regen}
        return out
    return {
        "mass": env.mass_kg,
        "frontSurfaceArea": params.area,
        "airDragCoefficient": params.cd,
        "rollDragCoefficient": params.c1 * (1.0 - params.c3 * env.temperature_c),
        "constantPowerIntake": float(hvac_power(env.temperature_c, params.hvac)),
    }


def sumo_wind_power(
    speed: ArrayLike, wind: ArrayLike, base_power: ArrayLike, energy_params: dict[str, float]
) -> np.ndarray:
    """Extra battery power (W) for a wind that SUMO's Energy model does not know.

    ``0.5 rho_SUMO C_D A ((v + w)|v + w| - v^2) v`` with the plant's C_D and A
    (``energy_params`` from :func:`sumo_energy_params`), divided by SUMO's
    propulsion efficiency where the plant is driving (``base_power > 0``) and
    multiplied by its recuperation efficiency where it is recuperating (the vType's, from
    ``energy_params``, where it sets them: ``gbe sumo --vehicle``; else SUMO's defaults).
    """
    v = np.asarray(speed, dtype=float)
    vr = v + np.asarray(wind, dtype=float)
    k = 0.5 * SUMO_AIR_DENSITY * energy_params["airDragCoefficient"] * energy_params["frontSurfaceArea"]
    extra = k * (vr * np.abs(vr) - v * v) * v
    eff = {k: float(energy_params.get(k, v)) for k, v in SUMO_DEFAULT_EFFICIENCY.items()}  # the vType's own
    return np.where(
        np.asarray(base_power, dtype=float) > 0.0,
        extra / eff["propulsionEfficiency"],
        extra * eff["recuperationEfficiency"],
    )


def fastsim_trace_power(
    t: ArrayLike,
    speed: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    env: Environment,
    vehicle: str = DEFAULT_FASTSIM_VEHICLE,
) -> tuple[np.ndarray, np.ndarray]:
    """Battery power and HVAC power (W) of FASTSim vehicle ``vehicle`` driving the trace (``fastsim`` plant)."""
    from gbe_filters.fit.fastsim_plant import fastsim_vehicle, regen_power_limit, run_cycle, soften_braking

    soft = soften_braking(t, speed, env.mass_kg, regen_power_limit(vehicle))
    run = run_cycle(vehicle, t, soft, env.temperature_c, grade_deg, env.mass_kg, allow_trace_miss=True)
    rec = fastsim_vehicle(vehicle)
    v = np.asarray(speed, dtype=float)
    vr = v + np.asarray(wind, dtype=float)
    extra = rec.k_aero * (vr * np.abs(vr) - v * v) * v
    power = run["power_w"] + np.where(run["power_w"] > 0.0, extra / rec.eta_traction, extra * rec.eta_regen)
    return power, run["hvac_w"]
