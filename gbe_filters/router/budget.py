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

The result reports the best lower bound ``max g(mu)`` and the remaining
duality gap (energy - bound); the gap is where a better route *might* hide
(non-supported Pareto points), never a constraint violation.

:func:`pareto_front` sweeps mu and returns the supported energy-time
trade-off points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .errors import BudgetInfeasibleError

if TYPE_CHECKING:  # pragma: no cover
    from .router import Route, Router


@dataclass(frozen=True)
class BudgetResult:
    """Best feasible route for a time budget, with its Lagrangian certificate."""

    route: Route
    budget_s: float
    mu_j_per_s: float
    lower_bound_j: float
    gap_j: float
    gap_pct: float
    fastest_time_s: float
    iterations: int
    candidates: int
    unconstrained: bool

    def to_dict(self) -> dict:
        return {
            **self.route.to_dict(),
            "budget_s": self.budget_s,
            "mu_j_per_s": self.mu_j_per_s,
            "lower_bound_j": self.lower_bound_j,
            "duality_gap_j": self.gap_j,
            "duality_gap_pct": self.gap_pct,
            "fastest_time_s": self.fastest_time_s,
            "budget_binding": not self.unconstrained,
        }


@dataclass(frozen=True)
class ParetoPoint:
    """A supported point of the energy-time trade-off."""

    mu_j_per_s: float
    time_s: float
    energy_j: float
    edges: tuple[str, ...]

    def to_dict(self) -> dict:
        return {"mu_j_per_s": self.mu_j_per_s, "time_s": self.time_s, "energy_j": self.energy_j,
                "n_edges": len(self.edges)}  # fmt: skip


def route_speeds_for_budget(
    router: Router, path: np.ndarray, budget_s: float, iters: int = 80
) -> tuple[np.ndarray, float] | None:
    """Speeds on a fixed route minimising energy with time <= budget (None if it cannot make it).

    Bisection on a route-local time price; returns the speeds and that price.
    """
    c = router.costs
    length = router.network.length_m[path]
    if float((length / c.hi_ms[path]).sum()) > budget_s * (1 + 1e-12):
        return None
    v, _, tt = c.priced(0.0, path)
    if tt.sum() <= budget_s:
        return v, 0.0
    lo, hi = 0.0, 1.0
    while True:
        v, _, tt = c.priced(hi, path)
        if tt.sum() <= budget_s or hi > 1e12:
            break
        lo, hi = hi, hi * 4.0
    if tt.sum() > budget_s:  # time price saturated: drive at the upper bounds
        return c.hi_ms[path].copy(), hi
    best = v
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        v, _, tt = c.priced(mid, path)
        if tt.sum() <= budget_s:
            hi, best = mid, v
        else:
            lo = mid
        if hi - lo <= 1e-10 * hi:
            break
    return best, hi


def _check_budget(router: Router, s: int, t: int, budget_s: float) -> float:
    if not np.isfinite(budget_s) or budget_s <= 0:
        raise BudgetInfeasibleError(f"time budget must be a positive number of seconds, got {budget_s}")
    path = router.fastest_path(s, t)
    t_min = float((router.network.length_m[path] / router.costs.hi_ms[path]).sum())
    if budget_s < t_min * (1.0 - 1e-9):
        raise BudgetInfeasibleError(
            f"time budget {budget_s:.1f} s is below the fastest possible time {t_min:.1f} s "
            f"from {router.network.edge_ids[s]} to {router.network.edge_ids[t]}"
        )
    return t_min


def solve_budget(
    router: Router, s: int, t: int, budget_s: float, max_iter: int = 40, rel_tol: float = 1e-4
) -> BudgetResult:
    """Minimum-energy route and speeds with travel time <= ``budget_s`` (module docstring)."""
    t_min = _check_budget(router, s, t, budget_s)
    base = router.route(s, t)
    if base.time_s <= budget_s:
        return BudgetResult(base, budget_s, 0.0, base.energy_j, 0.0, 0.0, t_min, 0, 1, True)
    lower = base.energy_j  # g(0) = unconstrained optimum
    paths: dict[tuple[int, ...], np.ndarray] = {tuple(base.index): base.index}

    def probe(mu: float) -> float:
        nonlocal lower
        path, lag = router.priced_path(s, t, mu)
        lower = max(lower, lag - mu * budget_s)
        paths.setdefault(tuple(path), path)
        _, _, tt = router.costs.priced(mu, path)
        return float(tt.sum())

    mu_lo, mu_hi = 0.0, max(1.0, base.energy_j / base.time_s)
    it = 0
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
    paths.setdefault(tuple(router.fastest_path(s, t)), router.fastest_path(s, t))
    best = None
    for path in paths.values():
        sol = route_speeds_for_budget(router, path, budget_s)
        if sol is None:
            continue
        cand = router.score(path, sol[0], label="budget")
        if best is None or cand.energy_j < best.energy_j:
            best = cand
    assert best is not None  # the fastest route at the upper bounds is always feasible
    gap = max(best.energy_j - lower, 0.0)
    return BudgetResult(
        best, budget_s, mu_hi, lower, gap, 100.0 * gap / abs(best.energy_j) if best.energy_j else 0.0,
        t_min, it, len(paths), False,
    )  # fmt: skip


def pareto_front(router: Router, s: int, t: int, n_points: int = 25) -> list[ParetoPoint]:
    """Supported energy-time trade-off points from a geometric sweep of the time price.

    The sweep runs from mu = 0 (the energy-optimal route) to a price at which
    the fastest route at the upper speed bounds wins; points are sorted by
    time and dominated ones removed.
    """
    base = router.route(s, t)
    mu0 = max(1.0, abs(base.energy_j) / base.time_s)
    mus = np.concatenate([[0.0], mu0 * np.geomspace(1e-3, 1e4, max(int(n_points) - 1, 1))])
    pts = []
    for mu in mus:
        path, _ = router.priced_path(s, t, float(mu))
        v, _, _ = router.costs.priced(float(mu), path)
        r = router.score(path, v)
        pts.append(ParetoPoint(float(mu), r.time_s, r.energy_j, r.edges))
    pts.sort(key=lambda p: (p.time_s, p.energy_j))
    front: list[ParetoPoint] = []
    for p in pts:
        if not front or p.energy_j < front[-1].energy_j - 1e-9 * abs(front[-1].energy_j):
            front.append(p)
    return front
