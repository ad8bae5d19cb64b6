"""The eco-router: routes and per-edge speeds from the current grey-box coefficients.

``Router(network, model)`` weights every edge of ``network`` (see
:mod:`.cost`) for the current environment and answers queries:

* :meth:`Router.route` -- the energy-optimal route with per-edge speeds v*,
  its energy, time, distance and the energy's standard deviation from the
  coefficient covariance (Phi = sum over the route's edges of the regressor
  scaled by L / d_u, var = Phi^T P Phi per wind regime; exact for the
  linear-in-theta model);
* :meth:`Router.simple_route` / :meth:`Router.compare` -- the paper's Table VIII
  comparison: the route of the "simple model" (eq 21, driven at the speed
  limits) against the grey-box route, both scored by the grey-box model;
* :meth:`Router.route_with_budget`, :meth:`Router.pareto_front` -- arrival-time
  budgets (:mod:`.budget`).

``update_model`` (a new theta from the online estimator) and
``update_environment`` re-weight all edges in place.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError
from ..greybox import REGIMES, GreyBoxModel, is_tail, regressor
from ..inputs import check_environment
from ..physics import G
from . import budget as _budget
from .cost import B03, EdgeCosts, edge_costs, simple_costs
from .environment import DEFAULT_LOCAL_RADIUS_M, Environment, LocalField
from .network import Network
from .search import shortest_path

Edge = str | int


@dataclass(frozen=True)
class Route:
    """A route with its per-edge speeds, scored by the grey-box model."""

    edges: tuple[str, ...]
    index: np.ndarray = field(repr=False)
    speeds_ms: np.ndarray = field(repr=False)
    edge_energy_j: np.ndarray = field(repr=False)
    energy_j: float
    energy_std_j: float
    time_s: float
    distance_m: float
    label: str = ""

    def to_dict(self) -> dict:
        """JSON-ready dict: edges, speeds_ms, energy_j, energy_std_j, time_s, distance_m."""
        return {
            "edges": list(self.edges),
            "speeds_ms": [round(float(v), 4) for v in self.speeds_ms],
            "energy_j": float(self.energy_j),
            "energy_std_j": float(self.energy_std_j),
            "time_s": float(self.time_s),
            "distance_m": float(self.distance_m),
        }


@dataclass(frozen=True)
class Comparison:
    """Grey-box route vs the simple-model route (Table VIII analogue)."""

    greybox: Route
    simple: Route
    simple_at_eco_speeds: Route
    improvement_pct: float

    def to_dict(self) -> dict:
        d = self.greybox.to_dict()
        d["simple_route"] = {**self.simple.to_dict(), "improvement_pct": self.improvement_pct}
        d["simple_route_at_eco_speeds_energy_j"] = float(self.simple_at_eco_speeds.energy_j)
        return d


def saving_pct(reference_j: float, candidate_j: float) -> float:
    """Energy saved by ``candidate`` relative to ``reference``, % of |reference| (routes may regenerate net)."""
    return 100.0 * (reference_j - candidate_j) / abs(reference_j) if reference_j else 0.0


def _as_model(model: GreyBoxModel | None) -> GreyBoxModel:
    if model is None:
        from .defaults import default_model

        return default_model()[0]
    if not isinstance(model, GreyBoxModel):
        raise InputError(f"model must be a GreyBoxModel, got {type(model).__name__}")
    return model


class Router:
    """Energy-optimal routing on ``network`` with the grey-box ``model``.

    Parameters
    ----------
    network : :class:`~.network.Network`
    model : GreyBoxModel (default: the shipped default model, see :mod:`.defaults`)
    environment : :class:`~.environment.Environment` (default: :class:`gbe_filters.environment.Environment()`)
    speed_fraction : (lo, hi) -- the speed on an edge is chosen in [lo, hi] x limit
        (the paper's [0.6, 1.0])
    allow_extrapolation : accept temperature, mass or wind outside Table IV
        (grades beyond +-4 deg are always used as they are, see :mod:`.elevation`)
    """

    def __init__(
        self,
        network: Network,
        model: GreyBoxModel | None = None,
        environment: Environment | None = None,
        *,
        speed_fraction: tuple[float, float] = (0.6, 1.0),
        allow_extrapolation: bool = False,
    ) -> None:
        lo, hi = (float(x) for x in speed_fraction)
        if not (0.0 < lo <= hi):
            raise InputError(f"speed_fraction must satisfy 0 < lo <= hi, got {speed_fraction}")
        self.network = network
        self.speed_fraction = (lo, hi)
        self.allow_extrapolation = bool(allow_extrapolation)
        self.model = _as_model(model)
        self.environment = environment or Environment()
        self._check_env(self.environment)
        self.local: LocalField | None = None
        self.costs: EdgeCosts
        self.reweight()

    # -- state --------------------------------------------------------------
    def _check_env(self, env: Environment) -> None:
        check_environment(1.0, env.temperature_c, env.mass_kg, 0.0, env.wind_speed_ms, self.allow_extrapolation)

    def reweight(self) -> None:
        """Recompute every edge's speed, energy and time (one vectorised pass)."""
        self.costs = edge_costs(self.network, self.model, self.environment, self.local, self.speed_fraction)
        kappa = self.costs.kappa
        self._kappa_ref = float(np.median(kappa)) if kappa.size else 0.0
        self._potential = self._kappa_ref * self.network.node_z[self.network.head]

    def update_model(
        self,
        model_or_theta: GreyBoxModel | ArrayLike | dict,
        cov: ArrayLike | None = None,
        regime: str = "main",
    ) -> None:
        """Swap in new coefficients and re-weight.

        ``model_or_theta`` is a :class:`GreyBoxModel`, a 21-vector theta for
        ``regime`` (optionally with its covariance ``cov``), or a dict regime ->
        theta.
        """
        if isinstance(model_or_theta, GreyBoxModel):
            self.model = model_or_theta
        elif isinstance(model_or_theta, dict):
            m = self.model
            for r, th in model_or_theta.items():
                m = m.with_theta(r, self._theta(th), None)
            self.model = m
        else:
            if regime not in REGIMES:
                raise InputError(f"unknown regime {regime!r} (use one of {REGIMES})")
            c = None if cov is None else np.asarray(cov, dtype=float).reshape(21, 21)
            self.model = self.model.with_theta(regime, self._theta(model_or_theta), c)
        self.reweight()

    @staticmethod
    def _theta(theta: ArrayLike) -> np.ndarray:
        th = np.asarray(theta, dtype=float)
        if th.shape != (21,) or not np.all(np.isfinite(th)):
            raise InputError(f"theta must be 21 finite numbers, got shape {th.shape}")
        return th

    def update_environment(
        self,
        env: Environment | None = None,
        *,
        center: Edge | tuple[float, float] | None = None,
        radius_m: float = DEFAULT_LOCAL_RADIUS_M,
        **fields,
    ) -> None:
        """Change the conditions and re-weight.

        Without ``center`` the (base) environment changes everywhere and any
        local field is cleared.  With ``center`` (an edge or an (x, y) point)
        the new conditions apply only to edges whose mid point is within
        ``radius_m`` of it -- the paper's local wind update -- and the base
        environment stays elsewhere.  ``fields`` are Environment fields
        (``temperature_c``, ``mass_kg``, ``wind_speed_ms``, ``wind_from`` as a name or
        degrees) applied on top of ``env`` (default: the current one).  The
        mass is the vehicle's and applies everywhere.
        """
        base = self.environment
        ref = self.local.env if (center is not None and self.local is not None and env is None) else base
        new = (env or ref).updated(**fields)
        self._check_env(new)
        if center is None:
            self.environment, self.local = new, None
        else:
            if not (np.isfinite(radius_m) and radius_m > 0):
                raise InputError(f"radius_m must be > 0, got {radius_m}")
            self.environment = base.updated(mass_kg=new.mass_kg)
            self.local = LocalField(new, self._point(center), float(radius_m))
        self.reweight()

    def clear_local_field(self) -> None:
        """Drop the local field (base environment everywhere) and re-weight."""
        self.local = None
        self.reweight()

    def _point(self, center: Edge | tuple[float, float]) -> tuple[float, float]:
        if isinstance(center, str | int | np.integer):
            x, y = self.network.midpoint_xy[self.network.index(center)]
            return float(x), float(y)
        try:
            x, y = (float(c) for c in center)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            raise InputError(f"center must be an edge id or an (x, y) point, got {center!r}") from None
        return x, y

    # -- scoring ------------------------------------------------------------
    def _indices(self, edges: Sequence[Edge]) -> np.ndarray:
        idx = np.array([self.network.index(e) for e in edges], dtype=np.int64)
        if idx.size == 0:
            raise InputError("a route needs at least one edge")
        return idx

    def energy_std(self, idx: np.ndarray, speeds: np.ndarray) -> float:
        """Std (J) of a route's energy: sqrt(sum_r Phi_r^T P_r Phi_r), Phi_r = sum of L/d_u-scaled regressors."""
        c = self.costs
        w = c.wind_ms[idx]
        phi = regressor(speeds, c.temperature_c[idx], c.mass_kg, 0.0, w, self.model.wind_switch_ms, c.tail_basis)
        phi[:, B03] = c.mass_kg * self.network.grade_sine[idx]  # the m sin(theta) column of b_0
        phi *= c.scale[idx, None]
        tail = is_tail(w, self.model.wind_switch_ms)
        var = 0.0
        for r, sel in (("main", ~tail), ("tail", tail)):
            if sel.any():
                p = phi[sel].sum(axis=0)
                var += float(p @ self.model.cov[r] @ p)
        return float(np.sqrt(max(var, 0.0)))

    def score(self, edges: Sequence[Edge] | np.ndarray, speeds: ArrayLike | None = None, label: str = "") -> Route:
        """Grey-box energy, std, time and distance of ``edges`` driven at ``speeds`` (default v*)."""
        idx = np.asarray(edges, dtype=np.int64) if isinstance(edges, np.ndarray) else self._indices(edges)
        if speeds is None:
            v = self.costs.speed_ms[idx]
        else:
            v = np.broadcast_to(np.asarray(speeds, dtype=float), idx.shape).copy()
            if not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise InputError("speeds must be finite and > 0")
        e = self.costs.energy_at(v, idx)
        length = self.network.length_m[idx]
        return Route(
            edges=tuple(self.network.edge_ids[i] for i in idx),
            index=idx,
            speeds_ms=v,
            edge_energy_j=e,
            energy_j=float(e.sum()),
            energy_std_j=self.energy_std(idx, v),
            time_s=float((length / v).sum()),
            distance_m=float(length.sum()),
            label=label,
        )

    # -- queries ------------------------------------------------------------
    def _ends(self, origin: Edge, destination: Edge) -> tuple[int, int]:
        return self.network.index(origin), self.network.index(destination)

    def route(self, origin: Edge, destination: Edge) -> Route:
        """Energy-optimal route from ``origin`` to ``destination`` (both edges included)."""
        s, t = self._ends(origin, destination)
        path = shortest_path(self.network, self.costs.energy_j, s, t, self._potential)
        return self.score(path, label="greybox")

    def fastest_path(self, origin: Edge, destination: Edge) -> np.ndarray:
        """Edge indices of the fastest route at ``hi`` x speed limit."""
        s, t = self._ends(origin, destination)
        return shortest_path(self.network, self.network.length_m / self.costs.hi_ms, s, t)

    def fastest_time(self, origin: Edge, destination: Edge) -> float:
        """Shortest possible travel time (s), every edge at ``hi`` x its speed limit."""
        path = self.fastest_path(origin, destination)
        return float((self.network.length_m[path] / self.costs.hi_ms[path]).sum())

    def simple_route(self, origin: Edge, destination: Edge, mode: str = "eq21") -> Route:
        """Route a vehicle with the simple model would take, driven at the speed limits.

        ``mode="eq21"``: minimise the eq (21) energy at the limits (no wind, no
        HVAC, fixed rolling coefficient); ``mode="fastest"``: minimise time.
        Scored by the grey-box model at the limit speeds.
        """
        s, t = self._ends(origin, destination)
        if mode == "eq21":
            m = self.environment.mass_kg
            cost = simple_costs(self.network, m)
            path = shortest_path(self.network, cost, s, t, m * G * self.network.node_z[self.network.head])
        elif mode == "fastest":
            path = self.fastest_path(origin, destination)
        else:
            raise InputError(f"unknown simple-route mode {mode!r} (use 'eq21' or 'fastest')")
        return self.score(path, self.network.speed_limit_ms[path], label=f"simple-{mode}")

    def compare(self, origin: Edge, destination: Edge, mode: str = "eq21") -> Comparison:
        """Grey-box route vs simple-model route, both scored by the grey-box model (Table VIII)."""
        gb = self.route(origin, destination)
        simple = self.simple_route(origin, destination, mode)
        eco = self.score(simple.index, label="simple-route-eco-speeds")
        return Comparison(gb, simple, eco, saving_pct(simple.energy_j, gb.energy_j))

    def route_with_budget(self, origin: Edge, destination: Edge, budget_s: float, **kwargs) -> _budget.BudgetResult:
        """Minimum energy subject to time <= ``budget_s`` (route and speeds together), see :mod:`.budget`."""
        s, t = self._ends(origin, destination)
        return _budget.solve_budget(self, s, t, float(budget_s), **kwargs)

    def pareto_front(self, origin: Edge, destination: Edge, n_points: int = 25) -> list[_budget.ParetoPoint]:
        """Energy-time trade-off (supported Pareto points), see :mod:`.budget`."""
        s, t = self._ends(origin, destination)
        return _budget.pareto_front(self, s, t, n_points)

    # -- used by .budget ------------------------------------------------------
    def priced_path(self, s: int, t: int, mu: float) -> tuple[np.ndarray, float]:
        """Route minimising energy + mu * time with per-edge speeds re-optimised for mu.

        Returns the edge indices and the minimum Lagrangian value (J).
        """
        _, e, tt = self.costs.priced(mu)
        lag = e + mu * tt
        path = shortest_path(self.network, lag, s, t, self._potential)
        return path, float(lag[path].sum())
