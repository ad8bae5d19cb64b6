"""The sampling variance of a segment's measured energy (segmenter S1-S3) and where the online model uses it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig, sampling_c, segment_telemetry
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.filters.online import OnlineModel
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.segment import Segment

Z90 = 1.6448536269514722


def tel(t: np.ndarray, p: np.ndarray, v: float = 10.0) -> Telemetry:
    n = len(t)
    return Telemetry(
        np.asarray(t, float),
        np.full(n, v),
        np.asarray(p, float),
        np.full(n, 20.0),
        np.zeros(n),
        np.full(n, 1500.0),
        np.zeros(n),
        np.full(n, np.nan),
    )


CFG = SegmenterConfig(regressor="mean-speed", max_gap_s=30.0)


def brownian_power(
    seconds: float, fine_s: float, step_std_w: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """A power that wanders as a random walk (std ``step_std_w`` over 5 s) about 10 kW, on a fine grid."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds + 1e-9, fine_s)
    d = step_std_w / math.sqrt(5.0)  # std per sqrt(s)
    p = 10e3 + np.concatenate([[0.0], np.cumsum(rng.normal(0.0, d * math.sqrt(fine_s), len(t) - 1))])
    return t, p


def test_c_of_beta_is_the_trapezoid_error_of_white_random_walk_and_smooth_power():
    assert sampling_c(0.0) == pytest.approx(0.5)
    assert sampling_c(1.0) == pytest.approx(1.0 / 6.0)
    assert sampling_c(2.0) == 0.0
    assert sampling_c(-1.0) == 0.5 and sampling_c(5.0) == 0.0  # clipped to [0, 2]


def test_a_sparsely_sampled_random_walk_power_is_covered_by_its_sampling_variance():
    """True energy: the fine trapezoid; measured: the 5 s samples' trapezoid; the 90 % interval about covers.

    A random walk is the case where (S2) is exact (beta = 1, independent Brownian bridges).  The segment's
    own ten intervals estimate both gamma and beta, so the variance is itself noisy (a few segments read
    beta >= 2 and get none): its mean matches the squared errors, its interval covers a little under 90 %.
    """
    t, p = brownian_power(20_000.0, 0.05, 3e3, seed=3)
    every = 100  # one row per 5 s
    segs, _ = segment_telemetry(tel(t[::every], p[::every]), CFG)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t))])
    errs, var = [], []
    for s in segs:
        a, b = s.t_start, s.t_start + s.duration_s
        true = np.interp(b, t, cum) - np.interp(a, t, cum)
        errs.append(s.energy_j - true)
        var.append(s.sampling_var_j2)
    e, v = np.array(errs), np.array(var)
    assert len(e) >= 350 and float(np.mean(v > 0)) > 0.99
    assert abs(float(np.mean(e))) < 3.0 * float(np.std(e)) / math.sqrt(len(e))  # unbiased
    assert 0.75 < float(np.mean(e * e) / np.mean(v)) < 1.33
    assert 0.82 <= float(np.mean(np.abs(e) <= Z90 * np.sqrt(v))) <= 0.95


def test_denser_samples_of_the_same_power_give_a_smaller_variance():
    t, p = brownian_power(5_000.0, 0.1, 3e3, seed=4)
    v = {}
    for every in (1, 10, 50):  # 0.1 s, 1 s, 5 s rows
        segs, _ = segment_telemetry(tel(t[::every], p[::every]), CFG)
        v[every] = float(np.mean([s.sampling_var_j2 for s in segs]))
    assert v[1] < 1e-3 * v[50] and v[10] < 0.2 * v[50]  # a random walk: ~ h^2 per segment


def test_a_linear_power_ramp_has_no_sampling_error_and_a_constant_power_none():
    t = np.arange(0.0, 200.0 + 1e-9, 5.0)
    (ramp,), _ = segment_telemetry(tel(t[:11], 5e3 + 100.0 * t[:11]), CFG)  # 50 s: one segment
    assert ramp.sampling_var_j2 == pytest.approx(0.0, abs=1e-6 * ramp.energy_j**2 * 1e-12)
    segs, _ = segment_telemetry(tel(t, np.full(len(t), 8e3)), CFG)
    assert all(s.sampling_var_j2 == 0.0 for s in segs)


def test_a_segment_of_two_samples_across_a_power_step_is_uncertain():
    """One interval of 10 s from 0 to 30 kW: nothing says where the step happened -- c(0) h^2 dP^2 / 2."""
    cfg = SegmenterConfig(regressor="mean-speed", max_gap_s=30.0, segment_m=100.0)
    (s,), _ = segment_telemetry(tel([0.0, 10.0], [0.0, 30e3]), cfg)
    assert s.sampling_var_j2 == pytest.approx(0.5 * 0.5 * 10.0**2 * 30e3**2, rel=1e-12)


def test_the_sampling_variance_is_chunk_invariant_and_survives_a_checkpoint():
    t, p = brownian_power(3_000.0, 0.05, 3e3, seed=5)
    x = tel(t[::100], p[::100])
    ref, _ = segment_telemetry(x, CFG)
    rng = np.random.default_rng(0)
    cuts = np.sort(rng.choice(np.arange(1, len(x.t)), 12, replace=False))
    sg, got = Segmenter(CFG), []
    for k, (a, b) in enumerate(zip([0, *cuts], [*cuts, len(x.t)])):
        part = Telemetry(
            *(
                getattr(x, f)[a:b]
                for f in (
                    "t",
                    "speed_ms",
                    "power_w",
                    "temperature_c",
                    "grade_deg",
                    "mass_kg",
                    "wind_ms",
                    "hvac_w",
                )
            )
        )
        got += sg.push(part)
        if k == 5:  # resume from a checkpoint halfway
            state = sg.state_dict()
            sg = Segmenter(CFG)
            sg.load_state_dict(state)
    assert [s.sampling_var_j2 for s in got] == [s.sampling_var_j2 for s in ref]
    assert [s.energy_j for s in got] == [s.energy_j for s in ref]


def test_the_sampling_variance_widens_the_prediction_not_the_update():
    """predictive_var_j2 = parameter + learnt noise + sampling; the update (theta, noise) is the same."""
    model = GreyBoxModel.default()
    base = Segment(500.0, 50.0, 10.0, 400e3, 20.0, 1500.0, 0.0, 0.0)
    a, b = OnlineModel(model), OnlineModel(model)
    for k in range(30):
        s0 = Segment(**{**base.to_dict(), "energy_j": 400e3 * (1.0 + 0.05 * math.sin(k))})
        s1 = Segment(**{**s0.to_dict(), "sampling_var_j2": 1e9})
        u0, u1 = a.update(s0), b.update(s1)
        assert u1.sampling_var_j2 == 1e9 and u0.sampling_var_j2 == 0.0
        assert u1.predictive_var_j2 == pytest.approx(u0.predictive_var_j2 + 1e9, rel=1e-12)
        assert u0.predicted_j == u1.predicted_j
    assert np.array_equal(a.theta(), b.theta()) and a.noise.rel == b.noise.rel
    terms0, terms1 = (
        a.segment_terms(base),
        b.segment_terms(Segment(**{**base.to_dict(), "sampling_var_j2": 4e8})),
    )
    assert terms0 is not None and terms1 is not None
    assert terms1[3] == pytest.approx(terms0[3] + 4e8, rel=1e-12)
