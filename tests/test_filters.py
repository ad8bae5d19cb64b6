"""Online estimators: RLS (eq 13-16) and the Kalman filters (gbe_filters.filters)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from gbe_filters.errors import InputError
from gbe_filters.filters import RLS, EstimatorStateError, KalmanEstimator, prior_from_model, restore_estimator
from gbe_filters.filters.health import check_state, longrun_health
from gbe_filters.model.greybox import PARAM_NAMES, GreyBoxModel
from gbe_filters.model.physics import physics_theta


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(b).max())


def random_problem(n: int = 21, N: int = 2000, seed: int = 0):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    P0 = A @ A.T / n + 0.1 * np.eye(n)
    th0 = rng.normal(size=n)
    Phi = rng.normal(size=(N, n))
    y = Phi @ rng.normal(size=n) + 0.3 * rng.normal(size=N)
    r = rng.uniform(0.05, 0.5, N)
    return th0, P0, Phi, y, r


def filterpy_run(th0, P0, Phi, y, r, lam: float, Q=None) -> KalmanFilter:
    n = th0.shape[0]
    kf = KalmanFilter(dim_x=n, dim_z=1)
    kf.F = np.eye(n)
    kf.Q = np.zeros((n, n)) if Q is None else np.diag(Q)
    kf.P = P0.copy()
    kf.x = th0.reshape(n, 1).copy()
    kf.alpha = 1.0 / np.sqrt(lam)
    for i in range(len(y)):
        kf.predict()
        kf.update(y[i], R=r[i], H=Phi[i][None, :])
    return kf


@pytest.fixture(scope="module")
def model() -> GreyBoxModel:
    th = physics_theta()
    cov = np.diag((1e-3 * np.abs(th)) ** 2)
    return GreyBoxModel({"main": th, "tail": th}, {"main": cov, "tail": cov})


# -- equivalences ----------------------------------------------------------------
def test_kalman_matches_filterpy_to_1e12():
    th0, P0, Phi, y, r = random_problem(N=500)
    kf = filterpy_run(th0, P0, Phi, y, r, lam=0.999)
    est = KalmanEstimator(th0, P0, forgetting=0.999, var_bound=None)
    for i in range(len(y)):
        assert est.update(Phi[i], y[i], r[i]).accepted
    assert rel(est.theta, kf.x.ravel()) <= 1e-12
    assert rel(est.P, kf.P) <= 1e-12


def test_random_walk_kalman_matches_filterpy():
    th0, P0, Phi, y, r = random_problem(N=500, seed=3)
    q = np.random.default_rng(1).uniform(0, 1e-3, 21)
    kf = filterpy_run(th0, P0, Phi, y, r, lam=1.0, Q=q)
    est = KalmanEstimator(th0, P0, process_noise=q, var_bound=None)
    for i in range(len(y)):
        est.update(Phi[i], y[i], r[i])
    assert rel(est.theta, kf.x.ravel()) <= 1e-12
    assert rel(est.P, kf.P) <= 1e-11
    assert np.allclose(est.process_noise, q)


def test_rls_equals_fading_memory_kalman_over_10000_updates():
    lam = 0.9999
    th0, P0, Phi, y, r = random_problem(N=10_000, seed=1)
    rls = RLS(th0, P0, forgetting=lam, var_bound=None)
    kf = KalmanEstimator(th0, P0, forgetting=lam, var_bound=None)
    assert kf.alpha == pytest.approx(1 / np.sqrt(lam))
    for i in range(len(y)):
        a, b = rls.update(Phi[i], y[i], r[i]), kf.update(Phi[i], y[i], r[i])
        assert a.innovation == pytest.approx(b.innovation, rel=1e-9, abs=1e-12)
    assert rel(rls.theta, kf.theta) <= 1e-9
    assert rel(rls.P, kf.P) <= 1e-9
    ref = filterpy_run(th0, P0, Phi, y, r, lam)
    assert rel(rls.theta, ref.x.ravel()) <= 1e-9
    assert rel(rls.P, ref.P) <= 1e-9


def test_rls_equals_exponentially_weighted_least_squares():
    """Eq (13) with the prior as initial information, solved in closed form."""
    n, N, lam = 5, 300, 0.98
    th0, P0, Phi, y, r = random_problem(n=n, N=N, seed=2)
    rls = RLS(th0, P0, forgetting=lam, var_bound=None)
    for i in range(N):
        rls.update(Phi[i], y[i], r[i])
    w = lam ** np.arange(N - 1, -1, -1) / r
    Y = lam**N * np.linalg.inv(P0) + (Phi * w[:, None]).T @ Phi
    b = lam**N * np.linalg.solve(P0, th0) + (Phi * w[:, None]).T @ y
    assert rel(rls.theta, np.linalg.solve(Y, b)) <= 1e-9
    assert rel(rls.P, np.linalg.inv(Y)) <= 1e-9


def test_unweighted_update_uses_unit_variance():
    th0, P0, Phi, y, _ = random_problem(n=4, N=50, seed=5)
    a, b = RLS(th0, P0, 0.99), RLS(th0, P0, 0.99)
    for i in range(50):
        a.update(Phi[i], y[i])
        b.update(Phi[i], y[i], 1.0)
    assert np.array_equal(a.theta, b.theta)


def test_batch_information_form_equals_sequential():
    th0, P0, Phi, y, r = random_problem(N=5000, seed=4)
    for cls in (RLS, KalmanEstimator):
        seq = cls(th0, P0, forgetting=0.9995, var_bound=None)
        for i in range(len(y)):
            seq.update(Phi[i], y[i], r[i])
        bat = cls(th0, P0, forgetting=0.9995, var_bound=None)
        res = bat.update_batch(Phi, y, r)
        assert res.n_used == len(y) and res.n_rejected == 0
        assert rel(bat.theta, seq.theta) <= 1e-8
        assert rel(bat.P, seq.P) <= 1e-8


def test_batch_skips_bad_rows_and_random_walk_falls_back_to_sequential():
    th0, P0, Phi, y, r = random_problem(N=200, seed=6)
    y = y.copy()
    y[[3, 50]] = np.nan
    est = RLS(th0, P0, forgetting=0.999)
    res = est.update_batch(Phi, y, r)
    assert (res.n_used, res.n_rejected) == (198, 2)
    assert est.rejected_by["nonfinite_input"] == 2
    rw = KalmanEstimator(th0, P0, process_noise=1e-4)
    res = rw.update_batch(Phi, y, r)
    assert (res.n_used, res.n_rejected) == (198, 2)


# -- saturation, rejection, bounds -------------------------------------------------
@pytest.mark.parametrize("mode", ["project", "clip"])
def test_saturation_keeps_parameters_in_band(mode):
    n = 3
    th0 = np.array([1.0, 2.0, -1.0])
    est = RLS(th0, np.eye(n), forgetting=1.0, saturation=0.1, saturation_mode=mode)
    truth = np.array([1.5, 2.0, -1.0])  # 50% off in the first sub-parameter
    rng = np.random.default_rng(0)
    bits = 0
    for _ in range(200):
        phi = rng.normal(size=n)
        res = est.update(phi, phi @ truth, 1e-4)
        bits += res.saturated
        assert np.all(np.abs(est.theta - th0) <= 0.1 * np.abs(th0) + 1e-12)
    assert bits > 0 and est.n_saturated == bits
    assert est.theta[0] == pytest.approx(1.1)


def test_projected_saturation_moves_correlated_parameters():
    # Only the sum t0 + t1 is observed; its +0.6 would push t0 out of its band.
    th0 = np.array([1.0, 10.0])
    proj = RLS(th0, np.eye(2), saturation=0.1)
    clip = RLS(th0, np.eye(2), saturation=0.1, saturation_mode="clip")
    for e in (proj, clip):
        for _ in range(50):
            res = e.update([1.0, 1.0], 11.6, 1e-4)
        assert res.saturated and e.theta[0] == pytest.approx(1.1)
    assert proj.theta[1] == pytest.approx(10.5, abs=1e-6)  # t1 takes the rest: data matched
    assert abs(clip.predict([1.0, 1.0])[0] - 11.6) > 10 * abs(proj.predict([1.0, 1.0])[0] - 11.6)


def test_saturation_off_lets_parameters_move():
    est = RLS(np.array([1.0]), np.eye(1), saturation=None)
    for _ in range(20):
        est.update([1.0], 2.0, 1e-6)
    assert est.theta[0] == pytest.approx(2.0, rel=1e-4)


@pytest.mark.parametrize("cls", [RLS, KalmanEstimator])
@pytest.mark.parametrize(
    "phi, y, r, reason",
    [
        ([np.nan, 1.0, 0.0], 1.0, None, "nonfinite_input"),
        ([np.inf, 1.0, 0.0], 1.0, None, "nonfinite_input"),
        ([1.0, 1.0, 0.0], np.nan, None, "nonfinite_input"),
        ([1.0, 1.0, 0.0], np.inf, 1.0, "nonfinite_input"),
        ([1.0, 1.0, 0.0], 1.0, np.nan, "nonfinite_input"),
        ([1.0, 1.0, 0.0], 1.0, 0.0, "bad_noise_var"),
        ([1.0, 1.0, 0.0], 1.0, -1.0, "bad_noise_var"),
        ([1e20, 1.0, 0.0], 1.0, 1e-30, "ill_conditioned"),
    ],
)
def test_bad_update_is_rejected_and_leaves_state_untouched(cls, phi, y, r, reason):
    est = cls(np.array([1.0, 2.0, 3.0]), np.diag([1.0, 2.0, 3.0]), forgetting=0.99, saturation=0.5)
    est.update([0.5, 0.1, 0.2], 1.3, 0.1)
    before = est.state_dict()
    res = est.update(np.array(phi), y, r)
    assert not res.accepted and res.rejected and res.reason == reason
    after = est.state_dict()
    after["counters"]["rejected_by"][reason] -= 1
    assert after == before
    assert est.n_rejected == 1


def test_wrong_shapes_and_bad_priors_raise_input_error():
    with pytest.raises(InputError):
        RLS(np.zeros(2), np.eye(3))
    with pytest.raises(InputError):
        RLS(np.zeros(2), np.array([[1.0, 2.0], [2.0, 1.0]]))  # not positive definite
    with pytest.raises(InputError):
        RLS(np.zeros(2), np.eye(2), forgetting=0.0)
    with pytest.raises(InputError):
        RLS(np.zeros(2), np.eye(2)).update(np.zeros(3), 1.0)
    with pytest.raises(InputError):
        KalmanEstimator(np.zeros(2), np.eye(2), process_noise=[-1.0, 0.0])


def test_variance_bound_stops_wind_up_on_constant_regressor():
    n = 6
    est = RLS(np.ones(n), np.eye(n), forgetting=0.999, var_bound=10.0)
    raw = RLS(np.ones(n), np.eye(n), forgetting=0.999, var_bound=None)
    phi = np.arange(1.0, n + 1)
    for _ in range(20_000):
        est.update(phi, 21.0, 0.01)
        raw.update(phi, 21.0, 0.01)
    d = np.diag(est.P)
    assert d.max() <= 10.0 * (1 + 1e-9) and est.n_bounded > 0
    assert np.diag(raw.P).max() > 1e6  # plain RLS winds up
    assert np.linalg.eigvalsh(est.P).min() > 0
    assert est.predict(phi)[0] == pytest.approx(21.0, rel=1e-6)


def test_fixed_and_zero_variance_parameters_do_not_move(model):
    theta0, P0, fixed = prior_from_model(model, "main", 0.03)
    i31 = PARAM_NAMES.index("b3_1")
    assert fixed[i31] and not fixed.sum() - 1
    expected = np.array(model.cov["main"]) + np.diag((0.03 * model.theta["main"]) ** 2)
    assert np.allclose(P0, expected)
    est = RLS.from_model(model, forgetting=0.9999)
    rng = np.random.default_rng(0)
    phi = (
        rng.uniform(0.5, 2.0, 21)
        * np.abs(model.theta["main"]).max()
        / np.maximum(np.abs(model.theta["main"]), 1)
    )
    for _ in range(100):
        est.update(phi, 1.01 * phi @ model.theta["main"], 1.0)
    assert est.theta[i31] == model.theta["main"][i31]
    assert np.all(est.P[i31] == 0.0)
    zero = np.flatnonzero(np.diag(P0) == 0)  # physics zeros with zero fit variance
    assert np.all(est.theta[zero] == theta0[zero])


# -- save / restore --------------------------------------------------------------------
@pytest.mark.parametrize(
    "make",
    [
        lambda th, P: RLS(th, P, forgetting=0.999, saturation=0.2),
        lambda th, P: KalmanEstimator(th, P, forgetting=0.999, saturation=0.2),
        lambda th, P: KalmanEstimator(th, P, process_noise=1e-3, saturation=0.2, var_bound=2.0),
    ],
)
def test_state_dict_round_trip_continues_bit_identically(make):
    th0, P0, Phi, y, r = random_problem(N=600, seed=7)
    a = make(th0, P0)
    for i in range(300):
        a.update(Phi[i], y[i], r[i])
    b = restore_estimator(json.loads(json.dumps(a.state_dict())))
    assert type(b) is type(a)
    for i in range(300, 600):
        ra, rb = a.update(Phi[i], y[i], r[i]), b.update(Phi[i], y[i], r[i])
        assert ra == rb
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.P, b.P)
    assert a.state_dict() == b.state_dict()


def test_malformed_state_is_a_clear_error():
    d = RLS(np.zeros(2), np.eye(2)).state_dict()
    with pytest.raises(EstimatorStateError):
        restore_estimator({**d, "version": 99})
    with pytest.raises(EstimatorStateError):
        restore_estimator({**d, "kind": "nope"})
    with pytest.raises(EstimatorStateError):
        restore_estimator({**d, "theta": [1.0]})
    with pytest.raises(EstimatorStateError):
        restore_estimator({**d, "factor": [[float("nan"), 0.0], [0.0, 1.0]]})
    with pytest.raises(EstimatorStateError):
        KalmanEstimator.from_state_dict(d)
    with pytest.raises(EstimatorStateError):
        restore_estimator("x")


@pytest.mark.parametrize(
    "patch",
    [
        {"kind": ["rls"]},  # unhashable
        {"counters": {"n_updates": 0, "n_saturated": 0, "n_bounded": 0, "rejected_by": []}},
        {"config": [1]},
        {"saturation": -0.1},
        {"saturation": float("nan")},
        {"var_bound": 0.5},
        {"forgetting": 1.5},
    ],
)
def test_malformed_state_values_are_a_clear_error(patch):
    """Every malformed checkpoint is an EstimatorStateError (one line in the CLI), not a traceback."""
    for est in (RLS(np.zeros(2), np.eye(2), saturation=0.1), KalmanEstimator(np.zeros(2), np.eye(2))):
        with pytest.raises(EstimatorStateError):
            restore_estimator({**est.state_dict(), **patch})


# -- long-run numerics (issue 7; 1e6 in benchmarks/longrun_estimators.py) -----------
@pytest.mark.parametrize(
    "make",
    [
        lambda m: RLS.from_model(m, forgetting=0.9999, saturation=0.1),
        lambda m: KalmanEstimator.from_model(m, forgetting=0.9999, saturation=0.1),
        lambda m: KalmanEstimator.from_model(m, process_noise_rel=1e-4, saturation=0.1),
    ],
    ids=["rls", "kf", "kf-rw"],
)
def test_long_run_health_on_poorly_exciting_data(make):
    m = GreyBoxModel.default()
    est = make(m)
    n = 100_000 if isinstance(est, RLS) or est.process_noise is None else 30_000
    rep = longrun_health(est, m.theta["main"] * 1.005, n_updates=n, n_stretches=5, check_every=2000)
    assert rep.healthy, rep.to_dict()
    assert rep.n_checks == n // 2000 and rep.n_rejected == 0
    assert rep.max_var_ratio <= 10.0 * (1 + 1e-9)
    assert rep.final_rel_error <= 1e-3  # converged to the changed truth at the last stretch
    c = check_state(est)
    assert c["spd"] and c["in_band"] and c["finite"]


def test_state_restores_the_class_that_declares_its_kind_not_a_subclass_inheriting_it():
    """Dispatch on ``kind`` goes through the class hierarchy: a user's ``class Mine(RLS)`` does not take over."""
    from gbe_filters.filters.square_root import SquareRootEstimator

    class Mine(RLS):  # inherits kind "rls" without declaring it
        pass

    state = RLS(np.zeros(2), np.eye(2), forgetting=0.99).state_dict()
    back = SquareRootEstimator.from_state_dict(state)
    assert type(back) is RLS and back.forgetting == 0.99
    assert type(Mine.from_state_dict(state)) is Mine  # asked for explicitly, it is the subclass
    kf = KalmanEstimator(np.zeros(2), np.eye(2), process_noise=1e-3).state_dict()
    assert type(restore_estimator(kf)) is KalmanEstimator
    with pytest.raises(EstimatorStateError, match="kind 'ukf'"):
        SquareRootEstimator.from_state_dict({**state, "kind": "ukf"})


@pytest.mark.parametrize("kind", ["rls", "kf", "imm", "none"])
def test_estimators_name_a_measurement_or_regressor_that_is_not_numbers(kind):
    # a string y or phi was a bare ValueError from float() deep in the update
    from gbe_filters.filters import make_estimator

    est = make_estimator(kind, GreyBoxModel.default(), "main")
    phi = np.ones(len(PARAM_NAMES))
    with pytest.raises(InputError, match="y must be a number"):
        est.update(phi, "abc")
    with pytest.raises(InputError, match="phi must be"):
        est.predict(["a"] * len(PARAM_NAMES))
    if kind != "none":
        with pytest.raises(InputError, match="phi must be"):
            est.update(["a"] * len(PARAM_NAMES), 1.0)
        with pytest.raises(InputError, match="noise_var must be"):
            est.update(phi, 1.0, noise_var="x")
        if hasattr(est, "update_batch"):
            with pytest.raises(InputError, match="y must be numbers"):
                est.update_batch(np.ones((2, len(PARAM_NAMES))), ["a", "b"])
        theta = np.array(est.theta)
        est.update(phi, float(phi @ theta) + 1.0)  # a number still updates
        assert not np.array_equal(np.array(est.theta), theta)
