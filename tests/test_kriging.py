"""Stochastic Kriging (Section IV.B, eq 17-20)."""

import numpy as np
import pytest

from gbe_filters.errors import InputError
from gbe_filters.fit.kriging import basis, fit_kriging, fit_kriging_batch, predict_mean


def _gp_sample(seed, n=250, sigma=1.0, tau2=4.0, gamma2=1.0, beta=(2000.0, 50.0, -3.0, 0.2)):
    rng = np.random.default_rng(seed)
    x = np.sort(rng.uniform(5, 44, n))
    c = tau2 * np.exp(-sigma * (x[:, None] - x[None, :]) ** 2) + gamma2 * np.eye(n)
    y = basis(x) @ np.array(beta) + np.linalg.cholesky(c + 1e-9 * np.eye(n)) @ rng.standard_normal(n)
    return x, y, np.array(beta)


def _nll(x, y, sigma, tau2, gamma2):
    """Independent -log L (eq 20) with beta by GLS, via Cholesky."""
    n = x.size
    r = tau2 * np.exp(-sigma * (x[:, None] - x[None, :]) ** 2) + gamma2 * np.eye(n)
    chol = np.linalg.cholesky(r)
    fi = np.linalg.solve(chol, basis(x))
    yi = np.linalg.solve(chol, y)
    b = np.linalg.lstsq(fi, yi, rcond=None)[0]
    res = yi - fi @ b
    return 0.5 * (res @ res + 2 * np.sum(np.log(np.diag(chol))) + n * np.log(2 * np.pi))


@pytest.mark.parametrize("seed", [0, 2, 3])
def test_recovers_known_beta_and_noise(seed):
    x, y, beta = _gp_sample(seed)
    fit = fit_kriging(x, y)
    z = (fit.beta - beta) / np.sqrt(np.diag(fit.beta_cov))
    assert np.all(np.abs(z) < 4.0)
    assert 0.6 < fit.gamma2 / 1.0 < 1.6  # intrinsic noise level
    assert 0.3 < fit.sigma / 1.0 < 3.0  # correlation parameter


def test_reported_loglik_is_the_maximum():
    x, y, _ = _gp_sample(1)
    fit = fit_kriging(x, y)
    ll_fit = -_nll(x, y, fit.sigma, fit.tau2, fit.gamma2)
    assert fit.loglik == pytest.approx(ll_fit, rel=1e-8)
    # no better point nearby and better than the generating parameters
    assert ll_fit >= -_nll(x, y, 1.0, 4.0, 1.0) - 1e-6
    for ds, dt, dg in [(1.3, 1, 1), (0.7, 1, 1), (1, 1.3, 1), (1, 0.7, 1), (1, 1, 1.2), (1, 1, 0.8)]:
        assert ll_fit >= -_nll(x, y, fit.sigma * ds, fit.tau2 * dt, fit.gamma2 * dg) - 1e-3


def test_pure_noise_recovers_ols_like_beta():
    rng = np.random.default_rng(7)
    x = rng.uniform(5, 44, 50)
    beta = np.array([3e4, 6e4, 100.0, 60.0])
    y = basis(x) @ beta + rng.normal(0, 300.0, 50)
    fit = fit_kriging(x, y)
    pred = predict_mean(fit, np.linspace(5, 44, 20))
    np.testing.assert_allclose(pred, basis(np.linspace(5, 44, 20)) @ beta, rtol=0.01)
    assert 100.0**2 < fit.gamma2 + fit.tau2 < 600.0**2


def test_batch_equals_single():
    rng = np.random.default_rng(3)
    x = rng.uniform(5, 44, (3, 40))
    y = basis(x) @ np.array([1e4, 5e4, 50.0, 30.0]) + rng.normal(0, 100, (3, 40))
    batch = fit_kriging_batch(x, y)
    for k in range(3):
        single = fit_kriging(x[k], y[k])
        np.testing.assert_allclose(batch[k].beta, single.beta, rtol=1e-10)
        np.testing.assert_allclose(batch[k].beta_cov, single.beta_cov, rtol=1e-8)
    assert all(np.all(np.linalg.eigvalsh(f.beta_cov) > 0) for f in batch)


def test_bad_input():
    with pytest.raises(InputError):
        fit_kriging(np.array([1.0, 2.0]), np.array([1.0, 2.0]))
    with pytest.raises(InputError):
        fit_kriging(np.linspace(5, 40, 10), np.full(10, np.nan))
    with pytest.raises(InputError):
        fit_kriging(np.linspace(-1, 40, 10), np.ones(10))
    with pytest.raises(InputError):
        fit_kriging(np.ones(10), np.ones(10))
    with pytest.raises(InputError):
        fit_kriging(np.linspace(5, 40, 10), np.ones(9))


def test_fit_runs_with_one_blas_thread_and_restores_the_callers():
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from gbe_filters.fit import kriging

    def blas_threads():
        return [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]

    before = blas_threads()
    with kriging._one_blas_thread():
        inside = blas_threads()
    assert all(n == 1 for n in inside)
    rng = np.random.default_rng(0)
    x = np.sort(rng.uniform(5.0, 30.0, 50))
    kriging.fit_kriging(x, 3.0 / x + 0.1 * x + rng.normal(0.0, 0.01, 50))
    assert blas_threads() == before
