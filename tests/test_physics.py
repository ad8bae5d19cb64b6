"""Physics baseline (Section II): hand-computed values, eq (11) vs Table I, the paper preset."""

import numpy as np
import pytest

from gbe_filters.errors import InputError
from gbe_filters.model.greybox import GreyBoxModel, regressor
from gbe_filters.model.inputs import ExtrapolationWarning, check_environment
from gbe_filters.model.physics import (
    PAPER_VEHICLE,
    G,
    baseline_energy,
    drag_force,
    hvac_power,
    physics_theta,
    simple_energy,
)


def test_baseline_matches_hand_computation():
    p = PAPER_VEHICLE
    v, t, m, grade, w = 13.0, 15.0, 1000.0, 2.0, 5.0
    th = np.deg2rad(grade)
    f = (p.c1 + p.c2 * v * v) * (1 - p.c3 * t)
    pd = 1000 * (1.7 - 0.07 * t - 1e-4 * t**2 + 9.6e-5 * t**3 + 2.6e-7 * t**4 - 2.8e-8 * t**5)
    force = m * G * (f * np.cos(th) + np.sin(th)) + 0.5 * p.cd * p.rho * p.area * (v + w) ** 2
    expected = (force + pd / v) * 500.0
    assert baseline_energy(v, t, m, grade, w) == pytest.approx(expected, rel=1e-12)


def test_tailwind_faster_than_car_pushes():
    assert drag_force(5.0, -15.0) < 0  # v_r = -10: pushed
    assert drag_force(5.0, -15.0) == pytest.approx(-drag_force(5.0, 5.0))
    assert drag_force(10.0, 0.0) == pytest.approx(PAPER_VEHICLE.k_aero * 100.0)


def test_eq11_close_to_table1():
    t = np.linspace(-20, 50, 141)
    d = np.abs(hvac_power(t, "eq11") - hvac_power(t, "table1"))
    # the paper's 5th-order fit follows the piecewise law within ~0.2 kW
    assert d.max() < 200.0
    assert hvac_power(15.0, "table1") == pytest.approx(1000 * (2 - 0.13 * 15 + 0.004 * 225))
    assert hvac_power(-5.0, "table1") == pytest.approx(1000 * (1.8 + 0.063 * 5 - 0.0015 * 25))
    assert hvac_power(40.0, "table1") == pytest.approx(1000 * (-3.8 + 0.27 * 40 - 0.0027 * 1600))
    with pytest.raises(ValueError):
        hvac_power(0.0, "table2")


@pytest.mark.parametrize(
    "t, w, paper_kj", [(15.0, 0.0, 131.2), (-5.0, 0.0, 177.7), (15.0, -12.0, 122.0), (15.0, 5.0, 141.9)]
)
def test_paper_preset_reproduces_baseline_cells(t, w, paper_kj):
    e = baseline_energy(13.0, t, 1000.0, 0.0, w) / 1e3
    assert abs(e / paper_kj - 1) < 0.02


@pytest.mark.parametrize("paper_kj", [110.1, 108.4])
def test_simple_preset_reproduces_simple_cells(paper_kj):
    assert abs(simple_energy(13.0, 1000.0, 0.0) / 1e3 / paper_kj - 1) < 0.02


def test_c2_misprint_is_corrected():
    # c2 = 0.0095 with v in m/s would give a rolling coefficient of ~1.6 at 13 m/s
    assert 0.015 + 0.0095 * 13**2 > 1.6
    f = PAPER_VEHICLE.c1 + PAPER_VEHICLE.c2 * 13**2
    assert 0.015 < f < 0.03


def test_physics_theta_is_exact_on_flat_roads_with_headwind():
    rng = np.random.default_rng(0)
    v = rng.uniform(5, 44, 200)
    t = rng.uniform(-20, 50, 200)
    m = rng.uniform(1000, 1200, 200)
    w = rng.uniform(-5, 20, 200)
    e = regressor(v, t, m, 0.0, w) @ physics_theta()
    np.testing.assert_allclose(e, baseline_energy(v, t, m, 0.0, w), rtol=1e-12)


def test_model_energy_validates_inputs():
    th = physics_theta()
    c = np.eye(21) * 1e-6
    model = GreyBoxModel({"main": th, "tail": th}, {"main": c, "tail": c})
    with pytest.raises(InputError, match="speed"):
        model.energy(0.0, 15, 1000, 0, 0)
    with pytest.raises(InputError, match="NaN"):
        model.energy(np.nan, 15, 1000, 0, 0)
    with pytest.raises(InputError, match="inf"):
        model.energy(10.0, np.inf, 1000, 0, 0)
    with pytest.raises(InputError, match="Table IV"):
        model.energy(10.0, 60.0, 1000, 0, 0)
    with pytest.raises(InputError, match="broadcast"):
        model.energy(np.ones(3), np.ones(4), 1000, 0, 0)
    with pytest.raises(InputError, match="numeric"):
        model.energy("fast", 15, 1000, 0, 0)
    with pytest.warns(ExtrapolationWarning):
        e = model.energy(10.0, 60.0, 1000, 0, 0, allow_extrapolation=True)
    assert np.isfinite(e)


def test_check_environment_broadcasts():
    v, t, m, g, w = check_environment(np.array([5.0, 10.0]), 15.0, 1000.0, 0.0, 0.0)
    assert v.shape == t.shape == m.shape == g.shape == w.shape == (2,)
