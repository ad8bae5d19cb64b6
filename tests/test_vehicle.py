"""Vehicles: the Vehicle type, vehicle files and presets, the battery-side baseline, ranges on the model."""

import math
import subprocess
import sys
from dataclasses import fields

import numpy as np
import pytest

from gbe_filters.errors import InputError, VehicleError
from gbe_filters.model.battery import battery_energy, battery_power, traction_speed_floor, wheel_force
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.hvac import HvacLaw
from gbe_filters.model.inputs import TABLE_IV_RANGES, check_environment
from gbe_filters.model.physics import G, baseline_energy
from gbe_filters.model.vehicle import PAPER, Vehicle
from gbe_filters.model.vehicle_file import (
    LBF_N,
    MPH_MS,
    load_preset,
    load_vehicle_file,
    preset_names,
    resolve_vehicle,
    road_load_to_rolling,
)

PRESETS = ["paper", "leaf-ze1-62", "leaf-2013-24", "bmw-i3-60ah", "bolt-2020", "model3-2022-rwd", "zoe-ze50"]

# Published consumption each preset's 90 km/h figure is checked against (kWh/100 km).  The EPA highway
# label (fueleconomy.gov; adjusted, at the wall, HWFET: mean 78 km/h) is converted to the battery side at
# constant 90 km/h with a band [0.55, 0.85] x label: EPA's 0.7 derating of the two-cycle result, 85-90%
# charging efficiency, 90 vs 78 km/h.  The Zoe (not sold in the US): WLTP combined 17.2 kWh/100 km at the
# wall (Renault) x [0.6, 1.0].
MPGE_KWH_PER_100KM = 33.7 / 1.609344 * 100
PUBLISHED_90KMH = {
    "leaf-2013-24": (MPGE_KWH_PER_100KM / 102, (0.55, 0.85)),  # 2013 Leaf: 102 MPGe highway
    "leaf-ze1-62": (MPGE_KWH_PER_100KM / 97, (0.55, 0.85)),  # 2019 Leaf Plus: 97 MPGe highway
    "bmw-i3-60ah": (MPGE_KWH_PER_100KM / 111, (0.55, 0.85)),  # 2014-16 i3 BEV: 111 MPGe highway
    "bolt-2020": (MPGE_KWH_PER_100KM / 108, (0.55, 0.85)),  # 2020 Bolt EV: 108 MPGe highway
    "model3-2022-rwd": (MPGE_KWH_PER_100KM / 126, (0.55, 0.85)),  # 2022 Model 3 RWD: 126 MPGe highway
    "zoe-ze50": (17.2, (0.6, 1.0)),  # WLTP combined
}

GOOD_TOML = """
name = "my-car"
description = "test car"
[mass]
kerb_kg = 1500.0
payload_kg = [75.0, 400.0]
rotational_factor = 1.05
[aero]
cd = 0.3
frontal_area_m2 = 2.2
[rolling]
model = "constant"
coefficient = 0.009
[drivetrain]
eta_traction = 0.9
eta_regen = 0.8
regen_max_kw = 40.0
regen_min_speed_kmh = 10.0
[auxiliary]
base_w = 300.0
[hvac]
law = "parametric"
heating_w_per_k = 100.0
cooling_w_per_k = 50.0
base_w = 100.0
smoothing_k = 8.0
[ranges]
temperature_c = [-15.0, 40.0]
speed_ms = [5.0, 40.0]
"""


def write(tmp_path, text, name="car.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_presets_listed_paper_first():
    assert preset_names()[0] == "paper"
    assert sorted(preset_names()) == sorted(PRESETS)


def test_paper_preset_file_is_the_paper_vehicle():
    v = load_preset("paper")
    for f in fields(Vehicle):
        assert getattr(v, f.name) == getattr(PAPER, f.name), f.name
    assert resolve_vehicle("paper") is PAPER
    assert PAPER.ranges == {**TABLE_IV_RANGES, "speed_ms": (5.0, 44.0)}
    assert PAPER.lossless


def test_paper_battery_energy_is_eq5_bit_for_bit():
    rng = np.random.default_rng(0)
    v, t, m, g, w = (
        rng.uniform(lo, hi, 2000) for lo, hi in [(5, 44), (-20, 50), (1000, 1200), (-4, 4), (-20, 20)]
    )
    np.testing.assert_array_equal(battery_energy(v, t, m, g, w, PAPER), baseline_energy(v, t, m, g, w))


def test_battery_split_hand_computed(tmp_path):
    car = load_vehicle_file(write(tmp_path, GOOD_TOML))
    v, t, m = 20.0, 10.0, 1600.0
    k = 0.5 * 0.3 * 1.225 * 2.2
    hv = (
        100.0
        + 100.0 * 8.0 * np.logaddexp(0.0, (21.0 - t) / 8.0)
        + 50.0 * 8.0 * np.logaddexp(0.0, (t - 21.0) / 8.0)
    )
    # climbing 2 deg: traction, divided by eta_traction
    th = np.deg2rad(2.0)
    f_up = m * G * (0.009 * np.cos(th) + np.sin(th)) + k * v * v
    assert battery_energy(v, t, m, 2.0, 0.0, car) == pytest.approx(
        (f_up / 0.9 + (300.0 + hv) / v) * 500.0, rel=1e-12
    )
    # descending 2 deg: regeneration at eta_regen (8 kW, below the 40 kW limit)
    f_dn = m * G * (0.009 * np.cos(th) - np.sin(th)) + k * v * v
    assert f_dn < 0 and -f_dn * 0.8 * v < 40e3
    assert battery_energy(v, t, m, -2.0, 0.0, car) == pytest.approx(
        (f_dn * 0.8 + (300.0 + hv) / v) * 500.0, rel=1e-12
    )
    # steep fast descent: the battery takes at most 40 kW
    assert battery_power(30.0, t, m, -8.0, 0.0, car) == pytest.approx(
        -40e3 + 300.0 + float(car.hvac.power(t))
    )
    # below the 10 km/h cut-off the brakes are friction only
    assert battery_power(2.0, t, m, -3.0, 0.0, car) == pytest.approx(300.0 + float(car.hvac.power(t)))


def test_vehicle_file_fields(tmp_path):
    car = load_vehicle_file(write(tmp_path, GOOD_TOML))
    assert car.mass_range_kg == (1575.0, 1900.0)
    assert (
        car.ranges["temperature_c"] == (-15.0, 40.0)
        and car.ranges["grade_deg"] == TABLE_IV_RANGES["grade_deg"]
    )
    assert car.regen_max_w == 40e3 and car.regen_min_speed_ms == pytest.approx(10 / 3.6)
    assert car.kinetic_mass(1600.0) == pytest.approx(1680.0)
    assert not car.lossless
    assert Vehicle.from_dict(car.to_dict()) == car


@pytest.mark.parametrize(
    "edit, match",
    [
        (("[mass]", "colour = 'red'\n[mass]"), "unknown key"),
        (
            ("rotational_factor = 1.05", "rotational_factor = 1.05\nwheels = 4"),
            r"unknown key\(s\) in \[mass\]: 'wheels'",
        ),
        (("kerb_kg = 1500.0\n", ""), r"missing key\(s\) in \[mass\]: kerb_kg"),
        (("[drivetrain]\neta_traction = 0.9\neta_regen = 0.8\n", "[x_drivetrain_gone]\n"), "unknown key"),
        (("eta_traction = 0.9", "eta_traction = 1.2"), r"eta_traction must be in \(0, 1\]"),
        (("eta_regen = 0.8", "eta_regen = -0.1"), r"eta_regen must be in \[0, 1\]"),
        (("kerb_kg = 1500.0", "kerb_kg = -1500.0"), "kerb_mass_kg must be > 0"),
        (("kerb_kg = 1500.0", "kerb_kg = 'heavy'"), "must be a number"),
        (("payload_kg = [75.0, 400.0]", "payload_kg = [400.0, 75.0]"), "low < high"),
        (("cd = 0.3", "cd = 0.0"), "cd and area_m2 must be > 0"),
        (("coefficient = 0.009", "coefficient = 0.009\nc2 = 1e-5"), "does not take c2"),
        (('model = "constant"', 'model = "magic"'), "rolling.model must be one of"),
        (('law = "parametric"', 'law = "eq12"'), "hvac law must be one of"),
        (("heating_w_per_k = 100.0", "heating_w_per_k = -1.0"), "heating_w_per_k must be >= 0"),
        (("speed_ms = [5.0, 40.0]", "speed_ms = [0.0, 40.0]"), r"speed range must be > 0"),
        (("frontal_area_m2 = 2.2", "frontal_area_m2 = 2.2\ncda_m2 = 0.6"), "not both"),
        (('name = "my-car"', 'title = "my-car"'), "unknown key"),
        (("regen_max_kw = 40.0", "regen_max_kw = 0.0"), "regen_max_w must be > 0"),
        (
            ("cd = 0.3", 'cd = 0.3\nair_density_law = "ISA"'),
            "aero.air_density_law must be one of 'constant', 'ideal-gas'",
        ),
        (("cd = 0.3", "cd = 0.3\nair_density_law = 1.2"), "aero.air_density_law must be one of"),
    ],
)
def test_bad_vehicle_files_one_line(tmp_path, edit, match):
    old, new = edit
    assert old in GOOD_TOML
    p = write(tmp_path, GOOD_TOML.replace(old, new, 1))
    with pytest.raises(VehicleError, match=match) as exc:
        load_vehicle_file(p)
    msg = str(exc.value)
    assert "\n" not in msg and str(p) in msg


def test_not_toml_and_missing_file(tmp_path):
    with pytest.raises(VehicleError, match="TOML error"):
        load_vehicle_file(write(tmp_path, "name = [unclosed"))
    with pytest.raises(VehicleError, match="cannot read"):
        load_vehicle_file(tmp_path / "nope.toml")
    with pytest.raises(VehicleError, match="unknown vehicle preset 'nope'"):
        resolve_vehicle("nope")


def test_vehicle_file_that_is_not_a_regular_file_is_refused_unread(tmp_path):
    """A FIFO, a device or a directory as a vehicle file: one line, never a read that blocks or has no end."""
    import os

    fifo = tmp_path / "car.toml"
    os.mkfifo(fifo)
    for path, kind in ((fifo, "FIFO"), ("/dev/zero", "character device"), (tmp_path, "directory")):
        with pytest.raises(VehicleError, match=kind) as exc:
            resolve_vehicle(path)
        assert "\n" not in str(exc.value)


def test_road_load_conversion_reproduces_the_coastdown(tmp_path):
    a_lbf, b_lbf_mph, c_lbf_mph2 = 30.0, 0.25, 0.0195
    text = GOOD_TOML.replace(
        'model = "constant"\ncoefficient = 0.009',
        f'model = "road-load"\na_lbf = {a_lbf}\nb_lbf_per_mph = {b_lbf_mph}\n'
        f"c_lbf_per_mph2 = {c_lbf_mph2}\ntest_mass_kg = 1650.0",
    )
    car = load_vehicle_file(write(tmp_path, text))
    v = np.linspace(5.0, 40.0, 8)
    coast = (a_lbf * LBF_N) + (b_lbf_mph * LBF_N / MPH_MS) * v + (c_lbf_mph2 * LBF_N / MPH_MS**2) * v * v
    np.testing.assert_allclose(wheel_force(v, 20.0, 1650.0, 0.0, 0.0, car), coast, rtol=1e-9)
    # the same coefficients in SI give the same vehicle
    si = road_load_to_rolling(
        a_lbf * LBF_N, b_lbf_mph * LBF_N / MPH_MS, c_lbf_mph2 * LBF_N / MPH_MS**2, 1650.0, car.k_aero
    )
    assert si["c1"] == pytest.approx(car.c1) and si["c2"] == pytest.approx(car.c2)
    with pytest.raises(VehicleError, match="below the aerodynamic drag"):
        road_load_to_rolling(130.0, 1.0, 0.1, 1650.0, car.k_aero)


@pytest.mark.parametrize("name", [p for p in PRESETS if p != "paper"])
def test_preset_consumption_at_90kmh_within_published_range(name):
    car = load_preset(name)
    kwh_100km = float(battery_energy(25.0, 20.0, car.kerb_mass_kg + 75.0, 0.0, 0.0, car, 100e3)) / 3.6e6
    ref, (lo, hi) = PUBLISHED_90KMH[name]
    assert lo * ref <= kwh_100km <= hi * ref, (kwh_100km, lo * ref, hi * ref)
    assert car.mass_range_kg[0] >= car.kerb_mass_kg and car.eta_regen <= car.eta_traction <= 1.0


@pytest.mark.parametrize("name", [p for p in PRESETS if p != "paper"])
def test_preset_hvac_law_within_quintic_reach(name):
    """The grey-box carries P_d as a quintic in T (b_-1i): each preset's law is within 0.6% of one."""
    car = load_preset(name)
    t = np.linspace(*car.temperature_c, 300)
    p = car.hvac.power(t) + car.aux_w
    fit = np.polyval(np.polyfit(t, p, 5), t)
    assert np.max(np.abs(fit / p - 1)) < 0.006
    assert p.min() > 0 and p[0] > p[np.argmin(np.abs(t - car.hvac.setpoint_c))]  # heating costs most


def test_traction_speed_floor_is_where_the_wheel_force_turns_positive():
    car = load_preset("bolt-2020")
    grades = np.array([0.0, -1.0, -2.0, -3.0, -4.0])
    floor = traction_speed_floor(10.0, 1800.0, grades, 0.0, (5.0, 40.0), car)
    assert floor[0] == 5.0 and np.all(np.diff(floor[np.isfinite(floor)]) >= 0)
    for g, f in zip(grades, floor):
        if np.isfinite(f) and f > 5.0:
            assert abs(float(wheel_force(f, 10.0, 1800.0, g, 0.0, car))) < 1e-6 * 1800 * G


def test_check_environment_takes_ranges():
    leaf = load_preset("leaf-ze1-62")
    check_environment(20.0, 10.0, 1900.0, 0.0, 0.0, ranges=leaf.ranges)
    with pytest.raises(InputError, match="Table IV"):
        check_environment(20.0, 10.0, 1900.0, 0.0, 0.0)
    with pytest.raises(InputError, match="model's range"):
        check_environment(20.0, 48.0, 1900.0, 0.0, 0.0, ranges=leaf.ranges)


def test_model_carries_vehicle_and_ranges(tmp_path):
    leaf = load_preset("leaf-ze1-62")
    base = GreyBoxModel.default()
    model = GreyBoxModel(base.theta, base.cov, vehicle=leaf)
    assert model.ranges["mass_kg"] == leaf.mass_range_kg and model.vehicle is leaf
    assert np.isfinite(model.energy(20.0, 10.0, 1900.0, 0.0, 0.0))
    with pytest.raises(InputError):
        base.energy(20.0, 10.0, 1900.0, 0.0, 0.0)
    ok = model.in_range(np.array([20.0, 20.0, 50.0]), 10.0, np.array([1900.0, 1000.0, 1900.0]), 0.0, 0.0)
    assert ok.tolist() == [True, False, False]
    kept = model.with_parameters(model.theta, model.cov)
    assert kept.vehicle is leaf and kept.ranges == model.ranges and kept.plant == "physics"
    assert base.vehicle == PAPER  # the shipped file carries the paper vehicle


def test_hvac_law_values():
    assert HvacLaw("none").power(np.array([-10.0, 30.0])).tolist() == [0.0, 0.0]
    law = HvacLaw("parametric", setpoint_c=20.0, heating_w_per_k=100.0, cooling_w_per_k=50.0, smoothing_k=0.5)
    assert float(law.power(0.0)) == pytest.approx(2000.0, rel=1e-6)
    assert float(law.power(40.0)) == pytest.approx(1000.0, rel=1e-6)
    with pytest.raises(VehicleError):
        HvacLaw("parametric", smoothing_k=0.0)


def test_vehicle_from_dict_rejects_unknown_fields():
    d = PAPER.to_dict()
    assert d["regen_max_w"] is None and Vehicle.from_dict(d) == PAPER
    with pytest.raises(VehicleError, match="unknown vehicle field"):
        Vehicle.from_dict({**d, "wings": 2})
    with pytest.raises(VehicleError, match="rolling coefficient reaches"):
        PAPER.with_changes(c2=0.0095)  # the paper's misprint, in the wrong units


def run_cli(*args):
    p = subprocess.run(
        [sys.executable, "-m", "gbe_filters.replay", *args], capture_output=True, text=True, timeout=300
    )
    return p.returncode, p.stdout, p.stderr


def test_gbe_vehicles_lists_presets():
    rc, out, err = run_cli("vehicles")
    assert rc == 0, err
    names = [ln.split()[0] for ln in out.splitlines()]
    assert names == preset_names()


@pytest.mark.parametrize("edit", [("eta_traction = 0.9", "eta_traction = 1.5"), ("[mass]", "[masses]")])
def test_gbe_fit_bad_vehicle_file_exit_2(tmp_path, edit):
    p = write(tmp_path, GOOD_TOML.replace(*edit, 1))
    rc, _, err = run_cli(
        "fit", "--vehicle", str(p), "--sets", "20", "--quiet", "--out", str(tmp_path / "m.json")
    )
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "m.json").exists()


def test_fit_and_validate_a_preset_records_the_vehicle(tmp_path):
    out = tmp_path / "bolt.json"
    rc, _, err = run_cli(
        "fit", "--vehicle", "bolt-2020", "--sets", "80", "--points", "30", "--quiet", "--out", str(out)
    )
    assert rc == 0, err
    model = GreyBoxModel.load(out)
    assert model.vehicle == load_preset("bolt-2020") and model.ranges == load_preset("bolt-2020").ranges
    rc, so, err = run_cli("validate", "--model", str(out), "--n-test", "1500", "--json")
    assert rc == 0, err
    import json

    d = json.loads(so)
    assert d["vehicle"] == "bolt-2020" and d["ranges"]["mass_kg"] == [1616.0, 2066.0]
    # traction (the exact region) is fitted well, and the regeneration link carries it into regeneration
    assert d["max_rel_error_exact_region"] < 0.06 and d["mean_rel_error_exact_region"] < 0.005  # 80 sets only
    assert d["n_regen_region"] > 0 and d["mean_rel_error_regen"] < 0.02
    assert model.regen.efficiency == pytest.approx(model.vehicle.eta_traction * model.vehicle.eta_regen)
    assert d["table_vi"][0]["mass_kg"] == 1616.0 and d["table_vi"][0]["paper_baseline_kj"] is None


def test_the_regeneration_link_is_what_predicts_regeneration():
    """The same traction fit without its link over-predicts recovered energy by about 1 / (eta_t eta_r)."""
    from gbe_filters.fit.training import TrainingConfig, fit_model
    from gbe_filters.model.battery import battery_energy, traction_region
    from gbe_filters.model.regen import LOSSLESS

    veh = load_preset("leaf-ze1-62")
    model = fit_model(TrainingConfig(vehicle=veh, n_sets=120, n_points=30))
    rng = np.random.default_rng(4)
    v, t = rng.uniform(8, 30, 400), rng.uniform(0, 30, 400)
    m, g = rng.uniform(*veh.mass_range_kg, 400), rng.uniform(-4.0, -2.5, 400)  # steep descents: regeneration
    regen = ~traction_region(v, t, m, g, 0.0, veh)
    assert regen.mean() > 0.9
    truth = battery_energy(v, t, m, g, 0.0, veh)[regen]
    linked = model.energy(v, t, m, g, 0.0)[regen]
    unlinked = model.with_parameters(model.theta, model.cov)
    unlinked.regen = LOSSLESS
    raw = unlinked.energy(v, t, m, g, 0.0)[regen]
    err_linked, err_raw = np.abs(linked / truth - 1), np.abs(raw / truth - 1)
    assert np.median(err_linked) < 0.01 and np.median(err_raw) > 0.15


def test_regen_sets_include_is_a_compromise_everywhere():
    """Fitting across regeneration (no link) loses to the traction fit plus the link in both regions."""
    from gbe_filters.fit.training import TrainingConfig, fit_model
    from gbe_filters.fit.validation import validate

    car = load_preset("leaf-2013-24")
    cfg = {"vehicle": car, "n_sets": 80, "n_points": 30, "seed": 5}
    ex = validate(fit_model(TrainingConfig(**cfg)), n_test=1500).summary
    inc = validate(fit_model(TrainingConfig(regen_sets="include", **cfg)), n_test=1500).summary
    assert inc["mean_rel_error_exact_region"] > 10 * ex["mean_rel_error_exact_region"]
    assert inc["mean_rel_error_regen"] > ex["mean_rel_error_regen"]


def test_lossless_vehicle_trains_like_the_paper():
    """A drivetrain-free variant of a heavy preset is fitted within the paper's figures: the split is the cause."""
    from gbe_filters.fit.training import TrainingConfig, fit_model
    from gbe_filters.fit.validation import validate

    car = load_preset("model3-2022-rwd").with_changes(
        eta_traction=1.0, eta_regen=1.0, regen_max_w=math.inf, regen_min_speed_ms=0.0
    )
    s = validate(fit_model(TrainingConfig(vehicle=car, n_sets=120, n_points=30, seed=2)), n_test=1500).summary
    assert s["n_regen_region"] == 0
    assert s["p99_rel_error"] < 0.04 and s["mean_rel_error"] < 0.005


def test_documented_vehicle_example_is_a_valid_vehicle_file(tmp_path):
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "own-car.md").read_text()
    start = text.index('```toml\nname = "my-car"\ndescription = "compact BEV')
    block = text[start + len("```toml\n") : text.index("```", start + 7)]
    car = load_vehicle_file(write(tmp_path, block))
    assert car.name == "my-car" and car.rolling_linear_n_per_ms > 0 and car.c2 > 0
    assert car.mass_range_kg == (1650.0, 2100.0) and car.speed_ms == (5.0, 42.0)


def test_fastsim_missing_is_a_one_line_error(monkeypatch):
    from gbe_filters.errors import FastsimError

    monkeypatch.setitem(sys.modules, "fastsim", None)  # import fastsim -> ImportError, as without the extra
    with pytest.raises(FastsimError, match=r'pip install "gbe-filters\[fastsim\]"'):
        resolve_vehicle("fastsim:2016 Nissan Leaf 30 kWh thrml")


def test_the_ideal_gas_air_law_from_a_vehicle_file_to_the_fitted_model(tmp_path):
    """``[aero] air_density_law = "ideal-gas"``: the drag follows rho(15 C) 288.15 / (273.15 + T) in the plant,
    and a model fitted to that plant predicts the drag's change with temperature (a constant-air one cannot)."""
    from gbe_filters.fit.training import TrainingConfig, fit_model
    from gbe_filters.model.physics import air_density_ratio, drag_force

    car = load_vehicle_file(
        write(tmp_path, GOOD_TOML.replace("cd = 0.3", 'cd = 0.3\nair_density_law = "ideal-gas"'))
    )
    assert car.air_density_law == "ideal-gas" and load_vehicle_file(
        write(tmp_path, GOOD_TOML)
    ).air_density_law == ("constant")
    assert float(
        air_density_ratio(-5.0, "ideal-gas") / air_density_ratio(25.0, "ideal-gas")
    ) == pytest.approx(298.15 / 268.15)
    p = car.params
    assert float(drag_force(30.0, 0.0, p, 15.0)) == pytest.approx(car.k_aero * 900.0, rel=1e-12)
    assert float(drag_force(30.0, 0.0, p, -5.0)) == pytest.approx(
        car.k_aero * 900.0 * 288.15 / 268.15, rel=1e-12
    )
    flat = (30.0, 1600.0, 0.0, 0.0)  # speed, mass, grade, wind

    def rolling_and_drag(veh, t):  # the wheel force less the rolling resistance's (which has its own T law)
        v, m, g, w = flat
        return float(wheel_force(v, t, m, g, w, veh)) - m * G * veh.c1 * (1.0 - veh.c3 * t)

    drag_cold, drag_warm = rolling_and_drag(car, -10.0), rolling_and_drag(car, 35.0)
    assert drag_cold / drag_warm == pytest.approx(308.15 / 263.15, rel=1e-9)
    cfg = dict(n_sets=400, n_points=30, seed=1)  # the default sets: the tail regime gets ~70 of them
    for veh in (car, car.with_changes(air_density_law="constant")):
        model = fit_model(TrainingConfig(vehicle=veh, **cfg))
        assert model.vehicle.air_density_law == veh.air_density_law
        for t in (-10.0, 35.0):
            for w in (0.0, -15.0):  # both wind regimes (the tail's b3_1 is removed at each set's air, eq 17)
                want = float(battery_energy(30.0, t, 1600.0, 0.0, w, veh))
                got = float(model.energy(30.0, t, 1600.0, 0.0, w))
                assert got == pytest.approx(want, rel=0.01), (veh.air_density_law, t, w)
        back = GreyBoxModel.from_dict(model.to_dict())  # the law survives a model file
        assert back.vehicle.air_density_law == veh.air_density_law
        assert float(back.energy(30.0, -10.0, 1600.0, 0.0, 0.0)) == float(
            model.energy(30.0, -10.0, 1600.0, 0.0, 0.0)
        )


def test_a_coastdown_with_the_ideal_gas_law_is_the_test_airs():
    """Road-load coefficients are measured at the test temperature: its drag is the air's there (20 C default)."""
    import tomllib

    from gbe_filters.model.vehicle_file import vehicle_from_toml_dict

    d = tomllib.loads(
        GOOD_TOML.replace(
            'model = "constant"\ncoefficient = 0.009',
            'model = "road-load"\na_n = 130.0\nb_n_per_ms = 1.0\nc_n_per_ms2 = 0.45\ntest_mass_kg = 1650.0',
        ).replace("cd = 0.3", 'cd = 0.3\nair_density_law = "ideal-gas"')
    )
    car = vehicle_from_toml_dict(d)
    v = np.linspace(5.0, 40.0, 8)
    np.testing.assert_allclose(
        wheel_force(v, 20.0, 1650.0, 0.0, 0.0, car), 130.0 + v + 0.45 * v * v, rtol=1e-9
    )


def test_the_params_path_of_a_training_config_keeps_the_air_density_law():
    from gbe_filters.fit.training import TrainingConfig
    from gbe_filters.model.physics import VehicleParams

    cfg = TrainingConfig(params=VehicleParams(air_density_law="ideal-gas"))
    assert cfg.vehicle.air_density_law == "ideal-gas" and cfg.params.air_density_law == "ideal-gas"
    assert TrainingConfig(params=VehicleParams()).vehicle.air_density_law == "constant"


def test_a_saved_model_with_a_learnt_taper_or_warm_up_is_still_of_its_vehicle(tmp_path):
    """The imm folds the learnt SOC-taper fraction and cabin warm-up into the saved model's vehicle; the next day's
    ``--model m.json --vehicle P`` must take it (a regression: the Leaf's day 4 was refused after the taper learnt
    0.006), while another taper band or drag is still another car."""
    from gbe_filters.model.device import WarmUp
    from gbe_filters.replay.config import check_model_vehicle

    leaf = load_preset("leaf-2013-24")
    assert leaf.regen_soc_taper_pct is not None
    learnt = leaf.with_changes(regen_soc_taper_fraction=0.006, warmup=WarmUp(80e3, 5e3))
    assert leaf.differences(learnt) == []
    model = GreyBoxModel.default()
    model.vehicle = learnt
    check_model_vehicle(model, "leaf-2013-24", tmp_path / "m.json")  # taken
    for other in (leaf.with_changes(regen_soc_taper_pct=(90.0, 99.0)), leaf.with_changes(cd=0.3)):
        model.vehicle = other
        with pytest.raises(InputError, match="is of another 'leaf-2013-24'"):
            check_model_vehicle(model, "leaf-2013-24", tmp_path / "m.json")
