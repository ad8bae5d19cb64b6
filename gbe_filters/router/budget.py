"""Arrival-time budgets: minimum energy with time <= B, route and speeds together.

Problem (the paper's introduction: "a desired arrival time"):

    min over routes P and speeds v_e in [lo_e, hi_e] of  sum_{e in P} E_e(v_e)
    subject to  sum_{e in P} L_e / v_e <= B.

Lagrangian relaxation with a time price mu >= 0 (J/s) separates it: for fixed
mu every edge independently minimises ``E_e(v) + mu L_e / v`` over its speed
range (:func:`~.speed.optimal_speed` with ``a = b_-1 + mu d_u``), and the
route is a shortest path on those weights.  The dual function

    g(mu) = min_{P, v} [E + mu t] - mu B

is a lower bound on the optimum for every mu (weak duality).  We

1. check ``B >= t_min`` (every edge at the upper speed bound on the fastest
   route), else :class:`~.errors.BudgetInfeasibleError`;
2. return the unconstrained optimum if it already meets the budget (gap 0);
3. bracket and bisect mu (geometric) on the time of the mu-optimal route;
4. for every distinct route met on the way, re-optimise its speeds alone for
   the budget (bisection on a route-local mu, which makes the route use all
   the time it is allowed), and keep the best feasible one.

The result reports the best lower bound ``max g(mu)`` and
``gap_upper_bound_j = energy - bound``: the returned route's energy exceeds
the true optimum by *at most* this much (a Lagrangian bound is not tight on a
combinatorial problem: the route is often exactly optimal with a positive
bound).  ``budget_binding`` is true only when the constraint is active, i.e.
the returned route uses the whole budget (to 1e-6).

The comparison route of a budget query (:func:`simple_with_budget`) is the
simple model's best route *under the same budget*: its eq (21) route at the
limits when that meets the budget, else the best one found by the same
Lagrangian sweep on the simple model's energy + mu x time at the limits,
else it is marked over budget.

:func:`pareto_front` sweeps mu and returns the supported energy-time
trade-off points (at most as many as prices swept: dominated points and the same plan met again
are left out).

With a lossy drivetrain the speeds of every candidate route are chosen together
(:meth:`~gbe_filters.router.router.Router.path_speeds`), and no bound is reported: the search prices each
arc's speed changes at its own segments' speeds, a relaxation of nothing the chained plan solves.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from gbe_filters.errors import BudgetInfeasibleError
from gbe_filters.router.cost import simple_costs

if TYPE_CHECKING:  # pragma: no cover
    from gbe_filters.router.router import Route, Router


GAP_MEANING = (
    "upper bound: the route's energy exceeds the optimum under the budget by at most this (energy - Lagrangian "
    "lower bound)"
)
NO_GAP_MEANING = (
    "none: with a lossy drivetrain the speed changes couple the segments (the route's speeds are chosen "
    "together, Router.chain_speeds), so the search's Lagrangian relaxation, which prices them per segment, "
    "bounds nothing"
)
BINDING_RTOL = 1e-6


@dataclass(frozen=True)
class BudgetResult:
    """Best feasible route for a time budget, with its Lagrangian certificate."""

    route: Route
    budget_s: float
    mu_j_per_s: float
    lower_bound_j: float | None  # None: no bound (a lossy drivetrain)
    gap_j: float | None
    gap_pct: float | None
    fastest_time_s: float
    iterations: int
    candidates: int
    unconstrained: bool

    @property
    def binding(self) -> bool:
        """True when the budget is active: the route uses all of it."""
        return self.route.time_s >= self.budget_s * (1.0 - BINDING_RTOL)

    def to_dict(self) -> dict:
        return {
            **self.route.to_dict(),
            "budget_s": self.budget_s,
            "mu_j_per_s": self.mu_j_per_s,
            "lower_bound_j": self.lower_bound_j,
            "gap_upper_bound_j": self.gap_j,
            "gap_upper_bound_pct": self.gap_pct,
            "gap_meaning": GAP_MEANING if self.gap_j is not None else NO_GAP_MEANING,
            "fastest_time_s": self.fastest_time_s,
            "unconstrained_optimum_within_budget": self.unconstrained,
            "budget_binding": self.binding,
        }


@dataclass(frozen=True)
class SimpleBudgetRoute:
    """The simple model's comparison route for a budget, and whether it meets it."""

    route: Route
    over_budget: bool
    constrained: bool  # False: the simple model's own route already met the budget


@dataclass(frozen=True)
class ParetoPoint:
    """A supported point of the energy-time trade-off."""

    mu_j_per_s: float
    time_s: float
    energy_j: float
    edges: tuple[str, ...]
    route: Route | None = field(default=None, compare=False, repr=False)  # the point's scored route

    def to_dict(self) -> dict:
        return {
            "mu_j_per_s": self.mu_j_per_s,
            "time_s": self.time_s,
            "energy_j": self.energy_j,
            "n_edges": len(self.edges),
        }


def route_speeds_for_budget(
    router: Router, path: np.ndarray, budget_s: float, iters: int = 80
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Speeds on a fixed route minimising energy with time <= budget (None if it cannot make it).

    Bisection on a route-local time price; returns the edge speeds, the
    internal-lane speeds and that price.
    """
    if router.path_time(path, router.fastest_segment_times()) > budget_s * (1 + 1e-12):
        return None
    v, vi, tt = router.path_speeds(path, 0.0)
    if tt <= budget_s:
        return v, vi, 0.0
    lo, hi = 0.0, 1.0
    while True:
        v, vi, tt = router.path_speeds(path, hi)
        if tt <= budget_s or hi > 1e12:
            break
        lo, hi = hi, hi * 4.0
    if tt > budget_s:  # time price saturated: drive at the upper bounds
        n = router.network.n_edges
        arcs = router.network.arc_index(path[:-1], path[1:]) if path.size > 1 else np.zeros(0, dtype=np.int64)
        return router.costs.seg_hi_ms[path].copy(), router.costs.seg_hi_ms[n + arcs].copy(), hi
    best = (v, vi)
    # speeds chosen together on a grid (a lossy drivetrain) move in steps: a price to 1e-4 is as good as any
    tol = 1e-10 if router.costs.train is None else 1e-4
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        v, vi, tt = router.path_speeds(path, mid)
        if tt <= budget_s:
            hi, best = mid, (v, vi)
        else:
            lo = mid
        if hi - lo <= tol * hi:
            break
    return best[0], best[1], hi


def _check_budget(router: Router, s: int, t: int, budget_s: float) -> float:
    if not np.isfinite(budget_s) or budget_s <= 0:
        raise BudgetInfeasibleError(f"time budget must be a positive number of seconds, got {budget_s}")
    t_min = router.fastest_time(s, t)
    if budget_s < t_min * (1.0 - 1e-9):
        raise BudgetInfeasibleError(
            f"time budget {budget_s:.1f} s is below the fastest possible time {t_min:.1f} s "
            f"from {router.network.edge_ids[s]} to {router.network.edge_ids[t]}"
        )
    return t_min


def _bisect_price(probe, budget_s: float, mu_hi: float, max_iter: int, rel_tol: float) -> tuple[float, int]:
    """Geometric bisection of a time price on ``probe(mu) -> time``; returns the feasible price and iterations."""
    mu_lo, it = 0.0, 0
    while probe(mu_hi) > budget_s and mu_hi < 1e12:
        mu_lo, mu_hi, it = mu_hi, mu_hi * 4.0, it + 1
    for _ in range(max_iter):
        if mu_lo > 0 and mu_hi / mu_lo - 1.0 <= rel_tol:
            break
        mid = np.sqrt(mu_lo * mu_hi) if mu_lo > 0 else 0.5 * mu_hi
        it += 1
        if probe(mid) <= budget_s:
            mu_hi = mid
        else:
            mu_lo = mid
    return mu_hi, it


def solve_budget(
    router: Router, s: int, t: int, budget_s: float, max_iter: int = 40, rel_tol: float = 1e-4
) -> BudgetResult:
    """Minimum-energy route and speeds with travel time <= ``budget_s`` (module docstring)."""
    t_min = _check_budget(router, s, t, budget_s)
    base = router.route(s, t)
    if base.time_s <= budget_s:
        if router.costs.train is not None:  # a lossy drivetrain: the route's own plan, no certificate
            return BudgetResult(base, budget_s, 0.0, None, None, None, t_min, 0, 1, True)
        return BudgetResult(base, budget_s, 0.0, base.energy_j, 0.0, 0.0, t_min, 0, 1, True)
    lower = base.energy_j  # g(0) = unconstrained optimum
    paths: dict[tuple[int, ...], np.ndarray] = {tuple(base.index): base.index}

    def probe(mu: float) -> float:
        nonlocal lower
        path, lag = router.priced_path(s, t, mu)
        lower = max(lower, lag - mu * budget_s)
        paths.setdefault(tuple(path), path)
        return router.path_speeds(path, mu)[2]

    mu, it = _bisect_price(probe, budget_s, max(1.0, abs(base.energy_j) / base.time_s), max_iter, rel_tol)
    fast = router.fastest_path(s, t)
    paths.setdefault(tuple(fast), fast)
    best = None
    for path in paths.values():
        sol = route_speeds_for_budget(router, path, budget_s)
        if sol is None:
            continue
        cand = router.score(path, sol[0], label="budget", internal_speeds=sol[1])
        if best is None or cand.energy_j < best.energy_j:
            best = cand
    assert best is not None  # the fastest route at the upper bounds is always feasible
    if router.costs.train is not None:  # a lossy drivetrain: no certificate (NO_GAP_MEANING)
        bound: float | None = None
        gap: float | None = None
        pct: float | None = None
    else:
        bound, gap = lower, max(best.energy_j - lower, 0.0)
        basis = best.non_gravity_energy_j
        pct = 100.0 * gap / basis if basis > 0 else 0.0
    return BudgetResult(
        best,
        budget_s,
        mu,
        bound,
        gap,
        pct,
        t_min,
        it,
        len(paths),
        False,
    )


def simple_with_budget(
    router: Router, s: int, t: int, budget_s: float, mode: str = "eq21", max_iter: int = 40
) -> SimpleBudgetRoute:
    """The simple model's best route at the limits with time <= ``budget_s`` (module docstring)."""
    net = router.network
    seg_t = router.costs.seg_length_m / router.segment_limits_ms + router.costs.seg_wait_s

    def drive(path: np.ndarray) -> Route:
        v, vi = router.limit_speeds(path)
        return router.score(path, v, label=f"simple-{mode}", internal_speeds=vi)

    first = drive(router.simple_path(s, t, mode))
    if first.time_s <= budget_s * (1 + 1e-12):
        return SimpleBudgetRoute(first, False, False)
    if mode != "eq21":  # the fastest route is already as fast as the limits allow
        return SimpleBudgetRoute(first, True, True)
    found: dict[tuple[int, ...], float] = {}

    def probe(mu: float) -> float:
        path = router.simple_path(s, t, "eq21", mu)
        tt = router.path_time(path, seg_t)
        if tt <= budget_s * (1 + 1e-12):
            found.setdefault(tuple(path), tt)
        return tt

    _bisect_price(probe, budget_s, 1.0, max_iter, 1e-4)
    if not found:
        return SimpleBudgetRoute(first, True, True)
    edge, arc = simple_costs(net, router.environment.mass_kg)

    def eq21(path: tuple[int, ...]) -> float:
        p = np.asarray(path, dtype=np.int64)
        arcs = net.arc_index(p[:-1], p[1:]) if p.size > 1 else np.zeros(0, dtype=np.int64)
        return float(edge[p].sum() + arc[arcs].sum())

    best = min(found, key=eq21)  # the simple model's own choice among routes that make it
    return SimpleBudgetRoute(drive(np.asarray(best, dtype=np.int64)), False, True)


def pareto_front(router: Router, s: int, t: int, n_points: int = 25) -> list[ParetoPoint]:
    """Supported energy-time trade-off points from a geometric sweep of the time price.

    The sweep runs from mu = 0 (the energy-optimal route) to a price at which
    the fastest route at the upper speed bounds wins; points are sorted by
    time and dominated ones removed.
    """
    base = router.route(s, t)
    mu0 = max(1.0, abs(base.energy_j) / base.time_s)
    mus = np.concatenate([[0.0], mu0 * np.geomspace(1e-3, 1e4, max(int(n_points) - 1, 1))])
    pts = [ParetoPoint(0.0, base.time_s, base.energy_j, base.edges, base)]  # the energy-optimal plan itself
    for mu in mus:
        path, _ = router.priced_path(s, t, float(mu))
        v, vi, _ = router.path_speeds(path, float(mu))
        r = router.score(path, v, internal_speeds=vi)
        pts.append(ParetoPoint(float(mu), r.time_s, r.energy_j, r.edges, r))
    pts.sort(key=lambda p: (p.time_s, p.energy_j))
    front: list[ParetoPoint] = []
    for p in pts:  # non-dominated
        if not front or p.energy_j < front[-1].energy_j - 1e-9 * abs(front[-1].energy_j):
            front.append(p)
    # the same plan met again (within 1 s or 0.1 % of time and 0.1 % of energy of the next point): the next,
    # slower and thriftier, is kept, so the energy-optimal plan stays the front's end
    return [
        p
        for p, q in zip(front, [*front[1:], None], strict=True)
        if q is None
        or q.time_s - p.time_s > max(1.0, 1e-3 * q.time_s)
        or p.energy_j - q.energy_j > 1e-3 * abs(q.energy_j)
    ]
