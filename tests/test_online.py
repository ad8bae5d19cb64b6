"""OnlineModel: per-regime estimators fed by segments (gbe_filters.filters.online)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gbe_filters.errors import InputError
from gbe_filters.filters import EstimatorStateError
from gbe_filters.filters.online import OnlineModel
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.inputs import ExtrapolationWarning
from gbe_filters.model.segment import Segment

ENV = {"temperature_c": 15.0, "mass_kg": 1130.0, "grade_deg": 0.0, "wind_ms": 5.0}


@pytest.fixture(scope="module")
def model() -> GreyBoxModel:
    return GreyBoxModel.default()


def seg(model: GreyBoxModel, v: float, factor: float = 1.01, dist: float = 500.0, **env) -> Segment:
    e = {**ENV, **env}
    energy = factor * float(model.energy(v, *e.values(), distance=dist))
    return Segment(dist, dist / v, v, energy, **e)


def grid_error(om: OnlineModel, model: GreyBoxModel, factor: float = 1.01, **env) -> float:
    e = {**ENV, **env}
    v = np.linspace(5, 44, 40)
    truth = factor * model.energy(v, *e.values())
    return float(np.abs(om.current_model().energy(v, *e.values()) / truth - 1).mean())


@pytest.mark.parametrize("estimator", ["rls", "kf", "kf-rw"])
def test_direct_path_learns_fig6_deviation(model, estimator):
    om = OnlineModel(model, estimator=estimator)
    rng = np.random.default_rng(0)
    for v in rng.uniform(5, 44, 20):
        res = om.update(seg(model, v, 1.01 * (1 + 0.005 * rng.standard_normal())))
        assert res.status == "updated" and res.regime == "main"
        assert res.innovation_j == pytest.approx(res.measured_j - res.predicted_j)
    assert grid_error(om, model) <= 0.0025
    assert om.n_updated == om.n_segments == 20
    assert om.estimators["tail"].n_updates == 0


def test_tail_wind_updates_the_tail_estimator(model):
    om = OnlineModel(model, estimator="rls")  # one independent estimator per regime (imm shares: test_imm.py)
    before = om.estimators["main"].state_dict()
    res = om.update(seg(model, 20.0, wind_ms=-15.0))
    assert res.regime == "tail" and om.estimators["tail"].n_updates == 1
    assert om.estimators["main"].state_dict() == before


def test_predict_scales_with_distance(model):
    om = OnlineModel(model)
    m1, v1 = om.predict(seg(model, 13.0, dist=500.0))
    m2, v2 = om.predict(seg(model, 13.0, dist=1000.0))
    assert m2 == pytest.approx(2 * m1) and v2 == pytest.approx(4 * v1)
    assert m1 == pytest.approx(float(model.energy(13.0, *ENV.values())))
    hot = Segment(500.0, 500.0 / 13.0, 13.0, 150e3, **{**ENV, "temperature_c": 60.0})  # outside the ranges
    m_hot, _ = om.predict(hot)  # extrapolated, not refused
    with pytest.warns(ExtrapolationWarning):
        want = float(model.energy(13.0, 60.0, *list(ENV.values())[1:], allow_extrapolation=True))
    assert m_hot == pytest.approx(want)
    up = om.step(hot)
    assert up.status == "skipped" and up.reason == "out_of_range" and up.extrapolated
    assert up.predicted_j == pytest.approx(m_hot) and om.stats()["n_extrapolated"] == 1
    with pytest.raises(InputError):
        om.predict(Segment(500.0, 0.0, 13.0, 150e3, **ENV))  # duration 0: nothing to predict


@pytest.mark.parametrize(
    "fields, reason",
    [
        ({"temperature_c": 60.0}, "out_of_range"),
        ({"mass_kg": 900.0}, "out_of_range"),
        ({"wind_ms": -25.0}, "out_of_range"),
        ({"grade_deg": 5.0}, "out_of_range"),
        ({"energy_j": math.nan}, "nonfinite"),
        ({"wind_ms": math.inf}, "nonfinite"),
        ({"distance_m": 0.0}, "bad_distance"),
        ({"speed_ms": 1.0}, "speed_out_of_range"),
        ({"speed_ms": -3.0}, "speed_out_of_range"),
    ],
)
def test_unusable_segments_are_counted_and_skipped(model, fields, reason):
    om = OnlineModel(
        model, estimator="rls"
    )  # no advance member: untouched (imm advances per km: test_imm.py)
    base = {"distance_m": 500.0, "duration_s": 40.0, "speed_ms": 12.5, "energy_j": 1.3e5, **ENV}
    before = om.state_dict()["estimators"]
    res = om.update(Segment(**{**base, **fields}))
    assert res.status == "skipped" and res.reason == reason and not res.accepted
    assert om.skipped[reason] == 1 and om.stats()["n_skipped"] == 1
    assert om.state_dict()["estimators"] == before


def test_unsteady_segments_skipped_only_on_request(model):
    s = Segment(500.0, 40.0, 12.5, 1.3e5, **ENV, steady=False)
    assert OnlineModel(model).update(s).status == "updated"
    om = OnlineModel(model, skip_unsteady=True)
    assert om.update(s).reason == "unsteady"


def test_noise_var_override_changes_the_weight(model):
    a, b = OnlineModel(model), OnlineModel(model)
    s = seg(model, 15.0, 1.05)
    a.update(s, noise_var=1e2)
    b.update(s, noise_var=1e10)
    pa, pb = a.predict(s)[0], b.predict(s)[0]
    assert abs(pa - s.energy_j) < abs(pb - s.energy_j)


def test_current_model_is_a_greybox_model_with_updated_theta(model):
    om = OnlineModel(model, estimator="rls")  # the tail regime keeps its prior (imm shares the correction)
    for v in (8.0, 15.0, 25.0, 35.0):
        om.update(seg(model, v))
    cm = om.current_model()
    assert isinstance(cm, GreyBoxModel)
    assert not np.array_equal(cm.theta["main"], model.theta["main"])
    assert np.array_equal(cm.theta["tail"], model.theta["tail"])
    assert cm.metadata["online"]["n_updated"] == 4
    assert np.allclose(cm.cov["main"], cm.cov["main"].T)


@pytest.mark.parametrize("path", ["direct", "paper"])
@pytest.mark.parametrize("estimator", ["rls", "kf-rw"])
def test_state_round_trip_continues_bit_identically(model, path, estimator):
    rng = np.random.default_rng(1)
    speeds = rng.uniform(5, 44, 50)
    winds = np.where(rng.uniform(size=50) < 0.3, -15.0, 5.0)
    a = OnlineModel(model, estimator=estimator, update_path=path)
    for v, w in zip(speeds[:25], winds[:25]):
        a.update(seg(model, v, wind_ms=w))
    a.update(Segment(500.0, 50.0, 10.0, 1e5, 99.0, 1130.0, 0.0, 5.0))  # a skip is part of the state too
    b = OnlineModel.from_state_dict(json.loads(json.dumps(a.state_dict())))
    for v, w in zip(speeds[25:], winds[25:]):
        ra, rb = a.update(seg(model, v, wind_ms=w)), b.update(seg(model, v, wind_ms=w))
        assert ra == rb
    assert a.state_dict() == b.state_dict()
    assert b.skipped["out_of_range"] == 1


def test_malformed_online_state_is_a_clear_error(model):
    d = OnlineModel(model).state_dict()
    for bad in (
        {**d, "format": "x"},
        {**d, "version": 7},
        {**d, "config": {}},
        {**d, "paper": {**d["paper"], "buffer": [[1.0]]}},
    ):
        with pytest.raises(EstimatorStateError):
            OnlineModel.from_state_dict(bad)


def test_paper_path_refits_beta_by_kriging_and_learns(model):
    om = OnlineModel(model, update_path="paper", paper_batch=20)
    rng = np.random.default_rng(2)
    results = [
        om.update(seg(model, v, 1.01 * (1 + 0.005 * rng.standard_normal()))) for v in rng.uniform(5, 44, 20)
    ]
    assert all(r.status == "buffered" for r in results)
    assert om.n_refits == 1 and results[-1].n_refits == 1
    assert om.estimators["main"].n_updates == 4  # the four beta components of one set
    assert grid_error(om, model) <= 0.0025 < grid_error(OnlineModel(model), model)


def test_paper_path_drops_too_small_sets_on_environment_change(model):
    om = OnlineModel(model, update_path="paper")
    for v in (10.0, 20.0, 30.0):
        om.update(seg(model, v))
    om.update(seg(model, 15.0, temperature_c=30.0))  # new environment: the 3-point set is dropped
    assert om.paper_skipped["too_few_points"] == 1 and om.n_refits == 0


def test_bad_configuration_raises(model):
    with pytest.raises(InputError):
        OnlineModel(model, estimator="ekf")
    with pytest.raises(InputError):
        OnlineModel(model, update_path="x")
    with pytest.raises(InputError):
        OnlineModel(model, noise_rel=0.0)


def test_updates_through_the_regeneration_link_of_a_real_vehicle():
    """A Leaf model learns +8 % rolling resistance from flat and downhill segments alike (traction and regen)."""
    from gbe_filters.fit.training import TrainingConfig, fit_model
    from gbe_filters.model.battery import battery_energy, traction_region
    from gbe_filters.model.vehicle_file import load_preset

    veh = load_preset("leaf-ze1-62")
    leaf = fit_model(TrainingConfig(vehicle=veh, n_sets=120, n_points=30))
    aged = veh.with_changes(c1=veh.c1 * 1.08)
    rng = np.random.default_rng(7)
    n = 600
    v, t = rng.uniform(8, 30, n), rng.uniform(0, 30, n)
    m, g = rng.uniform(*veh.mass_range_kg, n), rng.uniform(-3.5, 2.0, n)
    truth = battery_energy(v, t, m, g, 0.0, aged)
    regen = ~traction_region(v, t, m, g, 0.0, aged)
    assert 0.2 < regen.mean() < 0.6
    om = OnlineModel(leaf, estimator="kf", saturation=None)
    before = np.array(
        [om.predict(Segment(500.0, 500.0 / v[i], v[i], truth[i], t[i], m[i], g[i], 0.0))[0] for i in range(n)]
    )
    for i in range(n):
        assert (
            om.update(Segment(500.0, 500.0 / v[i], v[i], truth[i], t[i], m[i], g[i], 0.0)).status == "updated"
        )
    after = np.array(
        [om.predict(Segment(500.0, 500.0 / v[i], v[i], truth[i], t[i], m[i], g[i], 0.0))[0] for i in range(n)]
    )
    err_before, err_after = np.abs(before - truth), np.abs(after - truth)
    assert err_after[regen].mean() < 0.4 * err_before[regen].mean()
    assert err_after[~regen].mean() < 0.4 * err_before[~regen].mean()
    assert om.speed_range == leaf.ranges["speed_ms"]


def test_version_2_state_resumes_with_the_fixed_noise_it_ran_with(model):
    om = OnlineModel(model, estimator="rls")
    for v in (8.0, 15.0, 25.0):
        om.update(seg(model, v))
    d = json.loads(json.dumps(om.state_dict()))
    new = (
        "imm",
        "noise_model",
        "noise_initial_rel",
        "noise_prior_segments",
        "noise_memory_segments",
        "noise_dof",
    )
    old = {**d, "version": 2, "config": {k: v for k, v in d["config"].items() if k not in new}}
    del old["noise"]
    del old["counters"]["distance_km"]
    back = OnlineModel.from_state_dict(old)
    assert back.estimator == "rls" and back.noise.config.model == "fixed"
    for m_ in (om, back):
        m_.update(seg(model, 30.0))
    assert np.array_equal(back.theta(), om.theta())
    with pytest.raises(EstimatorStateError):
        OnlineModel.from_state_dict({**d, "version": 1})


def test_the_predictive_std_covers_what_it_claims_on_data_with_that_noise():
    """Segments with 5 % Gaussian noise, a model that knows it (fixed noise 5 %): the 90 % interval covers ~90 %.

    ``predictive_var_j2`` is the variance of the measured energy: parameter uncertainty plus segment noise; the
    parameter part alone (the former ``predicted_std_j``) covers far less.
    """
    from gbe_filters.model.segment import Segment

    model = GreyBoxModel.default()
    online = OnlineModel(model, estimator="none", noise_model="fixed", noise_rel=0.05, regressor="mean-speed")
    rng = np.random.default_rng(11)
    inside = inside_param = 0
    n = 600
    for _ in range(n):
        v, t, m = rng.uniform(8, 30), rng.uniform(-10, 35), rng.uniform(1000, 1200)
        e = float(model.energy(v, t, m, 0.0, 0.0))
        seg = Segment(500.0, 500.0 / v, v, e * (1 + 0.05 * rng.standard_normal()), t, m, 0.0, 0.0)
        up = online.step(seg, update=False)
        z = abs(up.measured_j - up.predicted_j)
        inside += z <= 1.6448536 * math.sqrt(up.predictive_var_j2)
        inside_param += z <= 1.6448536 * math.sqrt(up.predicted_var_j2)
        assert up.noise_var_j2 == pytest.approx((0.05 * up.predicted_j) ** 2, rel=1e-9)
    assert 0.86 <= inside / n <= 0.94  # binomial sd 1.2 %
    assert inside_param / n < 0.5


def test_a_trips_parameter_variance_adds_its_segments_correlated():
    """Two identical segments: the sum's parameter variance is 4x one's (same parameters), the noise's 2x."""
    from gbe_filters.model.segment import Segment

    model = GreyBoxModel.default()
    online = OnlineModel(model, estimator="rls", regressor="mean-speed")
    seg = Segment(500.0, 40.0, 12.5, 150e3, 10.0, 1100.0, 0.0, 0.0)
    regime, phi, offset, nvar = online.segment_terms(seg)
    one_mean, one_var = online.predict_sum({regime: phi}, offset, 0.0)
    two_mean, two_var = online.predict_sum({regime: 2 * phi}, 2 * offset, 2 * nvar)
    up = online.step(seg, update=False)
    assert one_mean == pytest.approx(up.predicted_j, rel=1e-12) and one_var == pytest.approx(
        up.predicted_var_j2, rel=1e-12
    )
    assert nvar == pytest.approx(up.noise_var_j2, rel=1e-12)
    assert two_mean == pytest.approx(2 * one_mean, rel=1e-12)
    assert two_var == pytest.approx(4 * one_var + 2 * nvar, rel=1e-12)
