"""A lossy drivetrain's speeds: on every segment where the road-load energy can be negative, the router takes
the speed that costs the battery least, not the lossless optimum (issue 25)."""

from __future__ import annotations

import numpy as np
import pytest
from router_helpers import random_network

from gbe_filters.model.regen import RegenLimits
from gbe_filters.router import Environment, Router
from gbe_filters.router.defaults import physics_model
from gbe_filters.router.speed import optimal_speed


@pytest.mark.parametrize(
    "regen",
    [
        RegenLimits(efficiency=0.6),  # efficiency only: the case the cap/cut-off re-search missed
        RegenLimits(efficiency=0.75, max_power_w=8_000.0, cutoff_speed_ms=6.0),
    ],
)
def test_every_segment_is_at_the_battery_optimal_speed_of_a_fine_grid(regen):
    net = random_network(np.random.default_rng(11), n_nodes=9, n_streets=16, max_rise=0.1)
    r = Router(net, physics_model(), Environment.make(10.0, 1100.0, 0.0, "N"), regen=regen)
    c = r.costs
    sel = np.arange(c.seg_length_m.shape[0])
    lo, hi = c.seg_lo_ms, c.seg_hi_ms
    grid = lo[:, None] + np.linspace(0.0, 1.0, 4001)[None, :] * (hi - lo)[:, None]
    eb, _ = c._battery(sel, grid, 0.0)
    kinetic = 0.0 if c.seg_kinetic_j is None else c.seg_kinetic_j  # speed changes at junctions, apart
    got = c.seg_energy_j - c.wait_energy(sel) - kinetic
    assert np.all(got <= eb.min(axis=1) + 1e-6 * np.abs(eb.min(axis=1)) + 1e-9)
    v_lossless = optimal_speed(c.seg_beta, c.seg_wind_ms, lo, hi, 0.0, c.tail_basis)
    e_lossless, _ = c._battery(sel, v_lossless[:, None], 0.0)
    saved = e_lossless[:, 0] - got
    assert np.all(saved >= -1e-9) and np.count_nonzero(saved > 1.0) >= 3  # downhill edges gain


def test_a_time_price_still_trades_energy_for_time_on_lossy_segments():
    net = random_network(np.random.default_rng(5), max_rise=0.1)
    r = Router(
        net, physics_model(), Environment.make(10.0, 1100.0, 0.0, "N"), regen=RegenLimits(efficiency=0.6)
    )
    v0, e0, t0 = r.costs.priced(0.0)
    v1, e1, t1 = r.costs.priced(50.0)
    assert np.all(t1 <= t0 + 1e-9) and np.all(e1 + 50.0 * t1 <= e0 + 50.0 * t0 + 1e-6)
    assert t1.sum() < t0.sum()
