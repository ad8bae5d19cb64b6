"""Road grade from a longitudinal accelerometer (drivers.accel_grade) and its place in CSV profiles."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gbe_filters.drivers.accel_grade import STANDARD_GRAVITY, AccelerationGrade, AccelGradeConfig
from gbe_filters.drivers.csv_profile import parse_csv_profile
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import InputError, ProfileError


def hill_drive(n: int = 3000, dt: float = 0.1, seed: int = 0, noise: float = 0.3):
    """A drive over a smooth hill with noisy accelerometer samples; returns telemetry, accelerometer, true grade."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    v = 15.0 + 5.0 * np.sin(t / 20.0)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    grade = np.degrees(np.arctan(0.06 * np.sin(s / 400.0)))  # +-3.4 deg
    a = (
        np.gradient(v, t) + STANDARD_GRAVITY * np.sin(np.radians(grade)) + rng.normal(0.0, noise, n)
    )  # vibration
    tel = Telemetry(
        t, v, np.zeros(n), np.full(n, 15.0), np.zeros(n), np.full(n, 1500.0), np.zeros(n), np.full(n, np.nan)
    )
    return tel, a, grade


def test_grade_follows_the_climb_with_a_lag_of_half_the_window():
    tel, a, grade = hill_drive(noise=0.0)
    out = AccelerationGrade(AccelGradeConfig(window_s=2.0)).push(tel, a)
    late = tel.t >= 2.0
    shifted = np.interp(tel.t - 1.0, tel.t, grade)  # a trailing 2 s window is centred 1 s back
    assert np.abs(out.grade_deg[late] - shifted[late]).max() < 0.02
    assert np.all(out.grade_deg[tel.t < 0.5] == 0.0)  # less than min_span_s of stretch: the default grade
    noisy, a_noisy, _ = hill_drive(noise=0.3)  # 0.3 m/s^2 vibration per sample: averaged over the window
    err = AccelerationGrade().push(noisy, a_noisy).grade_deg[late] - shifted[late]
    assert abs(err.mean()) < 0.1 and err.std() < 0.5  # sd of the mean ~0.03 deg: ~150 independent windows


def test_chunking_does_not_change_a_bit_and_state_resumes_exactly():
    tel, a, _ = hill_drive(seed=1)
    whole = AccelerationGrade().push(tel, a).grade_deg
    stage = AccelerationGrade()
    parts = []
    for lo, hi in ((0, 7), (7, 8), (8, 1000), (1000, 3000)):
        if lo == 1000:  # round-trip the state through JSON in the middle
            state = json.loads(json.dumps(stage.state_dict()))
            stage = AccelerationGrade()
            stage.load_state_dict(state)
        parts.append(stage.push(tel.slice(lo, hi), a[lo:hi]).grade_deg)
    np.testing.assert_array_equal(np.concatenate(parts), whole)


def test_gaps_start_a_new_stretch_and_bad_accelerations_keep_the_default():
    tel, a, grade = hill_drive(n=1200, seed=2, noise=0.0)
    tel.t[600:] += 30.0  # a logging pause
    a = a.copy()
    a[300] = np.nan  # one unreadable sample
    cfg = AccelGradeConfig(window_s=2.0, max_gap_s=1.0)
    stage = AccelerationGrade(cfg)
    out = stage.push(tel, a)
    blind = ((tel.t >= tel.t[300]) & (tel.t <= tel.t[300] + 2.0 + 1e-9)) | (tel.t < 0.5)
    blind |= (tel.t >= tel.t[600]) & (tel.t < tel.t[600] + 0.5)  # the new stretch's first half second
    assert np.all(out.grade_deg[blind] == 0.0)
    assert stage.counts["rows_default_grade"] == np.count_nonzero(blind) and stage.counts["rows"] == len(tel)
    ok = ~blind & (tel.t >= 2.0) & ~((tel.t >= tel.t[600]) & (tel.t < tel.t[600] + 2.0))
    shifted = np.interp(tel.t - 1.0, tel.t, grade)
    assert np.abs(out.grade_deg[ok] - shifted[ok]).max() < 0.02


def test_grades_are_clipped_and_settings_checked():
    tel, a, _ = hill_drive(n=100)
    out = AccelerationGrade(AccelGradeConfig(max_grade_deg=10.0)).push(
        tel, np.full(100, 50.0)
    )  # a knocked sensor
    assert np.nanmax(out.grade_deg) == pytest.approx(10.0)
    for bad in ({"window_s": 0.0}, {"min_span_s": 5.0}, {"max_grade_deg": 60.0}, {"max_gap_s": math.inf}):
        with pytest.raises(InputError):
            AccelGradeConfig(**bad)
    with pytest.raises(InputError, match="acceleration has 3 samples"):
        AccelerationGrade().push(tel, np.zeros(3))


PROFILE = """
name = "p"
[columns]
time = {{ column = "t", unit = "s" }}
speed = {{ column = "v", unit = "m/s" }}
power = {{ column = "p", unit = "W", discharge = "positive" }}
temperature = {{ column = "T", unit = "degC" }}
{extra}
[grade]
{grade}
"""


def test_profile_grade_source_rules():
    acc = 'acceleration = { column = "ax", unit = "g", positive = "forward" }'
    elev = 'elevation = { column = "z", unit = "m" }'
    p = parse_csv_profile(PROFILE.format(extra=acc, grade="window_s = 3.0"))
    assert p.grade_source == "acceleration" and p.accel_grade.window_s == 3.0
    assert p.columns["acceleration"][0].conv.factor == pytest.approx(STANDARD_GRAVITY)
    both = parse_csv_profile(PROFILE.format(extra=acc + "\n" + elev, grade='source = "elevation"'))
    assert both.grade_source == "elevation"
    with pytest.raises(ProfileError, match="say which gives the grade"):
        parse_csv_profile(PROFILE.format(extra=acc + "\n" + elev, grade=""))
    with pytest.raises(ProfileError, match="no acceleration column"):
        parse_csv_profile(PROFILE.format(extra=elev, grade='source = "acceleration"'))
    with pytest.raises(ProfileError, match="grade.source must be one of"):
        parse_csv_profile(PROFILE.format(extra=acc, grade='source = "gps"'))
    with pytest.raises(ProfileError, match="not both"):
        parse_csv_profile(PROFILE.format(extra=acc + '\ngrade = { column = "g", unit = "deg" }', grade=""))
    with pytest.raises(ProfileError, match="window_s must be a finite number > 0"):
        parse_csv_profile(PROFILE.format(extra=acc, grade="window_s = -1"))
