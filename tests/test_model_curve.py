"""``gbe model curve``: a model's Wh/km against speed per temperature, and ``gbe validate`` on a learnt model."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_run import gbe

from gbe_filters.errors import InputError
from gbe_filters.model.curve import consumption_curve
from gbe_filters.model.greybox import GreyBoxModel


@pytest.fixture(scope="module")
def model() -> GreyBoxModel:
    return GreyBoxModel.default()


def test_the_curve_is_the_models_energy_per_km(model):
    c = consumption_curve(model, speeds_kmh=[30, 60, 90, 200], temperatures_c=[-5, 25], mass_kg=1100)
    m = c.wh_per_km
    assert m.shape == (2, 4)
    e = model.energy(60 / 3.6, -5.0, 1100.0, 0.0, 0.0)  # J per unit distance (500 m)
    assert m[0, 1] == pytest.approx(float(e) * 2 / 3600, rel=1e-12)
    assert np.all(m[0, :3] > m[1, :3])  # the cold costs more (heating)
    assert c.extrapolated[:, 3].all() and not c.extrapolated[:, :3].any()  # 200 km/h: beyond 44 m/s
    assert np.all(c.std_wh_per_km > 0)
    assert "200" in c.table() and "*" in c.table()
    for bad in (
        {"speeds_kmh": []},
        {"speeds_kmh": [0]},
        {"temperatures_c": [float("nan")]},
        {"mass_kg": 1.0},
    ):
        with pytest.raises(InputError):
            consumption_curve(model, **bad)


def test_a_learnt_base_power_raises_the_curve_most_at_low_speed(model):
    th = dict(model.theta)
    th["main"] = th["main"].copy()
    th["main"][0] += 400.0 * model.unit_distance_m  # b_m1_1: +400 W (J per unit distance x m/s)
    learnt = model.with_parameters(th, model.cov, {"online": {"estimator": "imm", "n_updated": 10}})
    a = consumption_curve(model, temperatures_c=[20])
    b = consumption_curve(learnt, temperatures_c=[20])
    diff = (b.wh_per_km - a.wh_per_km)[0]
    np.testing.assert_allclose(diff, 400.0 / (a.speeds_kmh / 3.6) / 3.6, rtol=1e-9)  # W / (m/s) -> Wh/km
    assert b.learnt == {"estimator": "imm", "n_updated": 10}


def test_cli_curve_table_json_plot_and_errors(capsys, tmp_path):
    png = tmp_path / "c.png"
    code, out, err = gbe(capsys, "model", "curve", "gbe_filters/data/default_model.json", "--temperature", "0,20",
                         "--speeds", "30,60", "--plot", png)  # fmt: skip
    assert code == 0, err
    lines = out.splitlines()
    assert lines[1].split() == ["km/h", "0", "C", "20", "C"] and lines[2].split()[0] == "30"
    assert png.stat().st_size > 5000
    code, out, err = gbe(capsys, "model", "curve", "gbe_filters/data/default_model.json", "--json")
    d = json.loads(out)
    assert len(d["wh_per_km"]) == 5 and len(d["wh_per_km"][0]) == len(d["speeds_kmh"])
    for argv in (
        ("model", "curve", "nope.json"),
        ("model", "curve", "gbe_filters/data/default_model.json", "--speeds", "x"),
        (
            "model",
            "curve",
            "gbe_filters/data/default_model.json",
            "--temperature=-300",
        ),  # below absolute zero
        ("model", "curve", "gbe_filters/data/default_model.json", "--temperature=1e308"),
        ("model", "curve", "gbe_filters/data/default_model.json", "--speeds", "20,1e308"),
        ("model", "curve", "gbe_filters/data/default_model.json", "--speeds", "0"),  # the 1/v term
    ):
        code, _, err = gbe(capsys, *argv)
        assert code == 2 and len(err.strip().splitlines()) == 1


def test_validate_says_what_a_learnt_model_is_compared_with(capsys, model, tmp_path):
    p = tmp_path / "learnt.json"
    model.with_parameters(
        model.theta, model.cov, {"online": {"estimator": "imm", "n_updated": 12, "distance_km": 6.0}}
    ).save(p)
    code, out, _ = gbe(capsys, "validate", "--model", p, "--n-test", "50")
    assert code == 0 and out.startswith("This model was learnt online (imm, 12 segments, 6 km)")
    assert "not fit errors" in out and "--estimator none" in out
    code, out, _ = gbe(capsys, "validate", "--n-test", "50")
    assert code == 0 and "learnt online" not in out


def test_json_outputs_are_strict_json(capsys):
    """Issue 26: gbe validate --json printed NaN, which no JSON parser takes."""

    def strict(text):
        return json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))

    code, out, _ = gbe(capsys, "validate", "--n-test", "50", "--json")
    assert code == 0 and strict(out)
    code, out, _ = gbe(
        capsys, "replay", "gbe_filters/data/sample_drive.log.gz", "--profile", "gbe-sim", "--json"
    )
    assert code == 0 and strict(out)


def test_a_mean_on_a_range_bound_is_inside_it(model):
    """Issue 26: 1000 kg on the bound, averaged to 999.9999999964 kg, was out of range."""
    from types import SimpleNamespace

    from gbe_filters.filters.online import OnlineModel

    lo = model.ranges["mass_kg"][0]
    m = lo * (1 - 3.6e-12)
    assert model.in_range(20.0, 15.0, m, 0.0, 0.0)
    assert np.isfinite(model.energy(20.0, 15.0, m, 0.0, 0.0))  # no extrapolation error
    seg = SimpleNamespace(temperature_c=15.0, mass_kg=m, grade_deg=0.0, wind_ms=0.0)
    assert OnlineModel(model).outside_ranges(seg) == []
    seg.mass_kg = lo - 0.5  # half a kilogram below: outside
    assert OnlineModel(model).outside_ranges(seg) == ["mass_kg"]


def test_output_into_a_pipe_closed_early_is_silent(tmp_path):
    """``gbe model curve ... | head -1``: the reader went away; no error line (exit 141, as POSIX tools)."""
    import os
    import subprocess
    import sys

    speeds = ",".join(str(1 + k / 10) for k in range(3000))  # a table larger than a pipe's buffer
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.Popen(
        [sys.executable, "-m", "gbe_filters.replay", "model", "curve", "gbe_filters/data/default_model.json",
         "--speeds", speeds],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
    )  # fmt: skip
    assert p.stdout is not None and p.stdout.readline()
    p.stdout.close()
    err = p.stderr.read() if p.stderr is not None else b""
    assert p.wait(timeout=60) == 141 and err == b"", err
