"""Grade from elevation: accuracy on a known road, de-spiking, gaps, chunk invariance, bounded memory."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gbe_filters.drivers.elevation import POINTS_PER_WINDOW, SPIKE_MAX_M, ElevationGrade, GradeConfig
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import InputError

HILL_M, HILL_L = 20.0, 400.0  # z = 500 + 20 sin(s / 400): grades up to 5 %


def road(n: int = 6000, dt: float = 0.1, seed: int = 0, stop: tuple[int, int] = (1000, 1300)):
    """10 Hz drive over sinusoidal hills with a standstill; returns telemetry, elevation, distance."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    v = np.clip(12 + 6 * np.sin(t / 40) + rng.normal(0, 0.3, n), 0, None)
    v[stop[0] : stop[1]] = 0.0
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    z = 500 + HILL_M * np.sin(s / HILL_L)
    one = np.ones(n)
    return Telemetry(t, v, one, one, np.zeros(n), one, np.zeros(n), np.zeros(n)), z, s


def true_grade(s: np.ndarray) -> np.ndarray:
    return np.rad2deg(np.arctan(HILL_M / HILL_L * np.cos(s / HILL_L)))


def run(tel: Telemetry, z: np.ndarray, chunks: list[int] | None = None, resume: bool = False, **cfg):
    """Feed in the given chunk sizes (one chunk if None), optionally through a JSON checkpoint each time."""
    config = GradeConfig(**cfg)
    g = ElevationGrade(config)
    out, i = [], 0
    for c in chunks or [len(tel)]:
        out.append(g.push(tel.slice(i, i + c), z[i : i + c]))
        i += c
        if resume:
            state = json.loads(json.dumps(g.state_dict()))
            g = ElevationGrade(config)
            g.load_state_dict(state)
    out.append(g.flush())
    return Telemetry.concat(out), g


def test_centred_grade_follows_the_road_and_trailing_lags_it():
    tel, z, s = road()
    inner = (s > 200) & (s < s[-1] - 200)
    c, g = run(tel, z, window_m=200.0)
    tr, _ = run(tel, z, window_m=200.0, mode="trailing")
    err_c = np.abs(c.grade_deg - true_grade(s))[inner]
    err_t = np.abs(tr.grade_deg - true_grade(s))[inner]
    assert len(c) == len(tel) and g.counts["rows_default_grade"] == 0
    assert err_c.max() < 0.1  # boxcar of 200 m over 2.5 km hills: 0.2 % flattening
    assert err_t.mean() > 5 * err_c.mean()
    shifted = true_grade(np.maximum(s - 100.0, 0.0))[inner]  # trailing = centred at s - w/2
    assert np.abs(tr.grade_deg[inner] - shifted).max() < 0.1


def test_jumps_are_removed_and_counted():
    tel, z, s = road(seed=1)
    clean, _ = run(tel, z)
    zz = z.copy()
    zz[3000:3020] += 30.0  # a spike (35 m of road) and its return: replaced
    zz[4500:] -= 25.0  # a lasting offset: not climbed
    got, g = run(tel, zz)
    assert g.counts["spikes_replaced"] == 20 + int(np.count_nonzero(s[4500:] - s[4500] <= SPIKE_MAX_M))
    assert g.counts["steps_removed"] == 1
    assert np.abs(got.grade_deg - clean.grade_deg).max() < 0.02


def test_a_spike_between_sparse_samples_keeps_the_climb_on_both_sides():
    """LeafSpy: one row per 5 s (~70 m at speed); a spiked row must not take the climb beside it with it."""
    tel, z, s = road(n=600, dt=5.0, seed=4, stop=(10, 12))
    zs = np.round(z)  # whole metres
    cfg = {"window_m": 300.0, "max_step_m": 5.0, "max_step_grade": 0.15, "min_span_m": 50.0,
           "max_lookahead_s": 120.0, "max_gap_s": 30.0}  # fmt: skip
    clean, _ = run(tel, zs, **cfg)
    spiked = zs.copy()
    spiked[200] += 40.0
    got, g = run(tel, spiked, **cfg)
    assert g.counts["spikes_replaced"] == 1 and g.counts["steps_removed"] == 0
    # the grade the segmenter integrates: the same climb as without the spike, row by row
    ds = np.diff(s)
    dz = lambda t: np.sin(np.radians(0.5 * (t.grade_deg[1:] + t.grade_deg[:-1]))) * ds  # noqa: E731
    assert abs(dz(got).sum() - dz(clean).sum()) < 0.1  # metres over the drive (removing both steps: 1 m)
    assert np.abs(np.cumsum(dz(got)) - np.cumsum(dz(clean))).max() < 0.5


def test_gap_starts_a_new_stretch_and_missing_elevation_keeps_the_default():
    tel, z, s = road(seed=2)
    tel.t[3000:] += 60.0  # a gap: no window across it
    tel.grade_deg[:] = 1.25  # the profile default
    zz = z.copy()
    zz[:200] = np.nan  # no fix at first
    got, g = run(tel, zz, max_gap_s=5.0)
    first_fix = 200
    assert np.all(got.grade_deg[: first_fix - 60] == 1.25)  # nothing ahead within reach yet
    assert 0 < g.counts["rows_default_grade"] < first_fix
    after = run(tel.slice(3000, len(tel)), zz[3000:])[0]
    assert np.array_equal(got.grade_deg[3000:], after.grade_deg)  # the second stretch is independent


@pytest.mark.parametrize("mode", ["centred", "trailing"])
def test_any_chunking_and_checkpoint_resume_are_bit_identical(mode):
    tel, z, s = road(seed=3, n=4000)
    z = z.copy()
    z[500:540] = np.nan
    z[2500:2510] += 12.0
    tel.t[2000:] += 7.0  # a gap
    ref, g0 = run(tel, z, mode=mode)
    rng = np.random.default_rng(42)
    for _ in range(4):
        chunks = list(rng.integers(1, 400, 60))
        chunks.append(len(tel) - sum(chunks)) if sum(chunks) < len(tel) else None
        got, g = run(tel, z, chunks, resume=True, mode=mode)
        assert np.array_equal(got.grade_deg, ref.grade_deg) and np.array_equal(got.t, ref.t)
        assert g.counts == g0.counts


def test_memory_is_bounded_by_the_lookahead_not_the_input():
    n = 36_000  # an hour at 10 Hz, half of it standing
    tel, z, s = road(n=n, stop=(5000, 23000))
    cfg = GradeConfig(window_m=200.0, max_lookahead_s=30.0)
    g = ElevationGrade(cfg)
    most_pending = most_points = 0
    for i in range(0, n, 50):
        g.push(tel.slice(i, i + 50), z[i : i + 50])
        most_pending = max(most_pending, g.pending)
        most_points = max(most_points, len(g.state_dict()["points"][0]))
    assert most_pending <= 30.0 / 0.1 + 50
    assert most_points <= 2 * POINTS_PER_WINDOW + 5


def test_invalid_settings_and_inputs():
    for bad in (
        {"mode": "future"},
        {"window_m": 0.0},
        {"max_step_m": -1.0},
        {"window_m": 10.0, "min_span_m": 20.0},
        {"max_lookahead_s": float("inf")},
    ):
        with pytest.raises(InputError):
            GradeConfig(**bad)
    tel, z, _ = road(n=10)
    with pytest.raises(InputError, match="elevation has 3 samples"):
        ElevationGrade().push(tel, z[:3])
    assert len(ElevationGrade().push(Telemetry.empty(), np.zeros(0))) == 0
