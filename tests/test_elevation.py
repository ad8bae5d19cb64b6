"""Grade from elevation: accuracy on a known road, de-spiking, gaps, chunk invariance, bounded memory."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gbe_filters.drivers.elevation import POINTS_PER_WINDOW, ElevationGrade, GradeConfig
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
    zz[3000:3020] += 30.0  # a spike and its return
    zz[4500:] -= 25.0  # a lasting offset
    got, g = run(tel, zz)
    assert g.counts["steps_removed"] == 3
    assert np.abs(got.grade_deg - clean.grade_deg).max() < 0.05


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
