"""Segments against hand-integrated sequences, kinetic-energy correction, streaming == one-shot."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig, kinetic_correction, segment_telemetry
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import InputError


def tel(t, v, p, temp=20.0, mass=1100.0, grade=0.0, wind=0.0) -> Telemetry:
    t = np.asarray(t, float)

    def f(x):
        return np.broadcast_to(np.asarray(x, float), t.shape).copy()

    return Telemetry(t, f(v), f(p), f(temp), f(grade), f(mass), f(wind), np.full(t.shape, np.nan))


def test_constant_cruise_gives_exact_unit_segments():
    t = np.arange(0.0, 200.0 + 1e-9, 0.5)
    segs, s = segment_telemetry(tel(t, 10.0, 12e3))
    assert len(segs) == 4
    for k, g in enumerate(segs):
        assert g.distance_m == pytest.approx(500.0, abs=1e-9)
        assert g.duration_s == pytest.approx(50.0, rel=1e-12)
        assert g.speed_ms == pytest.approx(10.0, rel=1e-12)
        assert g.energy_j == pytest.approx(600e3, rel=1e-12)
        assert g.t_start == pytest.approx(50.0 * k, abs=1e-9)
        assert g.steady and g.regen_j == 0.0
    assert s.totals["distance_m"] == pytest.approx(2000.0) and s.totals["energy_out_j"] == pytest.approx(
        2.4e6
    )


def test_boundary_inside_an_interval_is_split_exactly():
    # two samples 100 s apart, speed 0 -> 10 m/s linearly: d(t) = t^2 / 20, 500 m at t = 100 s
    # with 250 m segments: boundary at t = sqrt(5000) = 70.71 s; power linear 0 -> 20 kW: E(t) = 100 t^2
    segs, s = segment_telemetry(
        tel([0.0, 100.0], [0.0, 10.0], [0.0, 20e3]),
        SegmenterConfig(
            segment_m=250.0, ke_correction=False, max_speed_range=1e9, min_speed_ms=0.0, max_gap_s=1e3
        ),
    )
    tb = np.sqrt(5000.0)
    assert len(segs) == 2
    assert segs[0].duration_s == pytest.approx(tb, rel=1e-12)
    assert segs[0].energy_j == pytest.approx(100.0 * tb**2, rel=1e-12)
    assert segs[1].t_start == pytest.approx(tb, rel=1e-12)
    assert segs[0].energy_j + segs[1].energy_j == pytest.approx(s.totals["energy_out_j"], rel=1e-14)


def test_kinetic_energy_correction_against_hand_integration():
    # accelerate 10 -> 20 m/s at 0.5 m/s^2 over 20 s (300 m), then cruise; battery power = 5 kW + m a v
    m, a = 1100.0, 0.5
    t = np.arange(0.0, 60.0 + 1e-9, 0.01)
    v = np.where(t < 20.0, 10.0 + a * t, 20.0)
    p = 5e3 + m * np.where(t < 20.0, a, 0.0) * v
    cfg = SegmenterConfig(segment_m=500.0, max_speed_range=1e9)
    segs, _ = segment_telemetry(tel(t, v, p, mass=m), cfg)
    g = segs[0]  # 0..500 m: 300 m accelerating (20 s) + 200 m at 20 m/s (10 s)
    assert g.duration_s == pytest.approx(30.0, abs=1e-3)
    e_batt = 5e3 * 30.0 + 0.5 * m * (20.0**2 - 10.0**2)
    # steady part only (sampling the step of m a v at t = 20 s costs ~55 J)
    assert g.energy_j == pytest.approx(e_batt - 0.5 * m * (20.0**2 - 10.0**2), abs=100.0)
    assert g.energy_j == pytest.approx(5e3 * 30.0, abs=100.0)
    raw, _ = segment_telemetry(
        tel(t, v, p, mass=m), SegmenterConfig(segment_m=500.0, max_speed_range=1e9, ke_correction=False)
    )
    assert raw[0].energy_j == pytest.approx(e_batt, abs=100.0)


def test_kinetic_correction_efficiencies():
    assert kinetic_correction(1000.0, 10.0, 20.0) == pytest.approx(150e3)
    assert kinetic_correction(1000.0, 10.0, 20.0, eta_drive=0.5) == pytest.approx(300e3)
    assert kinetic_correction(1000.0, 20.0, 10.0, eta_regen=0.5) == pytest.approx(-75e3)


def test_regeneration_is_net_and_reported():
    t = np.arange(0.0, 110.0, 0.1)
    p = np.where(t < 50.0, 20e3, -10e3)
    segs, s = segment_telemetry(tel(t, 10.0, p), SegmenterConfig(segment_m=1000.0))
    assert segs[0].energy_j == pytest.approx(50.0 * 20e3 - 50.0 * 10e3, abs=1.6e3)  # one 0.1 s step blurred
    assert segs[0].regen_j == pytest.approx(50.0 * 10e3, abs=1e3)
    assert s.totals["regen_j"] == pytest.approx(60.0 * 10e3, rel=1e-3)


def _stop_and_go():
    t = np.arange(0.0, 400.0, 0.1)
    v = np.where((t // 50) % 2 == 0, 15.0, 15.0 * np.abs(np.sin(t / 3.0)))
    return tel(t, v, 10e3)


def test_unsteady_segments_are_flagged_or_dropped_and_counted():
    flagged, s1 = segment_telemetry(_stop_and_go())
    dropped, s2 = segment_telemetry(_stop_and_go(), SegmenterConfig(unsteady="drop"))
    n_bad = sum(not g.steady for g in flagged)
    assert n_bad > 0 and s1.counts.rejected["unsteady"] == n_bad
    assert len(dropped) == len(flagged) - n_bad and all(g.steady for g in dropped)
    assert s2.counts.segments == len(flagged)
    assert s1.totals == s2.totals


def test_gap_breaks_the_segment_and_is_not_integrated():
    t = np.concatenate([np.arange(0.0, 30.0, 0.1), np.arange(100.0, 200.0, 0.1)])
    segs, s = segment_telemetry(tel(t, 10.0, 1e4))
    assert s.counts.gaps == 1 and s.counts.broken == 1
    assert s.totals["duration_s"] == pytest.approx(29.9 + 99.9, abs=1e-6)
    assert segs[0].t_start == pytest.approx(100.0)


def test_streaming_equals_one_shot_bit_for_bit_and_state_round_trips():
    rng = np.random.default_rng(5)
    n = 40000
    t = np.cumsum(rng.uniform(0.005, 0.02, n))
    v = np.abs(18 + np.cumsum(rng.normal(0, 0.05, n)))
    whole = tel(t, v, rng.normal(2e4, 5e3, n), temp=rng.normal(10, 1, n), grade=rng.normal(0, 0.5, n))
    ref, s_ref = segment_telemetry(whole)
    seg = Segmenter()
    got, i = [], 0
    while i < n:
        k = int(rng.integers(1, 2500))
        got += seg.push(whole.slice(i, i + k))
        i += k
        if rng.random() < 0.3:  # checkpoint through JSON and continue in a new object
            state = json.loads(json.dumps(seg.state_dict()))
            seg = Segmenter()
            seg.load_state_dict(state)
    assert len(ref) > 10 and got == ref
    assert seg.totals == s_ref.totals and seg.counts == s_ref.counts


def test_bad_config_is_an_input_error():
    for kw in ({"segment_m": 0.0}, {"unsteady": "maybe"}, {"eta_drive": 1.5}, {"max_gap_s": -1.0}):
        with pytest.raises(InputError):
            SegmenterConfig(**kw)


def test_non_finite_samples_are_dropped_and_counted_not_integrated():
    t = np.arange(0.0, 200.0 + 1e-9, 0.5)
    p = np.full(t.shape, 12e3)
    p[[10, 11, 200]] = [np.inf, np.nan, -np.inf]  # e.g. V*I of huge float signals overflowing
    segs, s = segment_telemetry(tel(t, 10.0, p))
    assert s.counts.samples_nonfinite == 3
    assert np.isfinite(s.totals["energy_out_j"]) and np.isfinite(s.totals["distance_m"])
    assert all(np.isfinite(g.energy_j) for g in segs)
    assert s.totals["distance_m"] == pytest.approx(2000.0)
    restored = Segmenter()
    restored.load_state_dict(json.loads(json.dumps(s.state_dict())))
    assert restored.counts.samples_nonfinite == 3
