"""Speed against power and elevation (issue 24): stuck, negative and impossible speeds flagged and fixed."""

from __future__ import annotations

import numpy as np
import pytest
from csv_fixtures import drive, leaf_header, leaf_row, write

from gbe_filters.drivers.csv_log import read_csv_log
from gbe_filters.drivers.plausibility import STUCK_S, SpeedChecks
from gbe_filters.drivers.telemetry import Telemetry


def tel_of(t, v, p, hvac=None):
    n = len(t)
    nan = np.full(n, np.nan)
    return Telemetry(
        np.asarray(t, float), np.asarray(v, float), np.asarray(p, float), np.full(n, 20.0), np.zeros(n),
        np.full(n, 1500.0), np.zeros(n), nan if hvac is None else np.asarray(hvac, float),
    )  # fmt: skip


def test_a_speed_stuck_on_a_standing_car_is_set_to_zero_after_the_hold():
    t = np.arange(0.0, 300.0, 5.0)
    v = np.full(len(t), 8.0)  # 28.8 km/h, never changing
    p = np.full(len(t), 400.0)  # the devices only: the car stands
    z = np.full(len(t), 120.0)
    out, drops = SpeedChecks().apply(
        tel_of(t, v, p, hvac=np.full(len(t), 350.0)), v, z, np.arange(len(t)) + 2
    )
    assert not any(m.any() for m in drops.values()) and len(out) == len(t)
    assert np.all(out.speed_ms[t > STUCK_S] == 0.0) and np.all(out.speed_ms[t <= STUCK_S] == 8.0)
    # cruising at one speed draws power: believed; so is a constant speed down a hill (the elevation moves)
    for p2, z2 in ((np.full(len(t), 9000.0), z), (p, 120.0 - 0.05 * 8.0 * t)):
        out, _ = SpeedChecks().apply(tel_of(t, v, p2), v, z2, np.arange(len(t)))
        assert np.all(out.speed_ms == 8.0)


def test_a_negative_speed_and_an_impossible_standstill_are_dropped():
    t = np.arange(0.0, 50.0, 5.0)
    v = np.array([5.0, -1.0, 6.0, 0.0, 0.0, 7.0, 0.0, 8.0, 8.0, 8.0])
    p = np.array([5e3, 30e3, 5e3, -11e3, -20e3, 5e3, -50e3, 5e3, 5e3, 5e3])
    z = np.array([100.0, 100, 99, 95, 95, 94, 94, 93, 92, 91])  # row 3 descends 4 m while "standing"
    c = SpeedChecks()
    out, drops = c.apply(tel_of(t, v, p), v, z, np.arange(10) + 2)
    assert np.flatnonzero(drops["speed_negative"]).tolist() == [1]  # LeafSpy's -3.6 at 30 kW: no reading
    assert np.flatnonzero(drops["speed_zero_moving"]).tolist() == [3]
    # row 4 regenerates at the same height, row 6 takes 50 kW standing: a charger -- both kept
    assert out.t.tolist() == [0.0, 10.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0] and not c.flags.counts


def test_chunks_do_not_change_the_checks():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 2000.0, 5.0)
    v = np.repeat(rng.uniform(0, 15, 40), 10)  # runs of 50 s
    v[100:140] = 9.0  # a 200 s run
    p = np.where(rng.random(len(t)) < 0.7, 300.0, 8000.0)
    p[100:140] = 200.0
    z = 100 + np.cumsum(rng.normal(0, 1.5, len(t)))
    z[100:140] = z[100]  # standing there
    lines = np.arange(len(t))
    whole, kw = SpeedChecks().apply(tel_of(t, v, p), v, z, lines)
    c = SpeedChecks()
    parts = []
    for a, b in ((0, 7), (7, 105), (105, 106), (106, 400)):
        out, _ = c.apply(tel_of(t[a:b], v[a:b], p[a:b]), v[a:b], z[a:b], lines[a:b])
        parts.append(out.speed_ms)
    np.testing.assert_array_equal(np.concatenate(parts), whole.speed_ms)
    assert np.any(whole.speed_ms[100:140] == 0.0)


def test_a_leafspy_log_with_a_stuck_speed_reads_the_true_distance(tmp_path):
    d = drive(400, seed=31)
    stop = slice(200, 240)  # 200 s standing with the HVAC on
    d.speed_kmh[stop] = 0.0
    d.amps[stop] = (d.ac_w[stop] + d.heater_w[stop] + d.aux_w[stop]) / d.volts[stop]
    d.elevation_m[stop] = d.elevation_m[200]
    rows = [leaf_row(d, k, 155) for k in range(len(d))]
    text = ",".join(leaf_header(155)) + "\n" + "".join(",".join(r) + "\n" for r in rows)
    good, _ = read_csv_log(write(tmp_path / "good.csv", text), "leafspy")
    for k in range(stop.start, stop.stop):
        rows[k][4] = "23.0"  # the speed signal stuck at 23 km/h
    bad_text = ",".join(leaf_header(155)) + "\n" + "".join(",".join(r) + "\n" for r in rows)
    bad, r = read_csv_log(write(tmp_path / "stuck.csv", bad_text), "leafspy")
    dist = lambda tel: float(np.sum(0.5 * (tel.speed_ms[1:] + tel.speed_ms[:-1]) * np.diff(tel.t)))  # noqa: E731
    assert r.checks.flags.counts["speed_stuck"] > 0
    assert dist(bad) == pytest.approx(dist(good), abs=23 / 3.6 * (STUCK_S + 10))  # only the first minute
    assert dist(bad) - dist(good) < 0.4 * 23 / 3.6 * 200  # not the 1.3 km of the whole stop
