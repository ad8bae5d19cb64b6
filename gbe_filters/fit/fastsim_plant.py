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
the steepest climbs.  The temperature range is [-5, 35] C: FASTSim's cabin
heats below its set-point and cools above it with a kink in between, which
the grey-box's quintic in T (``b_-1i``) follows to 2.9% of the power at 5 m/s
over [-5, 35] but only to 4.4% over [-10, 40].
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
HVAC_KEY = "veh.hvac.LumpedCabin.history.pwr_aux_for_hvac_watts"
SPEED_KEY = "veh.history.speed_ach_meters_per_second"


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
    file's; the air density is FASTSim's constant 1.2 kg/m^3; the traction
    efficiency is the product of the battery, transmission and peak motor
    efficiencies (used for the tail-wind drag sets S1-S2 and to tell traction
    from regeneration); FASTSim's own cabin model replaces an HVAC law.
    """
    import yaml  # a dependency of fastsim

    d = yaml.safe_load(_vehicle_yaml(_base_name(name)))
    ch = d["chassis"]
    bev = d.get("pt_type", {}).get("BEV")
    if bev is None:
        raise FastsimError(f"FASTSim vehicle {name!r} is not a battery-electric vehicle")
    eta = _scalar_eff(bev["res"].get("eff_interp"), 0.97) * _scalar_eff(
        bev["transmission"].get("eff_interp"), 0.98
    )
    em = bev["em"].get("eff_interp_achieved", {}).get("data", {}).get("values")
    eta *= max(em) if em else 0.93
    return Vehicle(
        name=f"fastsim:{name}",
        description=f"FASTSim 3.1 vehicle {name}",
        source=f"fastsim:{name}",
        kerb_mass_kg=float(d["mass_kilograms"]),
        payload_kg=FASTSIM_PAYLOAD_KG,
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
) -> dict[str, np.ndarray]:
    """Drive FASTSim vehicle ``name`` over a trace; returns per-step arrays.

    Keys: ``t``, ``speed_ms`` (achieved), ``power_w`` (battery terminal
    power, discharge positive), ``hvac_w``.  ``temperature_c`` and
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
    hv = df[HVAC_KEY].to_numpy(dtype=float) if HVAC_KEY in df.columns else np.zeros(n)
    return {
        "t": t,
        "speed_ms": df[SPEED_KEY].to_numpy(dtype=float),
        "power_w": df[POWER_KEY].to_numpy(dtype=float),
        "hvac_w": hv,
    }


def cycle_energy(run: dict[str, np.ndarray], start: int = 0) -> float:
    """Battery energy (J) of a :func:`run_cycle` result from step ``start`` on (power times step length)."""
    dt = np.diff(run["t"])
    return float(np.sum(run["power_w"][start + 1 :] * dt[start:]))


def _cruise(
    name: str, v: float, t_c: float, m: float, g: float, w: float, cfg: CruiseConfig, dist: float
) -> float:
    ramp = v / cfg.accel_ms2
    n = int(math.ceil((ramp + cfg.warmup_s + cfg.window_s) / cfg.dt_s)) + 1
    t = np.arange(n) * cfg.dt_s
    speed = np.minimum(t * cfg.accel_ms2, v)
    grade = np.where(t <= ramp, 0.0, g)  # accelerate on the flat: the climb at full speed is the power limit
    rel = 1.0 + w / v
    run = run_cycle(name, t, speed, t_c, grade, m, rel * abs(rel))
    k0 = n - 1 - int(round(cfg.window_s / cfg.dt_s))
    e = cycle_energy(run, k0)
    return e / (t[-1] - t[k0]) * dist / v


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
) -> np.ndarray:
    """Steady-state battery energy (J per ``distance``) of FASTSim cruises, one run per point (module docstring).

    Arguments broadcast; ``vehicle`` is a :func:`fastsim_vehicle` record.
    ``progress(n)`` is called once per row of the broadcast result (e.g. per
    training set).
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
        out[i] = _cruise(name, *(float(a[i]) for a in flat), cfg, distance)  # type: ignore[call-arg, arg-type]  # 5 floats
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
