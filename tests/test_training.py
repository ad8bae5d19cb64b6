"""Offline training S1-S5 meets the issue's error targets at a small, fast size."""

import numpy as np
import pytest

from gbe_filters.fit.training import TrainingConfig, fit_beta3, fit_model, rls_fit
from gbe_filters.fit.validation import validate
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.physics import physics_theta


@pytest.fixture(scope="module")
def small_model():
    return fit_model(TrainingConfig(n_sets=240, n_points=40, seed=3))


def test_small_fit_meets_targets(small_model):
    s = validate(small_model, seed=11, n_test=3000).summary
    assert s["max_rel_error_exact_region"] <= 0.015
    assert s["p99_rel_error"] <= 0.025
    assert s["mean_rel_error"] <= 0.003
    assert s["n_excluded"] > 0
    # main-regime cells (w >= -10); the -12 m/s cell is checked on the shipped model below
    for row in s["table_vi"] + [r for r in s["table_vii"] if r["wind_ms"] >= -10]:
        assert abs(row["greybox_vs_baseline"]) <= 0.005


def test_shipped_model_meets_every_figure():
    s = validate(GreyBoxModel.default(), seed=1, n_test=5000).summary
    assert s["max_rel_error_exact_region"] <= 0.015
    assert s["p99_rel_error"] <= 0.025
    assert s["mean_rel_error"] <= 0.003
    for row in s["table_vi"] + s["table_vii"]:
        assert abs(row["greybox_vs_baseline"]) <= 0.005


def test_noise_free_fit_reaches_structure_floor():
    m = fit_model(TrainingConfig(n_sets=160, n_points=30, noise_rel=0.0, seed=4))
    s = validate(m, seed=12, n_test=3000).summary
    assert s["max_rel_error_exact_region"] <= 0.010


def test_weighted_s5_beats_paper_s5():
    cfg = dict(n_sets=200, n_points=40, seed=5)
    w = validate(fit_model(TrainingConfig(s5="weighted", **cfg)), seed=13, n_test=2000).summary
    p = validate(fit_model(TrainingConfig(s5="paper", **cfg)), seed=13, n_test=2000).summary
    assert w["mean_rel_error"] * 2 < p["mean_rel_error"]
    assert w["max_rel_error_exact_region"] < p["max_rel_error_exact_region"]


def test_main_regime_close_to_physics(small_model):
    th = small_model.theta["main"]
    ref = physics_theta()
    # the well-excited physical sub-parameters: b_01 (rolling), b_03 (gravity), b_23 (drag)
    for i in (6, 8, 17):
        assert th[i] == pytest.approx(ref[i], rel=0.05)
    assert th[20] == 0.0
    for r in ("main", "tail"):
        c = small_model.cov[r]
        np.testing.assert_allclose(c, c.T)
        assert np.all(np.linalg.eigvalsh(c) > 0)


def test_seed_reproducible():
    a = fit_model(TrainingConfig(n_sets=40, n_points=20, seed=9))
    b = fit_model(TrainingConfig(n_sets=40, n_points=20, seed=9))
    c = fit_model(TrainingConfig(n_sets=40, n_points=20, seed=10))
    np.testing.assert_array_equal(a.theta["main"], b.theta["main"])
    assert not np.array_equal(a.theta["main"], c.theta["main"])


def test_beta3_from_drag_data():
    b31, var, per_set = fit_beta3(
        TrainingConfig(n_drag_sets=8, n_points=40, noise_rel=0.0), np.random.default_rng(0)
    )
    assert b31 > 0 and var > 0 and per_set.size == 8
    assert np.std(per_set) < abs(b31)


def test_rls_fit_equals_least_squares():
    rng = np.random.default_rng(1)
    phi = rng.normal(size=(200, 4)) * [1, 10, 100, 1000]
    y = phi @ np.array([1.0, -2.0, 0.5, 0.01]) + rng.normal(0, 0.1, 200)
    th, _ = rls_fit(phi, y)
    np.testing.assert_allclose(th, np.linalg.lstsq(phi, y, rcond=None)[0], rtol=1e-6)


def test_bad_config():
    with pytest.raises(ValueError):
        fit_model(TrainingConfig(n_sets=2))
    with pytest.raises(ValueError):
        fit_model(TrainingConfig(noise_rel=-1))


def test_signed_square_tail_option_is_better_in_the_tail():
    cfg = dict(n_sets=240, n_points=40, seed=3)
    cubic_rep = validate(fit_model(TrainingConfig(**cfg)), seed=11, n_test=3000)
    sq_model = fit_model(TrainingConfig(tail_basis="signed-square", **cfg))
    sq_rep = validate(sq_model, seed=11, n_test=3000)
    cubic, sq = cubic_rep.summary, sq_rep.summary
    assert sq_model.tail_basis == "signed-square"
    assert sq["p99_rel_error"] < cubic["p99_rel_error"]

    def tail_p99(rep):
        d = rep.test
        sel = d["keep"] & (d["wind_ms"] < -10)
        return np.quantile(np.abs(d["pred"][sel] / d["truth"][sel] - 1), 0.99)

    assert tail_p99(sq_rep) < 0.5 * tail_p99(cubic_rep)
    cell = [r for r in sq["table_vii"] if r["wind_ms"] == -12.0][0]
    assert abs(cell["greybox_vs_baseline"]) <= 0.005
