"""FASTSim as a plant (optional: skipped without the [fastsim] extra)."""

import numpy as np
import pytest

fastsim = pytest.importorskip("fastsim")

from gbe_filters.errors import FastsimError  # noqa: E402
from gbe_filters.fit.fastsim_plant import (  # noqa: E402
    FASTSIM_RANGES,
    CruiseConfig,
    cruise_energy,
    cycle_energy,
    fastsim_vehicle,
    resource_names,
    run_cycle,
    soften_braking,
    standard_cycle,
)
from gbe_filters.model.vehicle_file import resolve_vehicle  # noqa: E402

LEAF = "2016 Nissan Leaf 30 kWh thrml"
SHORT = CruiseConfig(warmup_s=60.0, window_s=120.0)


def test_vehicle_record_from_fastsim_file():
    assert LEAF in resource_names()
    v = resolve_vehicle(f"fastsim:{LEAF}")
    assert v == fastsim_vehicle(LEAF) and v.source == f"fastsim:{LEAF}"
    assert (
        v.kerb_mass_kg == pytest.approx(1636.03)
        and v.cd == pytest.approx(0.315)
        and v.c1 == pytest.approx(0.008)
    )
    assert 0.85 < v.eta_traction < 0.95 and v.aux_w == 250.0
    assert v.ranges["grade_deg"] == FASTSIM_RANGES["grade_deg"]
    with pytest.raises(FastsimError, match="unknown FASTSim vehicle"):
        fastsim_vehicle("2099 Flying Car")


def test_cruise_energy_responds_to_its_inputs():
    v = fastsim_vehicle(LEAF)
    base = dict(speed=15.0, temperature=23.0, mass=1700.0, grade_deg=1.0, wind=0.0)
    e0 = float(cruise_energy(v, **base, config=SHORT))
    assert 50e3 < e0 < 400e3
    for key, value in (("grade_deg", 3.0), ("mass", 1900.0), ("wind", 5.0), ("temperature", -5.0)):
        assert float(cruise_energy(v, **{**base, key: value}, config=SHORT)) > e0 * 1.02, key
    # the emulated headwind is the drag at v + w: the extra energy is close to d * 0.5 rho CdA ((v+w)^2 - v^2) / eta
    e5 = float(cruise_energy(v, **{**base, "wind": 5.0}, config=SHORT))
    extra = 500.0 * v.k_aero * (20.0**2 - 15.0**2)
    assert extra / 1.0 < e5 - e0 < extra / 0.8


def test_cycle_run_and_energy():
    t, speed = standard_cycle("hwfet")
    run = run_cycle(LEAF, t, speed, 23.0)
    assert run["power_w"].shape == t.shape and np.allclose(run["speed_ms"], speed, atol=0.1)
    kwh_100km = cycle_energy(run) / 3.6e6 / (np.trapezoid(speed, t) / 1e5)
    assert 9.0 < kwh_100km < 16.0  # FASTSim's own HWFET figure for this car: ~12.7 kWh/100 km at 23 C
    with pytest.raises(FastsimError, match="unknown FASTSim cycle"):
        standard_cycle("autobahn")


def test_soften_braking_keeps_decelerations_within_the_regen_limit():
    rng = np.random.default_rng(3)
    t = np.arange(0, 300, 0.2)
    v = np.clip(np.cumsum(rng.normal(0, 0.8, t.size)), 0, 30)
    soft = soften_braking(t, v, 1700.0, 60e3)
    dv = np.diff(soft)
    cap = 0.8 * 60e3 * 0.2 / (1700.0 * np.maximum(soft[:-1], 1.0))
    assert np.all(-dv <= cap + 1e-9) and np.all(soft >= v - 1e-12)
    assert np.array_equal(soften_braking(t, np.minimum(t, 20.0), 1700.0, 60e3), np.minimum(t, 20.0))


def test_fit_from_fastsim_and_validate_against_it(tmp_path):
    from gbe_filters.fit.training import TrainingConfig, fit_model
    from gbe_filters.fit.validation import validate
    from gbe_filters.model.greybox import GreyBoxModel

    veh = fastsim_vehicle(LEAF)
    model = fit_model(
        TrainingConfig(vehicle=veh, plant="fastsim", n_sets=10, n_points=6, n_drag_sets=4, noise_rel=0.0)
    )
    assert model.plant == "fastsim" and model.ranges["wind_ms"] == FASTSIM_RANGES["wind_ms"]
    model.save(tmp_path / "fs.json")
    loaded = GreyBoxModel.load(tmp_path / "fs.json")
    # the fit identifies the drivetrain and fits the HVAC law and warm-up to FASTSim's cabin
    assert loaded.plant == "fastsim" and loaded.vehicle == model.vehicle
    tv = model.vehicle
    assert tv.device is not None and tv.hvac.law == "none" and tv.device.setpoint_c == pytest.approx(22.0)
    assert 0.75 < tv.eta_traction * tv.eta_regen < 0.9 < tv.eta_traction  # FASTSim regenerates at ~0.82
    assert 50e3 < tv.warmup.capacity_j_per_k < 90e3  # FASTSim's cabin: 74.8 kJ/K
    s = validate(loaded, n_test=10).summary
    assert s["plant"] == "fastsim" and s["mean_rel_error"] < 0.05


def test_sumo_fastsim_plant_powers_the_telemetry():
    pytest.importorskip("libsumo")
    from gbe_filters.drivers.sumo import SumoConfig, run_cosim
    from gbe_filters.model.environment import Environment

    env = Environment(temperature_c=-5.0, mass_kg=1700.0)
    tel, trace, stats = run_cosim(SumoConfig(plant="fastsim", env=env, max_steps=1500, noise_w=0.0))
    assert len(tel) == len(trace) > 1000
    assert np.all(np.isfinite(tel.power_w)) and tel.hvac_w.mean() > 500.0  # the cabin heater runs at -5 C
    ref = run_cycle(
        LEAF,
        trace.t,
        soften_braking(trace.t, trace.speed_ms, 1700.0, 80e3),
        -5.0,
        trace.grade_deg,
        1700.0,
        allow_trace_miss=True,
    )
    np.testing.assert_allclose(
        tel.power_w, ref["power_w"], rtol=1e-9, atol=1e-6
    )  # no wind: FASTSim's power as is


def test_fastsim_mapping_keeps_battery_losses_out_and_the_wheels_inertia_in():
    from gbe_filters.fit.fastsim_plant import rotational_mass_factor, vehicle_dict

    d = vehicle_dict(LEAF)
    ch = d["chassis"]
    expect = 1.0 + ch["num_wheels"] * ch["wheel_inertia_kilogram_square_meters"] / (
        ch["wheel_radius_meters"] ** 2 * d["mass_kilograms"]
    )
    assert rotational_mass_factor(LEAF) == pytest.approx(expect) and 1.01 < expect < 1.03
    v = fastsim_vehicle(LEAF)
    assert v.rotational_mass_factor == pytest.approx(expect)
    # transmission x peak motor efficiency: the battery's internal efficiency (0.985) is not at the terminal
    assert v.eta_traction == pytest.approx(0.98 * 0.95)


def test_drivetrain_identified_from_acceleration_and_braking_runs():
    from gbe_filters.fit.fastsim_plant import drivetrain_samples

    d = drivetrain_samples(fastsim_vehicle(LEAF))
    assert 0.88 < d["eta_traction"] < 0.95  # motor map 0.93-0.95 at driving power, transmission 0.98
    assert 0.78 < d["regen_efficiency"] < 0.86  # what FASTSim's regeneration returns, wheel to terminal


def test_device_samples_see_the_standing_cabin_and_forced_convection():
    from gbe_filters.fit.fastsim_plant import device_samples

    t, v, p = device_samples(fastsim_vehicle(LEAF), (-5.0, 23.0), (0.0, 3.0, 8.0, 28.0), SHORT)
    cold = dict(zip(v[t == -5.0], p[t == -5.0]))
    assert cold[0.0] > cold[28.0] > cold[8.0] > cold[3.0] > 500.0  # standing: its own, larger conductance
    assert np.all(p[t == 23.0] < 100.0)  # at the set-point the HVAC idles


def test_cruise_whose_ramp_ends_inside_a_step_climbs_at_full_speed():
    # Regression: v / accel = 54.98 s ends the ramp inside the step to t = 55 s.  The climb began in that
    # step, which then needed the last acceleration and the 4-degree climb at once: at the heaviest mass and
    # the strongest headwind FASTSim stopped with "set_ach_speed failed" (found by the 400 x 50 fit that
    # `gbe replay --vehicle fastsim:...` ran).  28.0 m/s (a whole 56 s ramp) always worked.
    m = fastsim_vehicle(LEAF).kerb_mass_kg + 300.0
    args = dict(temperature=-5.0, mass=m, grade_deg=4.0, wind=10.0, config=CruiseConfig())
    e = float(cruise_energy(fastsim_vehicle(LEAF), speed=27.49, **args))
    e_whole = float(cruise_energy(fastsim_vehicle(LEAF), speed=28.0, **args))
    assert 0.97 * e_whole < e < e_whole  # a cruise at 27.49 m/s, a little cheaper than at 28 m/s
