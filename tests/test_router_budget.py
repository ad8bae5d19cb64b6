"""Arrival-time budgets and the Pareto front, checked against brute force over all routes."""

from __future__ import annotations

import numpy as np
import pytest
from router_helpers import physics_router, random_network, simple_paths
from scipy.optimize import minimize

from gbe_filters.drivers.sumo_net import bundled_net_path, bundled_routes
from gbe_filters.errors import InputError
from gbe_filters.router import BudgetInfeasibleError, Network


def _best_speeds_on_path(r, path: np.ndarray, budget: float) -> float:
    """Reference: min energy on a fixed route with time <= budget (SLSQP over the speeds)."""
    c = r.costs
    length = r.network.length_m[path]
    lo, hi = c.lo_ms[path], c.hi_ms[path]
    if (length / hi).sum() > budget:
        return np.inf
    res = minimize(
        lambda v: c.energy_at(v, path).sum() / 1e5,
        x0=hi.copy(),
        method="SLSQP",
        bounds=list(zip(lo, hi, strict=True)),
        constraints=[{"type": "ineq", "fun": lambda v: (budget - (length / v).sum()) / budget}],
        options={"ftol": 1e-12, "maxiter": 500},
    )
    v = np.clip(res.x, lo, hi)
    if (length / v).sum() > budget * (1 + 1e-6):
        v = hi
    return float(c.energy_at(v, path).sum())


@pytest.mark.parametrize("seed", range(4))
def test_budget_route_is_feasible_and_within_its_gap_of_brute_force(seed):
    rng = np.random.default_rng(100 + seed)
    net = random_network(rng, n_nodes=6, n_streets=9, max_rise=0.03)
    r = physics_router(net, temperature_c=-5.0, mass_kg=1000.0, wind_speed_ms=10.0, wind_from="N")
    s = 0
    t = next(t for t in range(net.n_edges - 1, 0, -1) if len(simple_paths(net, s, t)) >= 3)
    paths = [np.array(p) for p in simple_paths(net, s, t)]
    t_free = r.route(s, t).time_s
    t_min = r.fastest_time(s, t)
    for frac in (0.25, 0.6, 0.9):
        budget = t_min + frac * (t_free - t_min)
        res = r.route_with_budget(s, t, budget)
        opt = min(_best_speeds_on_path(r, p, budget) for p in paths)
        assert res.route.time_s <= budget * (1 + 1e-9)
        assert res.route.energy_j >= opt - 1e-6 * abs(opt)  # nothing beats the true optimum
        assert res.lower_bound_j <= opt + 1e-6 * abs(opt)  # the dual bound is valid
        assert res.route.energy_j <= opt + res.gap_j + 1e-6 * abs(opt)  # the reported gap is honest


def test_budget_on_bundled_net_is_on_the_pareto_front():
    net = Network.from_sumo(bundled_net_path())
    od = bundled_routes()["od_pairs"]["diagonal"]
    r = physics_router(net, temperature_c=-5.0, mass_kg=1000.0, wind_speed_ms=10.0, wind_from="N")
    free = r.route(od["from"], od["to"])
    t_min = r.fastest_time(od["from"], od["to"])
    budget = 0.5 * (free.time_s + t_min)
    res = r.route_with_budget(od["from"], od["to"], budget)
    assert res.route.time_s <= budget * (1 + 1e-9)
    assert res.route.energy_j > free.energy_j  # hurrying costs energy
    front = r.pareto_front(od["from"], od["to"], n_points=30)
    times = [p.time_s for p in front]
    energies = [p.energy_j for p in front]
    assert times == sorted(times) and energies == sorted(energies, reverse=True)  # a trade-off curve
    assert front[-1].energy_j == pytest.approx(free.energy_j) and front[-1].time_s == pytest.approx(
        free.time_s
    )
    for p in front:  # no supported point meets the budget with less energy (beyond the gap)
        if p.time_s <= budget:
            assert p.energy_j >= res.route.energy_j - res.gap_j - 1e-6 * p.energy_j
    # a budget the free route already meets changes nothing
    loose = r.route_with_budget(od["from"], od["to"], free.time_s * 1.5)
    assert loose.unconstrained and loose.route.edges == free.edges and loose.gap_j == 0.0


def test_budget_below_fastest_time_is_a_specific_error():
    net = Network.from_sumo(bundled_net_path())
    od = bundled_routes()["od_pairs"]["diagonal"]
    r = physics_router(net, temperature_c=15.0, mass_kg=1000.0)
    t_min = r.fastest_time(od["from"], od["to"])
    with pytest.raises(BudgetInfeasibleError, match="below the fastest possible time"):
        r.route_with_budget(od["from"], od["to"], 0.99 * t_min)
    res = r.route_with_budget(od["from"], od["to"], t_min)  # exactly the fastest time is feasible
    assert res.route.time_s <= t_min * (1 + 1e-9)
    with pytest.raises(BudgetInfeasibleError):
        r.route_with_budget(od["from"], od["to"], float("nan"))


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "5"])
def test_pareto_front_needs_a_whole_number_of_points(bad):
    # n_points=0 returned one point as if it were a front
    net = Network.from_sumo(bundled_net_path())
    od = bundled_routes()["od_pairs"]["diagonal"]
    r = physics_router(net)
    with pytest.raises(InputError, match="n_points must be a whole number >= 1"):
        r.pareto_front(od["from"], od["to"], n_points=bad)
