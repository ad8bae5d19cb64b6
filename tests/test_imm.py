"""The imm estimator (gbe_filters.filters.imm): protocol, shared regimes, per-km advance, tracking, resume."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gbe_filters.compare import compare_estimators
from gbe_filters.errors import EstimatorStateError, GbeError, InputError
from gbe_filters.filters import check_estimator, estimator_kinds
from gbe_filters.filters.imm import DEFAULT_GROUPS, ImmEstimator, ImmSettings, transition
from gbe_filters.filters.online import OnlineModel
from gbe_filters.model.greybox import PARAM_NAMES, GreyBoxModel
from gbe_filters.model.segment import Segment

ENV = {"temperature_c": 15.0, "mass_kg": 1100.0, "grade_deg": 0.0, "wind_ms": 0.0}


@pytest.fixture(scope="module")
def model() -> GreyBoxModel:
    return GreyBoxModel.default()


def seg(model: GreyBoxModel, v: float, factor: float = 1.05, **env) -> Segment:
    e = {**ENV, **env}
    return Segment(500.0, 500.0 / v, v, factor * float(model.energy(v, *e.values())), **e)


def test_imm_is_the_default_kind_and_listed_first(model):
    assert estimator_kinds()[0] == "imm"
    assert OnlineModel(model).estimator == "imm"


@pytest.mark.parametrize("regime", ["main", "tail"])
@pytest.mark.parametrize("residual_std", [0.03, None])
def test_check_estimator_passes(model, regime, residual_std):
    rep = check_estimator(lambda: ImmEstimator.from_model(model, regime, residual_std=residual_std))
    assert rep.passed and rep.results["advance"][0] and rep.results["learns"][0]


@settings(max_examples=60, derandomize=True, deadline=None)
@given(a=st.floats(0.001, 0.5), b=st.floats(0.001, 0.5), k1=st.floats(0.0, 8.0), k2=st.floats(0.0, 8.0))
def test_transition_is_a_markov_semigroup(a, b, k1, k2):
    p = np.array([[1 - a, a], [b, 1 - b]])

    def mat(k: float) -> np.ndarray:
        t = transition(a, b, k)
        return np.array([[t[0], t[1]], [t[2], t[3]]])

    assert np.allclose(mat(k1).sum(axis=1), 1.0)
    assert np.allclose(
        mat(k1) @ mat(k2), mat(k1 + k2), atol=1e-12
    )  # advancing d1 then d2 = advancing d1 + d2
    assert np.allclose(mat(3.0), np.linalg.matrix_power(p, 3), atol=1e-12)
    assert np.allclose(mat(0.0), np.eye(2))


def test_settings_are_validated(model):
    with pytest.raises(InputError):
        ImmSettings(p_enter_change=0.6, p_leave_change=0.6)  # no real k-th power of Pi
    with pytest.raises(InputError):
        ImmSettings(var_cap=0.5)
    with pytest.raises(InputError):
        ImmEstimator.shared(model, ImmSettings(groups={"rolling": ("b0_1", "no_such_parameter")}))
    for bad in ({"change_std": -1.0}, {"no_such_setting": 1.0}):
        with pytest.raises(InputError):
            OnlineModel(model, imm=bad)


def test_regimes_share_one_correction(model):
    om = OnlineModel(model)
    main, tail = om.estimators["main"], om.estimators["tail"]
    assert main.core is tail.core
    th_main = main.theta.copy()
    res = om.update(seg(model, 20.0, 1.05, wind_ms=-15.0))  # a tail-wind segment, 5 % above the model
    assert res.regime == "tail" and res.status == "updated"
    assert not np.array_equal(main.theta, th_main)  # the main regime learnt from it too
    assert np.allclose(main.correction, tail.correction)
    assert main.correction[list(DEFAULT_GROUPS).index("aero")] > 0


def test_advance_is_per_km_and_counted_once_for_shared_views(model):
    om = OnlineModel(model)
    core = om.estimators["main"].core
    P0 = om.estimators["main"].P
    th0 = om.theta("main")
    om.advance(1500.0)  # both views are told; the shared state advances once
    assert core.odometer_km == pytest.approx(1.5) and om.distance_km == pytest.approx(1.5)
    assert np.array_equal(om.theta("main"), th0)
    assert np.all(
        np.diag(om.estimators["main"].P) >= np.diag(P0) * (1 - 1e-12)
    )  # never shrinks (at the cap here)
    out = om.update(Segment(500.0, 40.0, 12.5, 1.3e5, **{**ENV, "temperature_c": 60.0}))  # outside: skipped
    assert out.status == "skipped" and core.odometer_km == pytest.approx(2.0)  # but driven
    assert np.array_equal(om.theta("main"), th0)
    with pytest.raises(GbeError):
        om.estimators["main"].advance(-1.0)


def test_process_noise_grows_with_distance_not_with_updates(model):
    """Two models see the same updates; the one told of more km between them stays more uncertain."""
    a, b = OnlineModel(model), OnlineModel(model)
    for v in np.linspace(8, 35, 30):
        s = seg(model, float(v), 1.02)
        a.update(s)
        b.update(s)
        b.advance(2000.0)  # 2 km driven without a usable segment
    names = a.estimators["main"].group_names
    G = len(names)
    va = dict(zip(names, np.diag(a.estimators["main"].core.cov)[:G]))
    vb = dict(zip(names, np.diag(b.estimators["main"].core.cov)[:G]))
    assert all(vb[g] >= va[g] for g in names)
    assert all(vb[g] > 1.1 * va[g] for g in ("rolling", "aero", "base"))  # the groups these segments inform


def test_gravity_unobservable_on_a_flat_road_is_reported_not_drifted(model):
    om = OnlineModel(model)
    rng = np.random.default_rng(0)
    for v in rng.uniform(6, 40, 200):
        om.update(seg(model, float(v), 1.04 * (1 + 0.005 * rng.standard_normal())))
    st_ = om.stats()
    g = st_["estimators"]["main"]["groups"]
    assert g["gravity"]["scale"] == 1.0  # exactly: no information, no cross-covariance
    # mean-speed segments carry no link terms either: kinetic and regen stay unobservable too; and at one
    # temperature the HVAC law's scale is a constant power, which the base power (wider prior) takes
    assert st_["unobservable_groups"] == ["gravity", "hvac", "kinetic", "regen"]
    assert not g["gravity"]["observable"] and g["rolling"]["observable"] and g["base"]["observable"]
    seasons = OnlineModel(model)
    for v, temp in zip(rng.uniform(6, 40, 200), rng.uniform(-15, 35, 200)):
        seasons.update(seg(model, float(v), 1.04, temperature_c=float(temp)))
    assert "hvac" not in seasons.stats()["unobservable_groups"]
    hilly = OnlineModel(model)
    for v, gr in zip(rng.uniform(6, 40, 200), rng.uniform(-4, 4, 200)):
        hilly.update(seg(model, float(v), 1.04, grade_deg=float(gr)))
    assert "gravity" not in hilly.stats()["unobservable_groups"]


def test_no_single_sub_parameter_is_clipped(model):
    """A 25 % deviation of the rolling resistance is learnt as one scale of the rolling group."""
    om = OnlineModel(model)
    rng = np.random.default_rng(1)
    th0 = model.theta["main"]
    roll = [PARAM_NAMES.index(p) for p in DEFAULT_GROUPS["rolling"]]
    true = th0.copy()
    true[roll] *= 1.25
    for _ in range(600):
        v, t, m, g = rng.uniform(6, 40), rng.uniform(-20, 50), rng.uniform(1000, 1200), rng.uniform(-4, 4)
        phi = model.phi(v, t, m, g, 0.0)
        om.update_values(v, t, m, g, 0.0, float(phi @ true) * (1 + 0.003 * rng.standard_normal()))
    rel = om.theta("main")[roll] / th0[roll] - 1
    assert np.all(rel > 0.15)  # far beyond the paper's +-10 % saturation
    assert om.estimators["main"].correction[list(DEFAULT_GROUPS).index("rolling")] > 0.15


def test_tracks_a_mass_step_far_better_than_rls(model):
    res = compare_estimators(["imm", "rls"], "mass-step", model=model, n_segments=6000, seed=3)
    imm, rls = res.runs["imm"].final_rel_error, res.runs["rls"].final_rel_error
    assert imm < 0.005 and imm < rls / 5


def test_long_run_keeps_covariances_symmetric_and_positive(model):
    est = ImmEstimator.from_model(model, "main")
    rng = np.random.default_rng(2)
    n = 20000
    phi = model.phi(
        rng.uniform(5, 44, n),
        rng.uniform(-20, 50, n),
        rng.uniform(1000, 1200, n),
        rng.uniform(-4, 4, n),
        rng.uniform(-10, 20, n),
    )
    y = phi @ model.theta["main"] * (1 + 0.005 * rng.standard_normal(n))
    for i in range(n):
        est.advance(0.5)
        assert est.update(phi[i], y[i], (0.005 * y[i]) ** 2).accepted
    P = est.core._P
    assert np.isfinite(est.theta).all()
    for j in range(2):
        assert np.allclose(P[j], P[j].T, rtol=1e-12, atol=1e-18)
        ev = np.linalg.eigvalsh(0.5 * (P[j] + P[j].T))
        assert ev.min() > -1e-12 * ev.max()


def test_online_state_resumes_bit_identically_with_one_shared_state(model):
    rng = np.random.default_rng(4)
    segs = [
        seg(model, float(v), 1.03 * (1 + 0.01 * rng.standard_normal()), wind_ms=float(w))
        for v, w in zip(rng.uniform(6, 40, 80), rng.uniform(-16, 10, 80))
    ]
    a = OnlineModel(model)
    for s in segs[:40]:
        a.update(s)
    b = OnlineModel.from_state_dict(json.loads(json.dumps(a.state_dict())))
    assert b.estimators["main"].core is b.estimators["tail"].core
    for s in segs[40:]:
        ra, rb = a.update(s), b.update(s)
        assert ra.predicted_j == rb.predicted_j
    for r in ("main", "tail"):
        assert np.array_equal(a.theta(r), b.theta(r)) and np.array_equal(a.estimators[r].P, b.estimators[r].P)
    assert a.noise.rel == b.noise.rel
    assert json.dumps(a.state_dict()) == json.dumps(b.state_dict())


def test_custom_shared_views_resume_through_from_state_dicts(model):
    views = ImmEstimator.shared(model, ImmSettings(change_std=0.05))
    om = OnlineModel(model, estimator=views)
    om.update(seg(model, 15.0))
    back = OnlineModel.from_state_dict(om.state_dict(), estimator=ImmEstimator.shared(model))
    assert back.estimators["main"].core is back.estimators["tail"].core
    assert back.estimators["main"].core.settings.change_std == 0.05
    assert np.array_equal(back.theta("main"), om.theta("main"))


def test_malformed_state_is_refused(model):
    d = ImmEstimator.from_model(model).state_dict()
    for bad in (
        {**d, "version": 99},
        {**d, "core": {**d["core"], "x": [[math.nan] * 25] * 2}},
        {**d, "core": {**d["core"], "n_state": 3}},
        {**d, "loading": "x"},
        "not a dict",
    ):
        with pytest.raises(EstimatorStateError):
            ImmEstimator.from_state_dict(bad)
