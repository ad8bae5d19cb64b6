"""FASTSim 3.1 as a plant: battery energy of constant-speed cruises and of driven traces.

FASTSim (NREL, ``pip install "gbe-filters[fastsim]"``) is imported lazily, so
the core installs and runs without it; every entry point raises a one-line
:class:`~gbe_filters.errors.FastsimError` when it is missing.  Its bundled
vehicles (``fastsim.Vehicle.list_resources()``) carry a lumped cabin with an
HVAC controller and a battery thermal model; a cycle carries ambient
temperature and grade per step.

Plant quantities
----------------
Battery power is FASTSim's ``res.pwr_out_electrical_watts`` (terminal power:
traction, auxiliaries and HVAC -- what a V*I sensor measures), integrated with
the step length.

Constant-speed cruises (:func:`cruise_energy`, the training and held-out data
of ``gbe fit --vehicle fastsim:NAME``): for each (v, T, m, grade, w) one run
that accelerates on the flat at :attr:`CruiseConfig.accel_ms2` to v and holds it on the grade; the
energy per unit distance is the mean battery power over the last
:attr:`CruiseConfig.window_s` seconds times d / v, after
:attr:`CruiseConfig.warmup_s` seconds in which the cabin (starting at
FASTSim's set-point) and its HVAC controller settle.  The HVAC controller
limit-cycles (about +-1.2 kW at -5 C), so the window is long.  Mass is
FASTSim's ``mass_kilograms``, grade the cycle's per-step grade (rise/run).
FASTSim has no wind input: a headwind w at the constant speed v is the drag of
``C_D (1 + w/v)|1 + w/v|`` at v -- exact for the aerodynamic force while the
speed is constant (the acceleration phase, outside the window, sees the
modified drag too).

Limits of FASTSim 3.1 that set the plant's ranges (:data:`FASTSIM_RANGES`):
a steady descent whose regeneration exceeds the battery's current charge
limit stops the simulation with an error instead of blending in friction
brakes, so the grade range is [0, 4] degrees and the wind range keeps the
wheel force positive; the speed range stops below the motor's power limit on
the steepest climbs.  The temperature range is [-5, 35] C.

What a fit identifies beside the sub-parameters (:func:`training_vehicle`,
issue 22): the drivetrain from acceleration and braking runs
(:func:`drivetrain_samples`), the HVAC power as a law in temperature and
speed with its own standstill value (:func:`device_samples`,
:mod:`gbe_filters.model.device`) and the cabin warm-up
(:func:`warmup_samples`).  The sub-parameters are then trained on propulsion
alone (``cruise_energy(..., propulsion=True)``): battery power less HVAC and
auxiliary power.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import FastsimError
from gbe_filters.model.hvac import HvacLaw
from gbe_filters.model.physics import UNIT_DISTANCE_M
from gbe_filters.model.vehicle import Vehicle

log = logging.getLogger(__name__)

FASTSIM_RANGES: dict[str, tuple[float, float]] = {
    "temperature_c": (-5.0, 35.0),
    "grade_deg": (0.0, 4.0),
    "wind_ms": (-10.0, 10.0),
    "speed_ms": (5.0, 28.0),
}
"""Training and validity ranges of a FASTSim vehicle (module docstring)."""
FASTSIM_PAYLOAD_KG = (0.0, 300.0)
"""Mass range on top of the FASTSim file's ``mass_kilograms`` (its test mass)."""

POWER_KEY = "veh.pt_type.BEV.res.history.pwr_out_electrical_watts"
SPEED_KEY = "veh.history.speed_ach_meters_per_second"
CABIN_KEY = "veh.cabin.LumpedCabin.history.temperature_kelvin"


@dataclass(frozen=True)
class CruiseConfig:
    """How a constant-speed cruise is driven and measured (module docstring)."""

    accel_ms2: float = 0.5
    warmup_s: float = 300.0
    window_s: float = 600.0
    dt_s: float = 1.0


def _fastsim():
    try:
        import fastsim
    except ImportError:
        raise FastsimError(
            'FASTSim is not installed: pip install "gbe-filters[fastsim]" (fastsim 3.1)'
        ) from None
    return fastsim


def resource_names() -> list[str]:
    """FASTSim's bundled vehicles, as ``fastsim.Vehicle.list_resources()`` names them (without ``.yaml``)."""
    fs = _fastsim()
    return [
        str(p)[: -len(".yaml")] if str(p).endswith(".yaml") else str(p) for p in fs.Vehicle.list_resources()
    ]


def _base_name(name: str) -> str:
    base = name[: -len(".yaml")] if name.endswith(".yaml") else name
    names = resource_names()
    if base not in names:
        raise FastsimError(f"unknown FASTSim vehicle {name!r} (FASTSim has: {', '.join(names)})")
    return base


@lru_cache(maxsize=16)
def _vehicle_yaml(base: str) -> str:
    return _fastsim().Vehicle.from_resource(base + ".yaml").to_yaml()


def vehicle_dict(name: str) -> dict[str, Any]:
    """The FASTSim vehicle ``name`` in FASTSim's own dict form (``Vehicle.to_dict``, a fresh copy)."""
    fs = _fastsim()
    return fs.Vehicle.from_yaml(_vehicle_yaml(_base_name(name)), skip_init=False).to_dict()


def fastsim_vehicle(name: str) -> Vehicle:
    """A :class:`~gbe_filters.model.vehicle.Vehicle` record of the FASTSim vehicle ``name`` with the FASTSim plant's ranges.

    Mass, C_D, frontal area, rolling coefficient and auxiliary power are the
    file's; the air density is FASTSim's constant 1.2 kg/m^3; the rotational
    mass factor is the wheels' (:func:`rotational_mass_factor`).  The
    efficiencies here are the record's first guess -- transmission times peak
    motor efficiency for both directions: the battery's internal efficiency
    is not in it (FASTSim's terminal power, which the plant measures, never
    sees those losses).  :func:`training_vehicle` replaces them with the ones
    identified from acceleration and braking runs and adds the HVAC law and
    the cabin warm-up fitted to FASTSim's own cabin.
    """
    import yaml  # a dependency of fastsim

    d = yaml.safe_load(_vehicle_yaml(_base_name(name)))
    ch = d["chassis"]
    bev = d.get("pt_type", {}).get("BEV")
    if bev is None:
        raise FastsimError(f"FASTSim vehicle {name!r} is not a battery-electric vehicle")
    eta = _scalar_eff(bev["transmission"].get("eff_interp"), 0.98)
    em = bev["em"].get("eff_interp_achieved", {}).get("data", {}).get("values")
    eta *= max(em) if em else 0.93
    return Vehicle(
        name=f"fastsim:{name}",
        description=f"FASTSim 3.1 vehicle {name}",
        source=f"fastsim:{name}",
        kerb_mass_kg=float(d["mass_kilograms"]),
        payload_kg=FASTSIM_PAYLOAD_KG,
        rotational_mass_factor=rotational_mass_factor(name),
        cd=float(ch["drag_coef"]),
        area_m2=float(ch["frontal_area_square_meters"]),
        rho=1.2,
        c1=float(ch["wheel_rr_coef"]),
        c2=0.0,
        c3=0.0,
        eta_traction=min(eta, 1.0),
        eta_regen=min(eta, 1.0),
        aux_w=float(d.get("pwr_aux_base_watts", 0.0)),
        hvac=HvacLaw("none"),
        **FASTSIM_RANGES,  # type: ignore[arg-type]  # its keys are the four range fields (pairs)
    )


def _scalar_eff(x: Any, default: float) -> float:
    if isinstance(x, (int, float)):
        return float(x)
    if isinstance(x, dict) and isinstance(x.get("Constant"), (int, float)):
        return float(x["Constant"])
    return default


def _fastsim_name(vehicle: Vehicle) -> str:
    if not vehicle.source.startswith("fastsim:"):
        raise FastsimError(f"vehicle {vehicle.name!r} is not a FASTSim vehicle (use --vehicle fastsim:NAME)")
    return vehicle.source[len("fastsim:") :]


def run_cycle(
    name: str,
    time_s: ArrayLike,
    speed_ms: ArrayLike,
    temperature_c: ArrayLike,
    grade_deg: ArrayLike = 0.0,
    mass_kg: float | None = None,
    drag_scale: float = 1.0,
    allow_trace_miss: bool = False,
    cabin_start_c: float | None = None,
) -> dict[str, np.ndarray]:
    """Drive FASTSim vehicle ``name`` over a trace; returns per-step arrays.

    Keys: ``t``, ``speed_ms`` (achieved), ``power_w`` (battery terminal
    power, discharge positive), ``hvac_w``, ``cabin_c`` (cabin air
    temperature, deg C; NaN for a vehicle without a cabin model).
    ``cabin_start_c``: the cabin's temperature at the start (default
    FASTSim's, the set-point; a cold-soaked car starts at ambient).  ``temperature_c`` and
    ``grade_deg`` may be per step or scalars.  ``allow_trace_miss`` lets
    FASTSim fall behind a trace its motor cannot follow (FASTSim's
    ``trace_miss_opts = "Allow"``; the default is FASTSim's error).  Raises
    :class:`~gbe_filters.errors.FastsimError` with FASTSim's reason if the run fails.
    """
    fs = _fastsim()
    t = np.asarray(time_s, dtype=float)
    n = t.size
    v = np.broadcast_to(np.asarray(speed_ms, dtype=float), (n,))
    temp = np.broadcast_to(np.asarray(temperature_c, dtype=float), (n,))
    grade = np.tan(np.deg2rad(np.broadcast_to(np.asarray(grade_deg, dtype=float), (n,))))
    d = vehicle_dict(name)
    if mass_kg is not None:
        d["mass_kilograms"] = float(mass_kg)
    if drag_scale != 1.0:
        d["chassis"]["drag_coef"] = float(d["chassis"]["drag_coef"]) * drag_scale
    cabin = d.get("cabin")
    if cabin_start_c is not None and isinstance(cabin, dict) and "LumpedCabin" in cabin:
        st = cabin["LumpedCabin"]["state"]
        st["temperature_kelvin"] = st["temp_prev_kelvin"] = float(cabin_start_c) + 273.15
    try:
        cyc = fs.Cycle.from_dict(
            {
                "init_elev_meters": 0.0,
                "time_seconds": t.tolist(),
                "speed_meters_per_second": v.tolist(),
                "grade": grade.tolist(),
                "temp_amb_air_kelvin": (temp + 273.15).tolist(),
                "pwr_solar_load_watts": [0.0] * n,
            }
        )
        params = None
        if allow_trace_miss:
            sp = fs.SimParams.default().to_dict()
            sp["trace_miss_opts"] = "Allow"
            params = fs.SimParams.from_dict(sp)
        sd = fs.SimDrive(fs.Vehicle.from_dict(d), cyc, params)
        sd.run()
        df = sd.to_dataframe()
    except Exception as exc:  # FASTSim raises RuntimeError/ValueError with a long Rust backtrace
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        first = next((ln for ln in lines if "exceed" in ln or "speed" in ln), lines[0] if lines else "")
        raise FastsimError(f"FASTSim run of {name!r} failed: {first[:200]}") from None
    hv = np.zeros(n)
    for col in hvac_columns(df.columns):
        hv = hv + df[col].to_numpy(dtype=float)
    cab = df[CABIN_KEY].to_numpy(dtype=float) - 273.15 if CABIN_KEY in df.columns else np.full(n, np.nan)
    return {
        "t": t,
        "speed_ms": df[SPEED_KEY].to_numpy(dtype=float),
        "power_w": df[POWER_KEY].to_numpy(dtype=float),
        "hvac_w": hv,
        "cabin_c": cab,
    }


def hvac_columns(columns: Any) -> list[str]:
    """FASTSim history columns of HVAC electrical power: ``veh.hvac.<kind>.history.pwr_aux_for*_watts``.

    ``LumpedCabin``: one (``pwr_aux_for_hvac_watts``); ``LumpedCabinAndRES``: the cabin's and the
    battery's (``pwr_aux_for_cab_hvac_watts``, ``pwr_aux_for_res_hvac_watts``); requested powers excluded.
    """
    return [
        c
        for c in map(str, columns)
        if c.startswith("veh.hvac.")
        and ".history.pwr_aux_for" in c
        and c.endswith("_watts")
        and "_req_" not in c
    ]


def _hvac_params(d: dict) -> dict | None:
    """The parameters of a FASTSim record's HVAC controller (any kind), or None without one."""
    hv = d.get("hvac")
    if isinstance(hv, dict) and len(hv) == 1:
        params = next(iter(hv.values()))
        return params if isinstance(params, dict) else None
    return None


def cycle_energy(run: dict[str, np.ndarray], start: int = 0) -> float:
    """Battery energy (J) of a :func:`run_cycle` result from step ``start`` on (power times step length)."""
    dt = np.diff(run["t"])
    return float(np.sum(run["power_w"][start + 1 :] * dt[start:]))


def _cruise(
    name: str,
    v: float,
    t_c: float,
    m: float,
    g: float,
    w: float,
    cfg: CruiseConfig,
    dist: float,
    propulsion: bool = False,
) -> float:
    ramp = v / cfg.accel_ms2
    n = int(math.ceil((ramp + cfg.warmup_s + cfg.window_s) / cfg.dt_s)) + 1
    t = np.arange(n) * cfg.dt_s
    speed = np.minimum(t * cfg.accel_ms2, v)
    # accelerate on the flat, climb from the first step at full speed: the climb at full speed is the power
    # limit.  The ramp ends inside a step unless v / accel is a whole number of steps; a climb starting in
    # that step would need the last acceleration and the climb at once (FASTSim's trace-miss error)
    full = math.ceil(ramp / cfg.dt_s - 1e-9) * cfg.dt_s
    grade = np.where(t <= full, 0.0, g)
    rel = 1.0 + w / v
    run = run_cycle(name, t, speed, t_c, grade, m, rel * abs(rel))
    if propulsion:  # battery power less the HVAC power and the auxiliary base power
        run = {**run, "power_w": run["power_w"] - run["hvac_w"] - _aux_w(name)}
    k0 = n - 1 - int(round(cfg.window_s / cfg.dt_s))
    e = cycle_energy(run, k0)
    return e / (t[-1] - t[k0]) * dist / v


def _aux_w(name: str) -> float:
    return float(vehicle_dict(name).get("pwr_aux_base_watts", 0.0))


def cruise_energy(
    vehicle: Vehicle,
    speed: ArrayLike,
    temperature: ArrayLike,
    mass: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    distance: float = UNIT_DISTANCE_M,
    progress: Callable[[int], object] | None = None,  # its return value is ignored
    config: CruiseConfig | None = None,
    propulsion: bool = False,
) -> np.ndarray:
    """Steady-state battery energy (J per ``distance``) of FASTSim cruises, one run per point (module docstring).

    Arguments broadcast; ``vehicle`` is a :func:`fastsim_vehicle` record.
    ``progress(n)`` is called once per row of the broadcast result (e.g. per
    training set).  ``propulsion``: the battery energy less FASTSim's HVAC
    power and the auxiliary base power (what a device-law model's road-load
    sub-parameters are trained on).
    """
    name = _fastsim_name(vehicle)
    cfg = config or CruiseConfig()
    arrs = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (speed, temperature, mass, grade_deg, wind))
    )
    shape = arrs[0].shape
    flat = [a.reshape(-1) for a in arrs]
    out = np.empty(flat[0].size)
    per_row = shape[-1] if len(shape) > 1 else 1
    for i in range(out.size):
        out[i] = _cruise(name, *(float(a[i]) for a in flat), cfg, distance, propulsion)  # type: ignore[call-arg, arg-type]  # 5 floats
        if progress is not None and (i + 1) % per_row == 0:
            progress(1)
    log.debug("FASTSim %s: %d cruises", name, out.size)
    return out.reshape(shape)


def regen_power_limit(name: str) -> float:
    """The smaller of the motor's and the battery's power limits of FASTSim vehicle ``name`` (W)."""
    bev = vehicle_dict(name)["pt_type"]["BEV"]
    return float(min(bev["em"]["pwr_out_max_watts"], bev["res"]["pwr_out_max_watts"]))


def soften_braking(
    t: ArrayLike, speed: ArrayLike, mass_kg: float, regen_limit_w: float, share: float = 0.8
) -> np.ndarray:
    """A speed trace whose decelerations FASTSim 3.1 can regenerate.

    FASTSim 3.1's BEV stops with an error when a deceleration asks the motor
    for more regenerative power than its limit instead of blending in the
    friction brakes.  Here each step's speed drop is capped at
    ``share * regen_limit_w * dt / (m v)`` (the kinetic power the motor can
    take); the softened trace stays at or above the original and rejoins it
    after the braking.  Battery energy is barely affected -- the excess was
    friction-braked anyway -- but the softened braking covers a little more
    distance.
    """
    tt = np.asarray(t, dtype=float)
    v = np.asarray(speed, dtype=float).copy()
    for k in range(1, v.size):
        dt = tt[k] - tt[k - 1]
        floor = v[k - 1] - share * regen_limit_w * dt / (mass_kg * max(v[k - 1], 1.0))
        if v[k] < floor:
            v[k] = max(floor, 0.0)
    return v


def standard_cycle(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(time s, speed m/s) of one of FASTSim's bundled cycles (``udds``, ``hwfet``)."""
    fs = _fastsim()
    known = [str(p)[:-4] for p in fs.Cycle.list_resources() if str(p).endswith(".csv")]
    if name not in known:
        raise FastsimError(f"unknown FASTSim cycle {name!r} (FASTSim has: {', '.join(known)})")
    d = fs.Cycle.from_resource(f"{name}.csv").to_dict()
    return np.asarray(d["time_seconds"], dtype=float), np.asarray(d["speed_meters_per_second"], dtype=float)


DEVICE_TEMPERATURES_C = tuple(float(x) for x in np.linspace(-5.0, 35.0, 17))
"""Ambient temperatures of the HVAC-law training runs (the plant's temperature range, 2.5 K apart)."""
DEVICE_SPEEDS_MS = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 11.0, 14.0, 18.0, 22.0, 28.0)
"""Speeds of the HVAC-law training runs (standing, and over the law's knots)."""


def device_samples(
    vehicle: Vehicle,
    temperatures_c: tuple[float, ...] = DEVICE_TEMPERATURES_C,
    speeds_ms: tuple[float, ...] = DEVICE_SPEEDS_MS,
    config: CruiseConfig | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """FASTSim's steady HVAC power on a grid of (T, v): (temperatures, speeds, HVAC power W), flattened.

    One run per point, flat, FASTSim's mass, the cabin starting at its
    set-point: the HVAC power averaged over the window of a cruise
    (:class:`CruiseConfig`; at ``v = 0`` the car stands throughout).  The
    training data of :func:`gbe_filters.model.device.fit_device_law`.
    """
    name = _fastsim_name(vehicle)
    cfg = config or CruiseConfig()
    tt, vv, pp = [], [], []
    for tc in temperatures_c:
        for v in speeds_ms:
            ramp = v / cfg.accel_ms2
            n = int(math.ceil((ramp + cfg.warmup_s + cfg.window_s) / cfg.dt_s)) + 1
            t = np.arange(n) * cfg.dt_s
            run = run_cycle(name, t, np.minimum(t * cfg.accel_ms2, v), tc)
            k0 = n - 1 - int(round(cfg.window_s / cfg.dt_s))
            tt.append(tc)
            vv.append(v)
            pp.append(float(np.mean(run["hvac_w"][k0:])))
    return np.array(tt), np.array(vv), np.array(pp)


def setpoint_c(vehicle: Vehicle) -> float:
    """The cabin set-point of a FASTSim vehicle (its HVAC controller's ``te_set``), deg C (22 without one)."""
    hv = _hvac_params(vehicle_dict(_fastsim_name(vehicle)))
    for key in ("te_set_kelvin", "te_set_cab_kelvin"):
        if hv is not None and isinstance(hv.get(key), (int, float)):
            return float(hv[key]) - 273.15
    return 22.0


WARMUP_TEMPERATURES_C = (-5.0, 0.0, 5.0, 10.0, 15.0)
WARMUP_SPEEDS_MS = (0.0, 8.0, 20.0)


def warmup_samples(vehicle: Vehicle, duration_s: float = 1800.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cold-soaked against warm starts: (kelvin below the set-point, extra HVAC energy J, time to 90 % of it s).

    For each ambient temperature of :data:`WARMUP_TEMPERATURES_C` and speed
    of :data:`WARMUP_SPEEDS_MS` two runs of ``duration_s``: the cabin
    starting at ambient and at the set-point; the difference of their HVAC
    energy is the warm-up energy (heating the cabin, less the smaller loss
    while it is cold).
    """
    name = _fastsim_name(vehicle)
    sp = setpoint_c(vehicle)
    dk, de, t90 = [], [], []
    t = np.arange(0.0, duration_s + 1.0)
    for tc in WARMUP_TEMPERATURES_C:
        for v in WARMUP_SPEEDS_MS:
            speed = np.minimum(t * 0.5, v)
            cold = run_cycle(name, t, speed, tc, cabin_start_c=tc)
            warm = run_cycle(name, t, speed, tc)
            extra = np.cumsum(np.diff(t) * (cold["hvac_w"][1:] - warm["hvac_w"][1:]))
            dk.append(sp - tc)
            de.append(float(extra[-1]))
            t90.append(float(t[1 + int(np.searchsorted(extra, 0.9 * extra[-1]))]) if extra[-1] > 0 else 0.0)
    return np.array(dk), np.array(de), np.array(t90)


def drivetrain_samples(vehicle: Vehicle) -> dict[str, float]:
    """Traction and regeneration efficiencies of a FASTSim vehicle, identified from acceleration/braking runs.

    Runs on the flat at FASTSim's mass, cabin at its set-point: from rest to
    10, 18 and 26 m/s at 0.6, 1.0 and 1.4 m/s^2, a 20 s hold, and braking
    to rest at the same rates.  The wheel power is the vehicle record's
    physics (rolling resistance, drag at FASTSim's air density, the
    kinetic power with the rotating wheels' inertia); the battery's
    propulsion power is its terminal power less HVAC and auxiliary power.
    ``eta_traction`` = wheel energy / battery energy over the steps that
    accelerate; ``regen_efficiency`` = battery energy / wheel energy over
    the steps that brake (wheel to terminal, what the grey-box's
    regeneration link is: ``eta_traction * eta_regen``).
    """
    name = _fastsim_name(vehicle)
    aux = _aux_w(name)
    m = vehicle.kerb_mass_kg
    wheel_in = batt_in = wheel_out = batt_out = 0.0
    for v_top in (10.0, 18.0, 26.0):
        for a in (0.6, 1.0, 1.4):
            t_acc = v_top / a
            t = np.arange(0.0, 2.0 * t_acc + 20.0 + 11.0)
            speed = np.clip(np.minimum(t * a, v_top - (t - t_acc - 20.0) * a), 0.0, v_top)
            run = run_cycle(name, t, speed, setpoint_c(vehicle))
            v = run["speed_ms"]
            dt = np.diff(t)
            acc = np.diff(v) / dt
            vm = 0.5 * (v[1:] + v[:-1])
            road = m * 9.81 * vehicle.c1 + vehicle.rolling_linear_n_per_ms * vm + vehicle.k_aero * vm * vm
            wheel = (road + vehicle.rotational_mass_factor * m * acc) * vm
            batt = run["power_w"][1:] - run["hvac_w"][1:] - aux
            up, down = acc > 0.05, (acc < -0.05) & (wheel < 0)
            wheel_in += float(np.sum(wheel[up] * dt[up]))
            batt_in += float(np.sum(batt[up] * dt[up]))
            wheel_out += float(np.sum(wheel[down] * dt[down]))
            batt_out += float(np.sum(batt[down] * dt[down]))
    return {"eta_traction": wheel_in / batt_in, "regen_efficiency": batt_out / wheel_out}


def rotational_mass_factor(name: str) -> float:
    """1 + n I / (r^2 m) of a FASTSim vehicle record (its wheels' inertia, count and radius, its mass)."""
    d = vehicle_dict(name)
    ch = d["chassis"]
    inertia = float(ch.get("wheel_inertia_kilogram_square_meters") or 0.0)
    n = float(ch.get("num_wheels") or 4)
    r = float(ch.get("wheel_radius_meters") or 0.0)
    if inertia <= 0 or r <= 0:
        return 1.0
    return 1.0 + n * inertia / (r * r * float(d["mass_kilograms"]))


def training_vehicle(vehicle: Vehicle) -> Vehicle:
    """The FASTSim record with what is identified from FASTSim runs: drivetrain, HVAC law, cabin warm-up.

    * ``eta_traction`` and ``eta_regen`` from :func:`drivetrain_samples`
      (``eta_regen`` = regeneration efficiency / ``eta_traction``, so that the
      grey-box's regeneration link ``eta_t eta_r`` is the measured one);
    * a :class:`~gbe_filters.model.device.DeviceLaw` fitted to
      :func:`device_samples` around FASTSim's set-point, the smoothing width
      chosen among 0.5, 1, 2 and 4 K by the fit's residual;
    * a :class:`~gbe_filters.model.device.WarmUp` from :func:`warmup_samples`:
      capacity = least squares of warm-up energy on kelvin below the set-point
      through the origin, power = energy / time to 90 % of it (0.9 of it drawn
      in that time), over the runs.

    A vehicle without a FASTSim cabin model keeps its record's values and no law.
    """
    from gbe_filters.model.device import WarmUp, fit_device_law
    from gbe_filters.model.hvac import HvacLaw

    name = _fastsim_name(vehicle)
    dtr = drivetrain_samples(vehicle)
    eta_t = min(max(dtr["eta_traction"], 0.5), 1.0)
    eta_r = min(max(dtr["regen_efficiency"] / eta_t, 0.0), 1.0)
    changes: dict[str, Any] = {"eta_traction": eta_t, "eta_regen": eta_r}
    if _hvac_params(vehicle_dict(name)) is not None:
        t, v, p = device_samples(vehicle)
        sp = setpoint_c(vehicle)
        fits = [fit_device_law(t, v, p, setpoint_c=sp, smoothing_k=s) for s in (0.5, 1.0, 2.0, 4.0)]
        law = min(fits, key=lambda f: f[1])[0]
        dk, de, t90 = warmup_samples(vehicle)
        cap = max(float(dk @ de / (dk @ dk)), 0.0)
        ok = t90 > 0
        power = float(0.9 * np.sum(de[ok]) / np.sum(t90[ok])) if ok.any() else 4000.0
        changes |= {"device": law, "hvac": HvacLaw("none"), "warmup": WarmUp(cap, max(power, 1.0))}
    return vehicle.with_changes(**changes)
