"""``gbe route --vehicle``: the own car in one step (issue 25), its model fitted in the process."""

from __future__ import annotations

import json

import pytest
from cli_run import gbe

from gbe_filters.replay.config import fitted_vehicle_model


def test_route_for_a_preset_vehicle_in_one_command(capsys):
    code, out, err = gbe(
        capsys, "route", "--from", "a0b0", "--to", "f5e5", "--vehicle", "leaf-ze1-62", "--json"
    )
    assert code == 0, err
    leaf = json.loads(out)
    assert leaf["vehicle"] == "leaf-ze1-62" and "fitted" in leaf["model"]
    code, out, _ = gbe(capsys, "route", "--from", "a0b0", "--to", "f5e5", "--json")
    paper = json.loads(out)
    assert paper["vehicle"] == "paper"
    e = lambda d: d["energy_j"]  # noqa: E731
    assert e(leaf) > 1.3 * e(paper)  # a 1.8 t car against the paper's 1.1 t one
    m = fitted_vehicle_model("leaf-ze1-62")
    lo, hi = m.ranges["mass_kg"]
    assert lo <= m.vehicle.driving_mass_kg <= hi


def test_a_model_of_another_vehicle_is_refused(capsys):
    code, _, err = gbe(capsys, "route", "--from", "a0b0", "--to", "f5e5", "--vehicle", "leaf-ze1-62",
                       "--model", "gbe_filters/data/default_model.json")  # fmt: skip
    assert code == 2 and "is of vehicle 'paper', not 'leaf-ze1-62'" in err


# -- the fit is cached across processes, keyed by the vehicle's contents ----------------------------


def test_a_vehicle_fit_is_cached_and_an_edited_vehicle_file_refits(tmp_path, monkeypatch):
    from importlib import resources

    import numpy as np

    from gbe_filters.fit import training

    monkeypatch.setenv("GBE_CACHE_DIR", str(tmp_path / "cache"))
    src = resources.files("gbe_filters.data").joinpath("vehicles/zoe-ze50.toml").read_text()
    car = tmp_path / "car.toml"
    car.write_text(src)
    fitted_vehicle_model.cache_clear()
    fresh = fitted_vehicle_model(str(car))
    entries = list((tmp_path / "cache" / "fits").glob("*.json"))
    assert len(entries) == 1
    fitted_vehicle_model.cache_clear()

    def no_fit(*a, **k):
        raise AssertionError("fitted again")

    monkeypatch.setattr(training, "fit_model", no_fit)
    cached = fitted_vehicle_model(str(car))  # another process would do the same: no lru entry
    v, t = np.linspace(5, 30, 11), np.linspace(-5, 35, 11)
    m, g, w = np.full(11, 1700.0), np.linspace(-3, 3, 11), np.zeros(11)
    assert np.array_equal(cached.energy(v, t, m, g, w), fresh.energy(v, t, m, g, w))
    assert cached.to_dict() == fresh.to_dict()
    monkeypatch.undo()
    monkeypatch.setenv("GBE_CACHE_DIR", str(tmp_path / "cache"))
    assert "kerb_kg = 1577.0" in src
    car.write_text(src.replace("kerb_kg = 1577.0", "kerb_kg = 1600.0", 1))
    fitted_vehicle_model.cache_clear()
    refit = fitted_vehicle_model(str(car))
    assert len(list((tmp_path / "cache" / "fits").glob("*.json"))) == 2
    assert refit.vehicle.kerb_mass_kg == 1600.0 != fresh.vehicle.kerb_mass_kg
    fitted_vehicle_model.cache_clear()


# -- gbe sumo drives the given vehicle ---------------------------------------------------------------


def test_sumo_drives_the_given_vehicle_at_its_driving_mass(capsys):
    code, out, err = gbe(capsys, "sumo", "--vehicle", "leaf-ze1-62", "--steps", "3000", "--json")
    assert code == 0, err
    d = json.loads(out)
    spec = fitted_vehicle_model("leaf-ze1-62").vehicle
    assert d["vehicle"] == "leaf-ze1-62" and d["environment"]["mass_kg"] == spec.driving_mass_kg
    assert d["segments"] > 0 and d["segments_extrapolated"] == 0
    code, out, err = gbe(capsys, "sumo", "--steps", "3000", "--json")
    paper = json.loads(out)
    assert paper["vehicle"] == "paper" and paper["environment"]["mass_kg"] == 1000.0
    assert d["energy_out_j"] > 1.3 * paper["energy_out_j"]


def test_the_sumo_plant_vtype_comes_from_the_vehicle_file():
    import argparse

    from gbe_filters.drivers.sumo import SumoCosim
    from gbe_filters.replay.cli import build_parser
    from gbe_filters.replay.cmd_sumo import build_config

    args = build_parser().parse_args(["sumo", "--vehicle", "leaf-ze1-62", "--plant", "sumo", "--temp", "-5"])
    assert isinstance(args, argparse.Namespace)
    cfg = build_config(args)
    xml = SumoCosim(cfg)._vtypes_xml()
    spec = cfg.vehicle
    from gbe_filters.model.physics import air_density_ratio

    cd = float(spec.cd) * float(air_density_ratio(-5.0, spec.air_density_law))  # SUMO's air is constant
    assert spec.air_density_law == "ideal-gas" and cd > spec.cd
    assert f'key="airDragCoefficient" value="{cd!r}"' in xml
    assert f'key="frontSurfaceArea" value="{float(spec.area_m2)!r}"' in xml
    assert f'key="propulsionEfficiency" value="{float(spec.eta_traction)!r}"' in xml
    assert f'mass="{spec.driving_mass_kg!r}"' in xml


def test_sumo_vehicle_options_that_contradict_are_refused(capsys):
    code, _, err = gbe(
        capsys, "sumo", "--vehicle", "leaf-ze1-62", "--model", "gbe_filters/data/default_model.json"
    )
    assert code == 2 and "is of vehicle 'paper', not 'leaf-ze1-62'" in err
    code, _, err = gbe(capsys, "sumo", "--vehicle", "leaf-ze1-62", "--plant", "fastsim")
    assert code == 2 and "give --vehicle fastsim:NAME" in err


def test_vehicle_with_model_compares_the_car_not_only_its_name(tmp_path, capsys, monkeypatch):
    """An edited vehicle file of the same name is another car: replay, route and sumo refuse the model."""
    from importlib import resources

    monkeypatch.setenv("GBE_CACHE_DIR", str(tmp_path / "cache"))
    src = resources.files("gbe_filters.data").joinpath("vehicles/zoe-ze50.toml").read_text()
    car, heavier = tmp_path / "car.toml", tmp_path / "heavier.toml"
    car.write_text(src)
    heavier.write_text(src.replace("kerb_kg = 1577.0", "kerb_kg = 1650.0", 1))
    model = tmp_path / "m.json"
    fitted_vehicle_model.cache_clear()
    fitted_vehicle_model(str(car)).save(model)
    code, out, err = gbe(capsys, "route", "--vehicle", car, "--model", model, "--json")
    assert code == 0, err  # the same car: accepted
    for argv in (
        ["route", "--vehicle", heavier, "--model", model],
        ["sumo", "--vehicle", heavier, "--model", model, "--steps", "10"],
    ):
        code, _, err = gbe(capsys, *argv)
        assert (
            code == 2
            and "is of another 'zoe-ze50'" in err
            and "kerb_mass_kg 1577.0 in the model, 1650.0" in err
        )
    log = resources.files("gbe_filters.data").joinpath("sample_drive.log.gz")
    code, _, err = gbe(capsys, "replay", log, "--profile", "gbe-sim", "--vehicle", heavier, "--model", model)
    assert code == 2 and "kerb_mass_kg" in err
    fitted_vehicle_model.cache_clear()


def test_a_learnt_device_law_is_not_a_different_car():
    from dataclasses import replace

    from gbe_filters.model.device import DeviceLaw
    from gbe_filters.model.hvac import HvacLaw
    from gbe_filters.model.vehicle_file import resolve_vehicle

    law = DeviceLaw(setpoint_c=21.0, temperature_coeffs=(70.0, 0.0, 60.0, 0.0))
    v = resolve_vehicle("leaf-ze1-62").with_changes(device=law, hvac=HvacLaw("none"))
    learnt = v.with_changes(device=replace(v.device, temperature_coeffs=(1.0, 2.0, 3.0, 4.0)))
    assert v.differences(learnt) == []
    assert v.differences(v.with_changes(cd=v.cd * 1.1)) == ["cd"]
    assert v.differences(v.with_changes(eta_regen=0.5), identified=True) == []


def test_the_sumo_plants_wind_extra_passes_the_vtypes_own_efficiencies():
    import numpy as np

    from gbe_filters.drivers.sumo_plants import SUMO_DEFAULT_EFFICIENCY, sumo_wind_power

    ep = {"airDragCoefficient": 0.3, "frontSurfaceArea": 2.3}
    own = {**ep, "propulsionEfficiency": 0.9, "recuperationEfficiency": 0.8}
    v, w = np.array([20.0, 20.0]), np.array([5.0, -5.0])
    base = np.array([10_000.0, -10_000.0])  # driving, recuperating
    default, lossy = sumo_wind_power(v, w, base, ep), sumo_wind_power(v, w, base, own)
    assert lossy[0] == pytest.approx(default[0] * SUMO_DEFAULT_EFFICIENCY["propulsionEfficiency"] / 0.9)
    assert lossy[1] == pytest.approx(default[1] * 0.8 / SUMO_DEFAULT_EFFICIENCY["recuperationEfficiency"])
