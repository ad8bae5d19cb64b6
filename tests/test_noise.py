"""Segment noise models (gbe_filters.filters.noise) and their wiring into OnlineModel."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gbe_filters.errors import EstimatorStateError, InputError
from gbe_filters.filters.noise import AdaptiveNoise, FixedNoise, NoiseConfig, SegmentNoise, consistency
from gbe_filters.filters.online import OnlineConfig, OnlineModel
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.segment import Segment

E = 150e3  # a typical unit-distance energy (J)


@pytest.fixture(scope="module")
def model() -> GreyBoxModel:
    return GreyBoxModel.default()


def feed(noise: SegmentNoise, rel: np.ndarray, h: float = 0.0) -> None:
    for z in rel:
        noise.observe(E, h * E * E, E * (1 + z))


def test_fixed_is_the_former_one_percent():
    n = NoiseConfig(model="fixed").build()
    assert isinstance(n, FixedNoise)
    assert n.variance(150e3) == pytest.approx((0.01 * 150e3) ** 2)
    assert n.variance(-1e3) == pytest.approx((0.01 * 20e3) ** 2)  # the floor near zero energies
    feed(n, np.full(50, 0.3))
    assert n.rel == 0.01


def test_consistency_factor():
    assert consistency(None) == 1.0
    assert consistency(4.0) == pytest.approx(0.7666, abs=1e-4)  # E[min(1, 5 / (4 + z^2)) z^2], z ~ N(0, 1)


@pytest.mark.parametrize("sigma", [0.005, 0.03, 0.25])
def test_adaptive_learns_the_scatter(sigma):
    n = AdaptiveNoise(NoiseConfig())
    feed(n, sigma * np.random.default_rng(0).standard_normal(3000))
    assert n.rel == pytest.approx(sigma, rel=0.1)


def test_outliers_do_not_drag_the_estimate():
    rng = np.random.default_rng(1)
    z = 0.02 * rng.standard_normal(3000)
    z[rng.random(3000) < 0.03] = 0.6  # 3 % gross outliers (30 sigma)
    robust, plain = AdaptiveNoise(NoiseConfig()), AdaptiveNoise(NoiseConfig(dof=None))
    feed(robust, z)
    feed(plain, z)
    assert robust.rel < 0.03 < 0.08 < plain.rel


def test_uncertain_predictions_leave_sigma_alone():
    """While the parameters are uncertain (h >> sigma^2) an innovation says little about the noise."""
    n = AdaptiveNoise(NoiseConfig())
    feed(n, np.full(5, 0.2), h=1.0)  # 20 % innovations, prediction variance 100 %
    assert n.rel == pytest.approx(0.05, rel=0.15)


def test_first_segments_weigh_less_while_sigma_is_uncertain():
    n = AdaptiveNoise(NoiseConfig())
    first = n.variance(E) / (n.rel * E) ** 2
    feed(n, 0.05 * np.random.default_rng(2).standard_normal(400))
    later = n.variance(E) / (n.rel * E) ** 2
    assert first == pytest.approx(3.0) and 1.0 < later < 1.01


def test_state_roundtrip_continues_identically():
    a = AdaptiveNoise(NoiseConfig(memory_segments=50))
    feed(a, 0.02 * np.random.default_rng(3).standard_normal(100))
    b = SegmentNoise.from_state_dict(json.loads(json.dumps(a.state_dict())))
    z = 0.02 * np.random.default_rng(4).standard_normal(100)
    feed(a, z)
    feed(b, z)
    assert a.rel == b.rel and a.variance(E) == b.variance(E)
    for bad in ({}, {**a.state_dict(), "sig2": -1.0}, {**a.state_dict(), "config": {"model": "magic"}}):
        with pytest.raises(EstimatorStateError):
            SegmentNoise.from_state_dict(bad)


def test_config_is_validated():
    for bad in ({"model": "magic"}, {"initial_rel": 0.0}, {"memory_segments": 0.5}, {"min_rel": 0.1}):
        with pytest.raises(InputError):
            NoiseConfig(**bad)
    with pytest.raises(InputError):
        OnlineConfig(noise_model="magic")


def test_auto_picks_the_kinds_noise_model(model):
    assert OnlineModel(model).noise.config.model == "adaptive"
    for kind in ("rls", "kf", "kf-rw", "none"):
        assert OnlineModel(model, estimator=kind).noise.config.model == "fixed"  # the paper's stay unchanged
    assert OnlineModel(model, estimator="rls", noise_model="adaptive").noise.config.model == "adaptive"
    assert OnlineModel(model, noise_model="fixed").noise_var(150e3) == pytest.approx(1500.0**2)


def test_online_model_learns_the_noise_of_its_segments(model):
    om = OnlineModel(model)
    rng = np.random.default_rng(5)
    for v in rng.uniform(6, 40, 400):
        e = float(model.energy(v, 15.0, 1100.0, 0.0, 0.0)) * (1 + 0.02 * rng.standard_normal())
        om.update(Segment(500.0, 500.0 / v, v, e, 15.0, 1100.0, 0.0, 0.0))
    assert om.stats()["noise"]["rel"] == pytest.approx(0.02, rel=0.2)


def trip(model: GreyBoxModel, seed: int, bias: float, scatter: float, n: int = 40) -> list[Segment]:
    rng = np.random.default_rng(seed)
    t = rng.uniform(-5, 30)
    out = []
    for v, g in zip(rng.uniform(8, 30, n), rng.uniform(-2, 2, n)):
        e = float(model.energy(v, t, 1100.0, g, 0.0)) * (1 + bias) * (1 + scatter * rng.standard_normal())
        out.append(Segment(500.0, 500.0 / v, v, e, t, 1100.0, g, 0.0))
    return out


def wape(om: OnlineModel, segs: list[Segment]) -> float:
    a = b = 0.0
    for s in segs:
        up = om.step(s)
        a += abs(up.predicted_j - up.measured_j)
        b += abs(up.measured_j)
    return a / b


@pytest.mark.parametrize("bias", [-0.15, 0.1])
def test_a_noisy_first_trip_is_not_worse_than_the_frozen_prior(model, bias):
    """25 % scatter per segment (real drives) around a vehicle off the prior: the first trip gains, on average
    over 20 trips, where the old fixed 1 % noise loses against the frozen prior."""
    frozen, adaptive, fixed = [], [], []
    for seed in range(20):
        segs = trip(model, seed, bias, 0.25)
        frozen.append(wape(OnlineModel(model, estimator="none"), segs))
        adaptive.append(wape(OnlineModel(model), segs))
        fixed.append(wape(OnlineModel(model, noise_model="fixed"), segs))
    assert np.mean(adaptive) < np.mean(frozen) < np.mean(fixed)


def test_a_first_trip_on_the_prior_costs_little(model):
    """With the prior exact no estimator can gain; learning the 25 % scatter keeps the loss small."""
    d = [
        wape(OnlineModel(model), s) - wape(OnlineModel(model, estimator="none"), s)
        for s in (trip(model, seed, 0.0, 0.25) for seed in range(20))
    ]
    fixed = [
        wape(OnlineModel(model, noise_model="fixed"), s) - wape(OnlineModel(model, estimator="none"), s)
        for s in (trip(model, seed, 0.0, 0.25) for seed in range(20))
    ]
    assert np.mean(d) < 0.015 and np.mean(d) < np.mean(fixed) / 3
    assert all(math.isfinite(x) for x in d)


def test_segment_correlation_recovers_an_ma1_noise_and_the_sum_factor_its_variance():
    """Segment errors e_i = u_i + a u_(i-1) (white u): rho_1 = a / (1 + a^2), rho_k>1 = 0; a trip's sum of n of
    them has variance n (1 + 2 rho_1 (1 - 1/n)) times one's."""
    from gbe_filters.filters.noise import correlated_sum_factor, segment_correlation

    rng = np.random.default_rng(7)
    a, n_trips, n = 0.8, 400, 30
    u = rng.standard_normal((n_trips, n + 1))
    e = u[:, 1:] + a * u[:, :-1]
    sums = [float(np.sum(e[:, k:] * e[:, : n - k])) for k in range(4)]
    pairs = [n_trips * (n - k) for k in range(4)]
    rho = segment_correlation(sums, pairs)
    assert rho[0] == pytest.approx(a / (1 + a * a), abs=0.02)
    assert rho[1] == pytest.approx(0.0, abs=0.03) and rho[2] == pytest.approx(
        0.0, abs=0.03
    )  # 3 sd of 11,600 pairs
    var_sum = float(np.var(e.sum(axis=1)) / np.var(e))
    assert var_sum == pytest.approx(n * correlated_sum_factor(rho, n), rel=0.1)
    assert var_sum > 1.8 * n  # independent segments would claim n: the correlation nearly doubles it
    assert correlated_sum_factor([0.5, 0.2, 0.1], 1) == 1.0  # one segment: no pair
    assert correlated_sum_factor([0.5, 0.2, 0.1], 2) == pytest.approx(1.5)
    assert correlated_sum_factor([], 50) == 1.0


def test_segment_correlation_only_grows_the_variance_and_needs_pairs():
    from gbe_filters.filters.noise import segment_correlation

    assert segment_correlation([0.0] * 4, [0] * 4) == [0.0, 0.0, 0.0]  # nothing learnt
    assert segment_correlation([10.0, -6.0, 12.0, 3.0], [10, 9, 8, 0]) == [
        0.0,
        0.99,
        0.0,
    ]  # clipped, no lag-3 pair
    assert segment_correlation([10.0, 4.5, 1.0, 0.5], [10, 9, 8, 7]) == pytest.approx([0.5, 0.125, 1 / 14])
