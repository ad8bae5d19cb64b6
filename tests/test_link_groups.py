"""The imm estimator's link groups (kinetic, regen, base; warmup in tests/test_device.py, taper in tests/test_soc.py)
on trace-integrated segments, the trace split they
read, the gross-energy noise scale, and the updated model that carries what they learnt."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_trace import stop_and_go

from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import InputError, ModelFileError
from gbe_filters.filters.imm import ImmEstimator, ImmSettings
from gbe_filters.filters.noise import NoiseConfig
from gbe_filters.filters.online import OnlineModel
from gbe_filters.fit.training import TrainingConfig, fit_model
from gbe_filters.model.greybox import N_PARAMS, GreyBoxModel
from gbe_filters.model.modelfile import model_to_dict
from gbe_filters.model.trace import DEVICE, GROSS, KINETIC, KNOWN, REGEN_KNOWN, REGEN_REGRESSOR, TraceModel
from gbe_filters.model.vehicle_file import load_preset


@pytest.fixture(scope="module")
def leaf():
    veh = load_preset("leaf-2013-24")
    return veh, fit_model(TrainingConfig(vehicle=veh, n_sets=160, n_points=40))


TAPER_CAR_LINKS = ("kinetic", "regen", "base", "taper")
"""The default link groups of the Leaf preset: it tapers its regeneration near full charge, it has no warm-up."""


def _segments(model, tel):
    return Segmenter(SegmenterConfig(), TraceModel.from_model(model)).push(tel)


def test_the_split_adds_up_to_the_known_energy_and_the_regressor(leaf):
    veh, model = leaf
    tel = stop_and_go(veh, seed=1, measured_hvac=True)
    tm = TraceModel.from_model(model)
    dev = tel.hvac_w + veh.aux_w
    r = tm.interval_rates(
        tel.t, tel.speed_ms, tel.temperature_c, tel.mass_kg, tel.grade_deg, tel.wind_ms, dev
    )
    # known = kinetic (traction) + regeneration's known part + measured devices, interval by interval
    np.testing.assert_allclose(
        r[:, KINETIC] + r[:, REGEN_KNOWN] + r[:, DEVICE], r[:, KNOWN], rtol=0, atol=1e-6
    )
    regen = np.any(
        r[:, REGEN_REGRESSOR] != 0.0, axis=1
    )  # regeneration below the power limit, above the cut-off
    assert 0 < regen.sum() < len(r)  # both kinds of interval occur
    np.testing.assert_array_equal(
        r[regen, REGEN_REGRESSOR], r[regen, :N_PARAMS]
    )  # (measured devices: no device terms)
    assert np.all(r[regen, KINETIC] == 0.0) and not np.any(
        (r[:, KINETIC] != 0.0) & (r[:, REGEN_KNOWN] != 0.0)
    )
    th = model.theta["main"]
    e = r[:, :N_PARAMS] @ th + r[:, KNOWN]
    # a sum of terms that can cancel: its rounding error scales with the terms, not with the sum
    # (rtol 1e-12 of the sum failed by 9e-13 J on a 0.46 J interval of ~2 kJ terms on a fresh machine)
    scale = np.abs(r[:, :N_PARAMS]) @ np.abs(th) + np.abs(r[:, KNOWN])
    assert np.all(np.abs(r[:, GROSS] - np.abs(e)) <= 1e-12 * scale)
    seg = _segments(model, tel)[3]  # the segment carries the sums
    assert seg.gross_j >= abs(seg.energy_j) * 0.99 and seg.device_s == pytest.approx(seg.duration_s)
    assert len(seg.regen_regressor) == N_PARAMS


def test_no_correction_predicts_as_without_link_terms(leaf):
    """At the prior the extended regressor gives the plain trace prediction, to rounding."""
    veh, model = leaf
    segs = _segments(model, stop_and_go(veh, seed=2))
    with_links, without = OnlineModel(model), OnlineModel(model, imm={"link_groups": []})
    assert with_links.estimators["main"].link_terms == TAPER_CAR_LINKS
    for s in segs:
        a, b = with_links.predict(s)[0], without.predict(s)[0]
        assert a == pytest.approx(b, rel=1e-12, abs=1e-6)


def _learn(model, plant, seeds, extra_w=0.0, **imm):
    om, plain = OnlineModel(model), OnlineModel(model, imm={"link_groups": []})
    late, late_plain = [], []
    for k, seed in enumerate(seeds):
        tel = stop_and_go(plant, seed=seed, measured_hvac=True)
        tel.power_w = tel.power_w + extra_w  # an unknown constant consumer beside the measured HVAC
        for s in _segments(model, tel):
            a, b = om.step(s), plain.step(s)
            if k >= len(seeds) // 2 and abs(s.energy_j) > 50e3:
                late.append(abs(a.predicted_j / s.energy_j - 1))
                late_plain.append(abs(b.predicted_j / s.energy_j - 1))
    return om, float(np.mean(late)), float(np.mean(late_plain))


def test_base_group_learns_an_unknown_constant_load(leaf):
    """600 W more than the measured HVAC and the vehicle's auxiliaries: learnt as the base power."""
    veh, model = leaf
    om, err, err_plain = _learn(model, veh, range(10, 16), extra_w=600.0)
    lc = om.estimators["main"].link_corrections
    assert lc["base_w"] == pytest.approx(600.0, abs=60.0)
    assert lc["kinetic_scale"] == pytest.approx(1.0, abs=0.05) and lc["regen_scale"] == pytest.approx(
        1.0, abs=0.05
    )
    groups = om.stats()["estimators"]["main"]["groups"]
    assert groups["base"]["observable"] and not groups["hvac"]["observable"]  # measured HVAC: the law is out
    assert err < 0.5 * err_plain


def test_kinetic_group_learns_the_rotating_mass(leaf):
    """A plant with 25 % more rotating mass than the model: learnt as the kinetic scale."""
    veh, model = leaf
    plant = veh.with_changes(rotational_mass_factor=veh.rotational_mass_factor * 1.25)
    om, err, err_plain = _learn(model, plant, range(10, 16))
    lc = om.estimators["main"].link_corrections
    assert lc["kinetic_scale"] == pytest.approx(1.25, abs=0.05)
    assert lc["regen_scale"] > 1.05  # and more kinetic energy comes back in braking
    assert om.stats()["estimators"]["main"]["groups"]["kinetic"]["observable"]
    assert err < 0.5 * err_plain


def test_the_updated_model_carries_the_link_corrections(leaf, tmp_path):
    """Saved and reloaded, the updated model predicts what the online model predicts (trace of the new model)."""
    veh, model = leaf
    plant = veh.with_changes(rotational_mass_factor=veh.rotational_mass_factor * 1.2, eta_regen=0.6)
    om = OnlineModel(model)
    for seed in range(20, 24):
        tel = stop_and_go(plant, seed=seed, measured_hvac=True)
        tel.power_w = tel.power_w + 400.0
        for s in _segments(model, tel):
            om.step(s)
    saved = om.current_model()
    assert (
        saved.link["kinetic_scale"] > 1.1 and saved.link["regen_scale"] < 0.95 and saved.link["base_w"] > 250
    )
    assert saved.regen.efficiency == pytest.approx(model.regen.efficiency * saved.link["regen_scale"])
    path = tmp_path / "m.json"
    saved.save(path)
    again = GreyBoxModel.load(path)
    assert again.link == saved.link
    frozen = OnlineModel(again, estimator="none")
    tel = stop_and_go(plant, seed=30, measured_hvac=True)
    tel.power_w = tel.power_w + 400.0
    online = [om.step(s, update=False).predicted_j for s in _segments(model, tel)]
    reloaded = [frozen.step(s, update=False).predicted_j for s in _segments(again, tel)]
    assert sum(reloaded) == pytest.approx(sum(online), rel=0.01)
    meas = sum(s.energy_j for s in _segments(model, tel))
    assert abs(sum(reloaded) / meas - 1) < abs(sum(frozen_prior(model, tel)) / meas - 1) / 3


def frozen_prior(model, tel):
    fr = OnlineModel(model, estimator="none")
    return [fr.step(s, update=False).predicted_j for s in _segments(model, tel)]


def test_link_file_values_are_checked():
    m = GreyBoxModel.default()
    d = model_to_dict(m)
    assert "link" not in d  # a model nobody updated writes no link block (files stay as they were)
    d["link"] = {"kinetic_scale": 1.2, "regen_scale": 0.8, "base_w": 350.0}
    assert GreyBoxModel.from_dict(d).link == d["link"]
    for bad in (
        {"kinetic_scale": 0.0},
        {"regen_scale": math.inf},
        {"base_w": 1e9},
        {"other": 1.0},
        {"base_w": True},
    ):
        with pytest.raises(ModelFileError, match="link"):
            GreyBoxModel.from_dict({**d, "link": bad})
    with pytest.raises(InputError):
        m.with_link({"kinetic_scale": -1.0})


def test_extended_regressor_shapes_and_settings():
    m = GreyBoxModel.default()
    est = ImmEstimator.from_model(m)
    phi = np.asarray(m.phi(15.0, 10.0, 1100.0, 0.0, 0.0))
    assert est.predict(phi)[0] == pytest.approx(est.predict(np.concatenate([phi, [0.0, 0.0, 0.0]]))[0])
    with pytest.raises(InputError, match="with the link terms"):
        est.predict(np.zeros(N_PARAMS + 1))
    none = ImmEstimator.from_model(m, settings=ImmSettings(link_groups=()))
    with pytest.raises(InputError, match="last dimension 21, got 24"):
        none.predict(np.zeros(N_PARAMS + 3))
    for bad in (
        {"link_groups": ("kinetic", "kinetic")},
        {"link_groups": ("brakes",)},
        {"link_groups": "base"},
        {"group_prior_std": {"base": 0.0}},
    ):
        with pytest.raises(InputError):
            ImmSettings(**bad)


def test_state_round_trip_keeps_the_link_groups(leaf):
    veh, model = leaf
    om = OnlineModel(model)
    segs = _segments(model, stop_and_go(veh, seed=5, measured_hvac=True))
    for s in segs[:10]:
        om.step(s)
    back = OnlineModel.from_state_dict(om.state_dict())
    assert back.estimators["main"].link_terms == TAPER_CAR_LINKS
    for s in segs[10:]:
        a, b = om.step(s), back.step(s)
        assert a.predicted_j == b.predicted_j
    assert om.stats()["estimators"]["main"]["groups"] == back.stats()["estimators"]["main"]["groups"]


def test_noise_scales_with_the_gross_energy_for_trace_segments():
    adaptive, fixed = NoiseConfig().build(), NoiseConfig(model="fixed").build()
    # a segment that accelerates and brakes back: net 30 kJ, 400 kJ through the battery either way
    assert adaptive.variance(30e3, gross_unit_j=400e3) == pytest.approx(adaptive.variance(400e3))
    assert adaptive.variance(30e3) == pytest.approx(adaptive.variance(30e3, gross_unit_j=math.nan))
    assert fixed.variance(30e3, gross_unit_j=400e3) == fixed.variance(
        30e3
    )  # the paper's relative noise on the net


def test_the_learnt_models_energy_is_what_the_online_model_predicts_at_steady_speed(leaf):
    """``GreyBoxModel.energy()`` of ``current_model()`` includes the learnt base power and the link corrections.

    At a steady speed (no kinetic term) in traction the two agree to rounding; downhill in regeneration the
    online prediction is the regeneration link linearised at the trace's prior, the model's the link itself.
    """
    veh, model = leaf
    om, _, _ = _learn(model, veh, range(10, 16), extra_w=600.0)
    cm = om.current_model()
    assert cm.link["base_w"] > 400.0
    t = np.arange(0.0, 900.0, 0.2)
    n = len(t)
    for v0, grade, tol in ((15.0, 0.0, 1e-12), (8.0, 2.0, 1e-12), (20.0, -3.0, 1e-4)):
        tel = Telemetry(t, np.full(n, v0), np.full(n, 5e3), np.full(n, 10.0), np.full(n, grade),
                        np.full(n, 1600.0), np.zeros(n), np.full(n, np.nan))  # fmt: skip
        seg = _segments(model, tel)[1]
        online = om.predict(seg)[0]
        api = float(cm.energy(v0, 10.0, 1600.0, grade, 0.0, distance=seg.distance_m))
        prior = float(model.energy(v0, 10.0, 1600.0, grade, 0.0, distance=seg.distance_m))
        assert api == pytest.approx(online, rel=tol)
        assert abs(prior / online - 1) > 0.05  # the learnt 600 W is in both, not in the prior
