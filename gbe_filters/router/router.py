"""The eco-router: routes and per-edge speeds from the current grey-box coefficients.

``Router(network, model)`` weights every edge of ``network`` (see
:mod:`.cost`) for the current environment and answers queries:

* :meth:`Router.route` -- the energy-optimal route with per-edge speeds v*,
  its energy, time, distance and the std of the energy a drive of it will
  measure (:meth:`Router.predictive_std`): the coefficient covariance's part
  (Phi = sum over the route's edges of the regressor scaled by L / d_u,
  var = Phi^T P Phi per wind regime; exact for the linear-in-theta model,
  the edges' errors correlated through the shared theta), plus the segment
  noise and the trip-level structure term an online model learnt (the
  structure term's prior for a model that learnt none);
* :meth:`Router.simple_route` / :meth:`Router.compare` -- the paper's Table VIII
  comparison: the route of the "simple model" (eq 21, driven at the speed
  limits) against the grey-box route, both scored by the grey-box model;
* :meth:`Router.route_with_budget`, :meth:`Router.pareto_front` -- arrival-time
  budgets (:mod:`.budget`).

``update_model`` (a new theta from the online estimator) and
``update_environment`` re-weight all edges in place.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, cast

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.checks import count
from gbe_filters.errors import InputError
from gbe_filters.filters.noise import SEGMENT_CORRELATION_LAGS, correlated_sum_factor, trip_structure_rel2
from gbe_filters.model.greybox import N_DEVICE, N_PARAMS, REGIMES, GreyBoxModel, is_tail, tail_term
from gbe_filters.model.inputs import check_environment
from gbe_filters.model.parameters import AIR_COLUMNS
from gbe_filters.model.physics import G, air_density_ratio
from gbe_filters.model.regen import RegenLimits
from gbe_filters.router import budget as _budget
from gbe_filters.router.cost import MODEL_MIN_SPEED_MS, EdgeCosts, edge_costs, segment_arrays, simple_costs
from gbe_filters.router.environment import DEFAULT_LOCAL_RADIUS_M, Environment, LocalField
from gbe_filters.router.network import Network
from gbe_filters.router.places import DEFAULT_SNAP_RADIUS_M, Place, Snap, place_xy, snap, snap_ends
from gbe_filters.router.search import dijkstra_path, reduced_arc_weights, shortest_path
from gbe_filters.router.timing import MAX_DEPART_S, Drivetrain, TimedDrive, drive, kinetic_energy_j

CHAIN_SPEEDS = 24
"""Speeds per segment over its [lo, hi] (besides its own optimum) of :meth:`Router.chain_speeds`."""

Edge = str | int
Endpoint = str | int | Place


@dataclass(frozen=True)
class Route:
    """A route with its per-edge speeds, scored by the grey-box model.

    Totals (``energy_j``, ``time_s``, ``distance_m``) include the internal
    junction lanes driven between the edges (``internal_*``).  Energies are
    what the battery sees: the model's, with negative parts bounded by the
    router's :class:`~gbe_filters.model.regen.RegenLimits`.  ``non_gravity_energy_j`` is the
    lossless model energy without the gravity term (rolling, air drag, HVAC):
    > 0 on any route, the denominator of :func:`saving_pct`.  ``speed_change_energy_j``
    is the part a lossy drivetrain loses on speed changes (:mod:`.kinetic`, in
    ``energy_j``; 0 for a lossless car).  ``energy_std_j`` is the std of the energy a drive
    of the route will measure (:meth:`Router.predictive_std`); ``parameter_std_j`` its
    coefficient-covariance part alone.  Neither holds the driver's or the traffic's departures
    from the planned speeds, nor an error of the environment (temperature, wind) the route
    was weighted for.
    """

    edges: tuple[str, ...]
    index: np.ndarray = field(repr=False)
    speeds_ms: np.ndarray = field(repr=False)
    edge_energy_j: np.ndarray = field(repr=False)
    energy_j: float
    energy_std_j: float
    time_s: float
    distance_m: float
    label: str = ""
    arcs: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64), repr=False)
    internal_speeds_ms: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    internal_energy_j: float = 0.0
    internal_time_s: float = 0.0
    internal_distance_m: float = 0.0
    non_gravity_energy_j: float = float("nan")
    below_model_speed: tuple[str, ...] = ()
    internal_below_model_speed: int = 0
    signal_wait_s: float = 0.0
    departure: TimedDrive | None = field(default=None, repr=False)
    departure_range: DepartureRange | None = field(default=None, repr=False)
    speed_change_energy_j: float = 0.0
    parameter_std_j: float = float("nan")

    def to_dict(self) -> dict:
        """JSON-ready dict (edges, speeds_ms, edge_energy_j, totals, internal lanes, model-speed marks)."""
        return {
            "edges": list(self.edges),
            "speeds_ms": [round(float(v), 4) for v in self.speeds_ms],
            "edge_energy_j": [round(float(e), 2) for e in self.edge_energy_j],
            "energy_j": float(self.energy_j),
            "energy_std_j": float(self.energy_std_j),
            "parameter_std_j": float(self.parameter_std_j),
            "time_s": float(self.time_s),
            "distance_m": float(self.distance_m),
            "internal_distance_m": float(self.internal_distance_m),
            "internal_energy_j": float(self.internal_energy_j),
            "internal_time_s": float(self.internal_time_s),
            "signal_wait_s": float(self.signal_wait_s),
            "speed_change_energy_j": float(self.speed_change_energy_j),
            "edges_below_model_speed": list(self.below_model_speed),
            "internal_lanes_below_model_speed": int(self.internal_below_model_speed),
            **(
                {"departure": {**self.departure.to_dict(), **_range_dict(self.departure_range)}}
                if self.departure is not None
                else {}
            ),
        }


def _stretch_gross(energy_j: np.ndarray, length_m: np.ndarray | None, stretch_m: float) -> float:
    """Sum of the absolute energies of consecutive stretches of about ``stretch_m`` (J): each segment goes to the
    stretch its middle lies in (``length_m`` in the order driven); without lengths, each segment is one."""
    e = np.asarray(energy_j, dtype=float)
    if length_m is None or e.size == 0 or not stretch_m > 0:
        return float(np.abs(e).sum())
    ln = np.asarray(length_m, dtype=float)
    mid = np.cumsum(ln) - 0.5 * ln
    k = np.floor(mid / stretch_m).astype(np.int64)
    return float(np.abs(np.bincount(k - k.min(), weights=e)).sum())


def _finite_nonneg(x: object) -> float:
    """``x`` as a float when it is a finite number >= 0, else 0 (a hand-edited model file cannot break a route)."""
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return 0.0
    return v if np.isfinite(v) and v >= 0 else 0.0


DEPARTURE_SPREAD_S = 1.5
"""How much earlier and later :meth:`Router.timed` also departs (the car's timing is good to a second or two)."""

TIMING_DRIFT = 0.02
"""How far, as a fraction of the time driven, a real drive's arrivals at the lights may run ahead of or behind
the plan's (:meth:`Router.timed`): the plan's car keeps its speeds exactly, a car in SUMO or on the road
does not (car-following, minor links, the driver) -- a 2 % pace error is 2 s per 100 s."""

KNIFE_EDGE_S = 5.0
"""A timed plan whose time moves more than this within :data:`KNIFE_DRIFT` is a knife edge."""

KNIFE_DRIFT = 0.005
"""The pace error within which a plan that changes is a knife edge: its time moves even if the drive
keeps to the plan about as closely as SUMO's own car does (0.1-0.3 % of the time driven, measured in
``bench_router_trips``), with a margin."""


class DepartureRange(NamedTuple):
    """What a timed plan may turn into (:meth:`Router.timed`): the (min, max) time and energy over its
    timing uncertainty, that uncertainty (``spread_s`` departure, ``uncertainty_s`` at the last light),
    and whether the plan is a knife edge (its time moves by more than :data:`KNIFE_EDGE_S` within
    ``spread_s`` and a :data:`KNIFE_DRIFT` pace error)."""

    time_lo_s: float
    time_hi_s: float
    energy_lo_j: float
    energy_hi_j: float
    spread_s: float
    uncertainty_s: float
    knife_edge: bool


def _check_drift(x: object) -> float:
    if not (isinstance(x, int | float) and not isinstance(x, bool) and 0.0 <= x <= 0.5):
        raise InputError(f"timing drift must be a fraction in [0, 0.5], got {x!r}")
    return float(x)


def _range_dict(span: DepartureRange | None) -> dict:
    if span is None:
        return {}
    return {
        "spread_s": span.spread_s,
        "timing_uncertainty_s": span.uncertainty_s,
        "time_range_s": [span.time_lo_s, span.time_hi_s],
        "energy_range_j": [span.energy_lo_j, span.energy_hi_j],
        "knife_edge": bool(span.knife_edge),
    }


def _seconds(x, name: str, hi: float) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number of seconds, got {x!r}") from None
    if not 0.0 <= v <= hi:
        raise InputError(f"{name} must be in [0, {hi:.0f}] s, got {x!r}")
    return v + 0.0  # no -0


SAVING_BASIS = (
    "the simple route's energy without its gravity term (rolling, air drag, HVAC; > 0 on any route)"
)
"""What the saving percentage is relative to (it cannot vanish, unlike a net energy near zero)."""


@dataclass(frozen=True)
class Comparison:
    """Grey-box route vs the simple-model route (Table VIII analogue)."""

    greybox: Route
    simple: Route
    simple_at_eco_speeds: Route
    improvement_pct: float

    @property
    def saving_j(self) -> float:
        return self.simple.energy_j - self.greybox.energy_j

    def to_dict(self) -> dict:
        d = self.greybox.to_dict()
        d["simple_route"] = {
            **self.simple.to_dict(),
            "improvement_pct": self.improvement_pct,
            "saving_kj": self.saving_j / 1e3,
            "saving_basis": SAVING_BASIS,
        }
        d["simple_route_at_eco_speeds_energy_j"] = float(self.simple_at_eco_speeds.energy_j)
        return d


def saving_pct(reference: Route, candidate: Route) -> float:
    """Energy saved by ``candidate`` against ``reference``, % of the reference's non-gravity energy.

    The denominator is :data:`SAVING_BASIS`: both routes join the same two
    edges, so their gravity terms cancel in the difference, and the rest
    (rolling, air drag, HVAC) is strictly positive -- a route with a net
    energy near zero (long downhill) no longer turns a few kJ into 85 %.
    """
    basis = reference.non_gravity_energy_j
    if not (np.isfinite(basis) and basis > 0):
        raise InputError(f"reference route has no positive non-gravity energy ({basis})")
    return 100.0 * (reference.energy_j - candidate.energy_j) / basis


def _as_model(model: GreyBoxModel | None) -> GreyBoxModel:
    if model is None:
        from gbe_filters.router.defaults import default_model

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
    environment : :class:`~.environment.Environment` (default: :class:`gbe_filters.model.environment.Environment()`)
    speed_fraction : (lo, hi) -- the speed on an edge is chosen in [lo, hi] x limit
        (the paper's [0.6, 1.0]), lo raised to the model's 5 m/s floor where the limit allows
    allow_extrapolation : accept temperature, mass or wind outside Table IV
        (grades beyond +-4 deg are always used as they are, see :mod:`~gbe_filters.router.elevation`)
    regen : :class:`~gbe_filters.model.regen.RegenLimits` of the vehicle (default: lossless, the paper's model)
    snap_radius_m : largest distance of a :class:`~.places.Place` from its edge
    """

    def __init__(
        self,
        network: Network,
        model: GreyBoxModel | None = None,
        environment: Environment | None = None,
        *,
        speed_fraction: tuple[float, float] = (0.6, 1.0),
        allow_extrapolation: bool = False,
        regen: RegenLimits | None = None,
        snap_radius_m: float = DEFAULT_SNAP_RADIUS_M,
        timing_drift: float = TIMING_DRIFT,
    ) -> None:
        lo, hi = (float(x) for x in speed_fraction)
        if not (0.0 < lo <= hi):
            raise InputError(f"speed_fraction must satisfy 0 < lo <= hi, got {speed_fraction}")
        if regen is not None and not isinstance(regen, RegenLimits):
            raise InputError(f"regen must be a RegenLimits, got {type(regen).__name__}")
        if not snap_radius_m > 0:
            raise InputError(f"snap radius must be > 0 m, got {snap_radius_m}")
        _check_drift(timing_drift)
        if not isinstance(network, Network):
            raise InputError(
                f"network must be a Network (Network.from_sumo(path) reads a SUMO net), got {type(network).__name__}"
            )
        self.timing_drift = float(timing_drift)
        self.network = network
        self.speed_fraction = (lo, hi)
        self.allow_extrapolation = bool(allow_extrapolation)
        self.snap_radius_m = float(snap_radius_m)
        self.model = _as_model(model)
        self._regen_override = regen
        self.regen = regen or self.model.regen
        self.environment = environment or Environment()
        self._check_env(self.environment)
        self.local: LocalField | None = None
        self.costs: EdgeCosts
        self._segments = segment_arrays(network)
        self.reweight()

    # -- state --------------------------------------------------------------
    def _check_env(self, env: Environment) -> None:
        check_environment(
            1.0,
            env.temperature_c,
            env.mass_kg,
            0.0,
            env.wind_speed_ms,
            self.allow_extrapolation,
            self.model.ranges,
        )

    def reweight(self) -> None:
        """Recompute every segment's speed, energy and time (one vectorised pass)."""
        self.costs = edge_costs(
            self.network,
            self.model,
            self.environment,
            self.local,
            self.speed_fraction,
            self.regen,
            self._segments,
            self.drivetrain(),
        )
        kappa = self.costs.kappa
        self._kappa_ref = float(np.median(kappa)) if kappa.size else 0.0
        self._potential = self._kappa_ref * self.network.node_z[self.network.head]
        self._energy_w: tuple[EdgeCosts, np.ndarray] | None = None  # the search's arc weights, on first use

    def energy_weights(self) -> np.ndarray:
        """Non-negative arc weights of the current energies (:func:`.search.reduced_arc_weights`).

        Computed on the first query after a re-weight and kept until the next:
        queries between two re-weights only search.
        """
        if self._energy_w is None or self._energy_w[0] is not self.costs:
            n = self.network.n_edges
            e = self.costs.seg_energy_j
            w = reduced_arc_weights(self.network, e[:n], self._potential, e[n:])
            w.flags.writeable = False
            self._energy_w = (self.costs, w)
        return self._energy_w[1]

    def set_regen(self, regen: RegenLimits | None) -> None:
        """Other regeneration limits than the model's (None: back to the model's link) and re-weight."""
        if regen is not None and not isinstance(regen, RegenLimits):
            raise InputError(f"regen must be a RegenLimits, got {type(regen).__name__}")
        self._regen_override = regen
        self.regen = regen or self.model.regen
        self.reweight()

    def update_model(
        self,
        model_or_theta: GreyBoxModel | ArrayLike | dict,
        cov: ArrayLike | None = None,
        regime: str = "main",
    ) -> None:
        """Swap in new coefficients and re-weight.

        ``model_or_theta`` is a :class:`~gbe_filters.model.greybox.GreyBoxModel`, a 21-vector theta for
        ``regime`` (optionally with its covariance ``cov``), or a dict regime ->
        theta.
        """
        if isinstance(model_or_theta, GreyBoxModel):
            self.model = model_or_theta
            self.regen = self._regen_override or self.model.regen
        elif isinstance(model_or_theta, dict):
            m = self.model
            for r, th in model_or_theta.items():
                m = m.with_theta(r, self._theta(th), None)
            self.model = m
        else:
            if regime not in REGIMES:
                raise InputError(f"unknown regime {regime!r} (use one of {REGIMES})")
            self.model = self.model.with_theta(regime, self._theta(model_or_theta), cov)  # cov checked there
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
        the new conditions apply only to segments whose mid point is within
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
        if isinstance(center, Place):
            return place_xy(self.network, center)
        try:
            x, y = (float(c) for c in center)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            raise InputError(f"center must be an edge id or an (x, y) point, got {center!r}") from None
        return x, y

    # -- places ---------------------------------------------------------------
    def snap(self, place: Place) -> Snap:
        """The edge nearest to ``place`` (within :attr:`snap_radius_m`), see :mod:`.places`."""
        return snap(self.network, place, self.snap_radius_m)

    def _edge(self, e: Endpoint) -> int:
        return self.snap(e).edge if isinstance(e, Place) else self.network.index(e)

    # -- scoring ------------------------------------------------------------
    def _indices(self, edges: Sequence[Edge]) -> np.ndarray:
        idx = np.array([self.network.index(e) for e in edges], dtype=np.int64)
        if idx.size == 0:
            raise InputError("a route needs at least one edge")
        return idx

    def energy_std(self, seg: np.ndarray, speeds: np.ndarray) -> float:
        """Std (J) of a route's energy over its segments: sqrt(sum_r Phi_r^T P_r Phi_r).

        Phi_r sums the L/d_u-scaled regressors of the segments in regime r, each
        times the regen bound's slope (1, the efficiency, or 0 where capped).
        """
        c = self.costs
        w, t, m = c.seg_wind_ms[seg], c.seg_temperature_c[seg], c.mass_kg
        k = c.scale[seg]
        kr = k * c.link_slope(c.model_energy(speeds, seg), speeds, seg)  # the link acts on the road-load part
        tail = is_tail(w, self.model.wind_switch_ms)
        # phi (eq 10 with eq 12) column by column, each times L / d_u: the same numbers as
        # regressor(...) with b_03's m sin(theta) from the grade sine (tested), ~5x faster on a route
        phi = np.empty((seg.size, N_PARAMS))
        phi[:, 0] = k / speeds  # b_-1i T^i: the device terms, not through the link
        for i in range(1, N_DEVICE):
            phi[:, i] = phi[:, i - 1] * t
        mk = m * kr
        phi[:, 6], phi[:, 8], phi[:, 9] = mk, mk * self._segments["grade_sine"][seg], kr
        phi[:, 7] = phi[:, 6] * t
        phi[:, 10] = kr * w
        phi[:, 11] = phi[:, 10] * w
        phi[:, 12] = kr * speeds
        phi[:, 13] = phi[:, 12] * w
        phi[:, 14] = phi[:, 13] * w
        phi[:, 17] = phi[:, 12] * speeds
        phi[:, 15] = m * phi[:, 17]
        phi[:, 16] = phi[:, 15] * t
        phi[:, 18] = phi[:, 17] * w
        phi[:, 19] = phi[:, 18] * w
        phi[:, 20] = np.where(tail, kr * tail_term(speeds + w, c.tail_basis), 0.0)
        law = self.model.vehicle.air_density_law
        if law != "constant":  # the drag's columns at the air's density, as beta_design
            phi[:, list(AIR_COLUMNS)] *= air_density_ratio(t, law)[:, None]
        var = 0.0
        for r, sel in (("main", ~tail), ("tail", tail)):
            if sel.any():
                p = phi[sel].sum(axis=0)
                var += float(p @ self.model.cov[r] @ p)
        return float(np.sqrt(max(var, 0.0)))

    def predictive_std(
        self,
        parameter_std_j: float,
        segment_energy_j: np.ndarray,
        distance_m: float,
        segment_length_m: np.ndarray | None = None,
    ) -> float:
        """Std (J) of the energy a drive of these segments will *measure*: parameters, segment noise, trip structure.

        ``sqrt(parameter_std_j^2 + (r G)^2 (L / D) f + (s G)^2)`` with the model's ``metadata["predictive"]``
        (written by an online model, :meth:`~gbe_filters.filters.online.OnlineModel.predictive_terms`):
        ``r`` the learnt relative noise of one segment of mean length ``L`` about its gross energy over the
        distance ``D`` (G approximated by the sum of the segments' absolute energies), ``f`` the factor by which
        neighbouring segments' noises, correlated as the replay learnt them (``segment_correlation``, lags 1..3;
        :func:`~gbe_filters.filters.noise.correlated_sum_factor` of ``D / L`` segments), add more than independent
        ones, and ``s`` the trip-level structure term learnt from trips predicted ahead
        (one error shared along a whole drive, on the energy each stretch takes or gives back: ``(s G_L)^2``, not
        the net energy, so a route that climbs and descends to near-zero net keeps it; ``G_L`` the sum of the
        absolute energies of consecutive stretches of the learnt segment length -- the model's unit distance where
        none is learnt -- as the replay learnt ``s``: ``segment_length_m`` gives the segments' lengths in the order
        driven, without it each segment is a stretch).  A model without a learnt ``s`` (a
        fitted prior, a file written before the term had a prior, whose 0 it ignores, or a hand-edited file whose
        value is not a number > 0) takes the structure term's
        prior as a replay's first trip does (:func:`~gbe_filters.filters.noise.trip_structure_rel2` of no
        trip: ``sqrt(3) x 5 %``); without a learnt segment noise there is no noise part.
        """
        pred = self.model.metadata.get("predictive")
        pred = pred if isinstance(pred, dict) else {}
        var = parameter_std_j**2
        r = _finite_nonneg(pred.get("segment_noise_rel"))
        length = _finite_nonneg(pred.get("segment_length_m"))
        s = _finite_nonneg(pred.get("trip_structure_rel"))
        if s <= 0.0:  # none learnt (0 in files written before the term had a prior): the prior
            s = math.sqrt(trip_structure_rel2(0, 0.0, 0.0))
        gross = float(np.abs(segment_energy_j).sum())
        stretches = _stretch_gross(segment_energy_j, segment_length_m, length or self.model.unit_distance_m)
        if r > 0 and length > 0 and distance_m > 0:
            got = pred.get("segment_correlation")  # as learnt; a hand edit's values count as 0 .. 0.99
            rho = (
                [min(_finite_nonneg(x), 0.99) for x in got]
                if isinstance(got, list) and len(got) <= SEGMENT_CORRELATION_LAGS
                else []
            )
            f = correlated_sum_factor(rho, distance_m / length)
            var += (r * gross) ** 2 * min(length / distance_m, 1.0) * f
        var += (s * stretches) ** 2
        return float(np.sqrt(var))

    def score(
        self,
        edges: Sequence[Edge] | np.ndarray,
        speeds: ArrayLike | None = None,
        label: str = "",
        internal_speeds: ArrayLike | None = None,
    ) -> Route:
        """Energy, std, time and distance of ``edges`` driven at ``speeds`` (default v*).

        The internal lanes between consecutive edges are driven at
        ``internal_speeds`` (default their v*).
        """
        net, c = self.network, self.costs
        idx = np.asarray(edges, dtype=np.int64) if isinstance(edges, np.ndarray) else self._indices(edges)
        arcs = net.arc_index(idx[:-1], idx[1:]) if idx.size > 1 else np.zeros(0, dtype=np.int64)
        v = self._speeds(speeds, idx.shape, c.speed_ms[idx])
        vi = self._speeds(internal_speeds, arcs.shape, c.seg_speed_ms[net.n_edges + arcs])
        seg = np.concatenate([idx, net.n_edges + arcs])
        vs = np.concatenate([v, vi])
        e = c.energy_at(vs, seg)
        param_std = self.energy_std(seg, vs)
        kin0, kin_arcs = c.route_kinetic(net, idx, arcs, v, vi)  # a lossy drivetrain's speed changes
        e[0] += kin0
        e[idx.size :] += kin_arcs
        length = c.seg_length_m[seg]
        tt = c.time_at(vs, seg)
        k = idx.size
        driven = np.empty(seg.size, dtype=np.int64)  # the order driven: edge, internal lane, edge, ...
        driven[0::2], driven[1::2] = np.arange(k), np.arange(k, seg.size)
        gravity = float((c.kappa[idx] * net.dz[idx]).sum())
        below = c.below_model_speed[seg] | (vs < MODEL_MIN_SPEED_MS * (1 - 1e-12))
        return Route(
            edges=tuple(net.edge_ids[i] for i in idx),
            index=idx,
            speeds_ms=v,
            edge_energy_j=e[:k],
            energy_j=float(e.sum()),
            energy_std_j=self.predictive_std(param_std, e[driven], float(length.sum()), length[driven]),
            parameter_std_j=param_std,
            time_s=float(tt.sum()),
            distance_m=float(length.sum()),
            label=label,
            arcs=arcs,
            internal_speeds_ms=vi,
            internal_energy_j=float(e[k:].sum()),
            internal_time_s=float(tt[k:].sum()),
            internal_distance_m=float(length[k:].sum()),
            non_gravity_energy_j=float(c.model_energy(vs, seg).sum() + c.wait_energy(seg).sum())
            - gravity
            + kin0
            + float(kin_arcs.sum()),
            signal_wait_s=float(c.seg_wait_s[seg].sum()),
            speed_change_energy_j=kin0 + float(kin_arcs.sum()),
            below_model_speed=tuple(net.edge_ids[i] for i in idx[below[:k]]),
            internal_below_model_speed=int(np.count_nonzero(below[k:] & (length[k:] > 0))),
        )

    @staticmethod
    def _speeds(speeds: ArrayLike | None, shape: tuple[int, ...], default: np.ndarray) -> np.ndarray:
        if speeds is None:
            return default
        try:
            v = np.broadcast_to(np.asarray(speeds, dtype=float), shape).copy()
        except (TypeError, ValueError):
            raise InputError(
                f"speeds must be one number or one per edge ({shape[0] if shape else 1}) in m/s"
            ) from None
        if not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise InputError("speeds must be finite and > 0")
        return v

    def drivetrain(self) -> Drivetrain:
        """The split a timed drive's speed changes pass through: the model's vehicle with the router's regen limits."""
        veh, reg = self.model.vehicle, self.regen
        eta_t = float(veh.eta_traction)
        return Drivetrain(
            eta_t,
            reg.efficiency / eta_t,
            float(reg.max_power_w),
            float(reg.cutoff_speed_ms),
            float(veh.rotational_mass_factor),
        )

    def timed(
        self,
        route: Route,
        depart_s: float = 0.0,
        spread_s: float = DEPARTURE_SPREAD_S,
        drift: float | None = None,
    ) -> Route:
        """``route`` driven against the net's traffic-light programs, departing at ``depart_s``.

        The search weights and :meth:`score` book each light's *expected* wait
        (:func:`.signals.expected_wait`); for a known departure time (s on the
        net's simulation clock, SUMO's ``begin`` is 0) the lights' phases are
        known too (:mod:`.signals`, :mod:`.timing`).  The returned route keeps
        the edges, speeds and road-load energies; its time is the drive's,
        ``signal_wait_s`` the waits it meets, and the device (HVAC) energy
        is the device power integrated over the drive instead of ``P L / v``
        plus the expected waits.  :attr:`Route.departure` holds the drive.
        With a lossy drivetrain (:meth:`drivetrain`) every speed change of the
        drive costs what its split loses (:func:`.timing.kinetic_energy_j`):
        the steady-speed model has no kinetic energy, and a real car pays for
        each stop and slow junction.

        A light that turns while the car arrives makes the plan a knife edge
        (a second later the car waits a whole red).  A real drive's arrivals differ from the plan's by
        its departure (``spread_s``) and by a pace error that grows along the drive (``drift`` times the
        time driven; default the router's ``timing_drift``, :data:`TIMING_DRIFT`).  The route is therefore also driven departing ``spread_s``
        and ``D = spread_s + drift * T`` earlier and later (T the planned drive's time; the lights'
        clocks run backwards before 0 for these drives): every light then sees an arrival as far off
        as the last one may be.  A drive counts where a light's outcome changes (the car stops in one
        and not the other, or waits longer or shorter than the shift explains); a light it stops at
        either way only absorbs the shift, which is no change of the trip's time.
        :attr:`Route.departure_range` (a :class:`DepartureRange`) holds the (min, max) time and energy
        over the plan and those drives, ``spread_s`` and ``D`` (None when both are 0), and
        ``knife_edge``: the time moves by more than :data:`KNIFE_EDGE_S` already within ``spread_s`` and
        a :data:`KNIFE_DRIFT` pace error (drives at ``spread_s + KNIFE_DRIFT * T``), a plan likely to
        change even in a simulation that follows it closely.
        """
        t0 = _seconds(depart_s, "depart_s", MAX_DEPART_S)
        spread = _seconds(spread_s, "spread_s", 600.0)
        drift = self.timing_drift if drift is None else _check_drift(drift)
        net, c = self.network, self.costs
        k = route.index.size
        seg = np.empty(2 * k - 1, dtype=np.int64)
        seg[0::2], seg[1::2] = route.index, net.n_edges + route.arcs
        vs = np.empty(seg.size)
        vs[0::2], vs[1::2] = route.speeds_ms, route.internal_speeds_ms
        e_model, e_dev = c.model_energy(vs, seg), c.device_energy(vs, seg)
        road = c.linked(e_model, vs, seg) - e_dev  # as planned
        p_dev = c.seg_beta[seg, 0] / c.unit_distance_m
        train = self.drivetrain()
        length = c.seg_length_m[seg]
        f_road = train.eta_t * np.divide(e_model - e_dev, length, out=np.zeros_like(length), where=length > 0)

        kinetic: dict[float, float] = {}

        def run(t: float) -> tuple[TimedDrive, np.ndarray]:
            td = drive(
                net,
                route.index,
                route.arcs,
                route.speeds_ms,
                route.internal_speeds_ms,
                t,
                device_w=p_dev,
                record=not train.lossless,
            )
            kin = kinetic_energy_j(td, f_road, c.mass_kg, train, seg.size)
            kinetic[t] = float(kin.sum())
            return td, road + td.segment_device_j + kin  # devices over the time spent, speed changes' losses

        td, e = run(t0)
        span = None
        far = spread + float(drift) * td.time_s
        if far > 0:
            near = spread + min(KNIFE_DRIFT, float(drift)) * td.time_s
            times, energies = [td.time_s], [float(e.sum())]
            knife = False
            for off in sorted({-spread, spread, -near, near, -far, far} - {0.0}):
                d, x = run(t0 + off)
                # a light the car stops at either way only absorbs the shift (a longer or shorter wait):
                # the outcome changes where the car stops in one drive and not the other, or waits longer
                # or shorter than the shift explains (it met another phase)
                dw = d.wait_s - td.wait_s
                changed = (d.stopped != td.stopped) | (np.abs(dw) > abs(off) + 1.0)
                if np.any(changed):
                    t_off = d.time_s - float(dw[~changed].sum())
                    times.append(t_off)
                    energies.append(float(x.sum()))
                    knife |= abs(off) <= near * (1 + 1e-12) and abs(t_off - td.time_s) > KNIFE_EDGE_S
            span = DepartureRange(min(times), max(times), min(energies), max(energies), spread, far, knife)
        gravity = float((c.kappa[route.index] * net.dz[route.index]).sum())
        lossless_dev = e_model - e_dev + td.segment_device_j
        assert td.segment_time_s is not None  # drive() always sets it
        return dataclasses.replace(
            route,
            edge_energy_j=e[0::2],
            energy_j=float(e.sum()),
            energy_std_j=self.predictive_std(
                route.parameter_std_j, e, route.distance_m, length
            ),  # of this energy
            time_s=td.time_s,
            internal_energy_j=float(e[1::2].sum()),
            internal_time_s=float(td.segment_time_s[1::2].sum()),
            non_gravity_energy_j=float(lossless_dev.sum()) + kinetic[t0] - gravity,
            signal_wait_s=float(td.wait_s.sum()),
            departure=td,
            departure_range=span,
            speed_change_energy_j=kinetic[t0],
        )

    # -- queries ------------------------------------------------------------
    def _ends(self, origin: Endpoint, destination: Endpoint) -> tuple[int, int]:
        if isinstance(origin, Place) or isinstance(destination, Place):  # snapped together: a route exists
            o = origin if isinstance(origin, Place) else self.network.index(origin)
            d = destination if isinstance(destination, Place) else self.network.index(destination)
            s, t, _ = snap_ends(self.network, o, d, self.snap_radius_m)
            return s, t
        return self.network.index(origin), self.network.index(destination)

    def snap_ends(self, origin: Endpoint, destination: Endpoint) -> tuple[int, int, dict[str, Snap]]:
        """Edge indices of both ends and the snaps of those given as places (:func:`.places.snap_ends`)."""
        o = origin if isinstance(origin, Place) else self.network.index(origin)
        d = destination if isinstance(destination, Place) else self.network.index(destination)
        return snap_ends(self.network, o, d, self.snap_radius_m)

    def _search(self, s: int, t: int, seg_cost: np.ndarray, potential: np.ndarray | None) -> np.ndarray:
        n = self.network.n_edges
        return shortest_path(self.network, seg_cost[:n], s, t, potential, seg_cost[n:])

    def route(self, origin: Endpoint, destination: Endpoint, depart_s: float | None = None) -> Route:
        """Energy-optimal route from ``origin`` to ``destination`` (edges or places; both ends included).

        ``depart_s``: also drive it against the lights for that departure (:meth:`timed`).
        """
        s, t = self._ends(origin, destination)
        path = dijkstra_path(self.network, self.energy_weights(), s, t)
        return self._at(self._eco(path, "greybox"), depart_s)

    def _eco(self, path: np.ndarray, label: str) -> Route:
        """``path`` at its least-energy speeds: v*, or with a lossy drivetrain :meth:`chain_speeds`."""
        chained = self.chain_speeds(path)
        if chained is None:
            return self.score(path, label=label)
        return self.score(path, chained[0], label=label, internal_speeds=chained[1])

    def chain_speeds(
        self, path: np.ndarray, k: int = CHAIN_SPEEDS, mu: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Edge and internal-lane speeds of ``path`` that minimise its energy (+ ``mu`` x its time, J/s) with the
        speed changes counted.

        The per-segment optimum v* ignores what changing speed between segments costs a lossy drivetrain
        (:mod:`.kinetic`), so alternating speeds can cost more than holding one.  Here the speeds are chosen
        together by dynamic programming along the path (Viterbi): on each segment one of ``k`` speeds over
        its [lo, hi] or its per-segment optimum at ``mu``; per arc the internal lane's speed is minimised for
        each pair of edge speeds (its steady energy plus :func:`~gbe_filters.router.kinetic.arc_kinetic_j`),
        with the start from rest and the stop at the end.  The per-segment speeds are among the candidates,
        so the result never costs more than they do.  None for a lossless drivetrain (the per-segment speeds
        are then optimal) or a one-edge path.
        """
        from gbe_filters.router.kinetic import arc_kinetic_j, end_kinetic_j, start_kinetic_j

        net, c = self.network, self.costs
        idx = np.asarray(path, dtype=np.int64)
        if c.train is None or idx.size < 2:
            return None
        n = net.n_edges
        arcs = net.arc_index(idx[:-1], idx[1:])
        lanes = n + arcs

        mu = float(mu)
        own = c.priced(mu, np.concatenate([idx, lanes]))[0]  # each segment's own optimum at this price

        def grid(seg: np.ndarray, v_own: np.ndarray) -> np.ndarray:
            lo, hi = c.seg_lo_ms[seg], c.seg_hi_ms[seg]
            g = lo[:, None] + np.linspace(0.0, 1.0, k)[None, :] * (hi - lo)[:, None]
            return np.concatenate([g, v_own[:, None]], axis=1)

        def objective(v: np.ndarray, seg: np.ndarray) -> np.ndarray:  # energy + mu x time per candidate
            rows = np.repeat(seg, v.shape[1])
            out = c.energy_at(v.ravel(), rows)
            if mu:
                out = out + mu * c.time_at(v.ravel(), rows)
            return out.reshape(v.shape)

        ve, vl = grid(idx, own[: idx.size]), grid(lanes, own[idx.size :])
        ce, cl = objective(ve, idx), objective(vl, lanes)
        j = cast(dict, c.junctions)
        train, mass = c.train, c.mass_kg
        cost = ce[0] + np.array([start_kinetic_j(train, mass, float(v)) for v in ve[0]])
        back_edge, back_lane = [], []
        for a in range(arcs.size):  # cost[va] -> over (va, vi, vb): + lane energy + speed changes
            va, vi, vb = ve[a][:, None, None], vl[a][None, :, None], ve[a + 1][None, None, :]
            kin = arc_kinetic_j(
                train,
                mass,
                va,
                vi,
                vb,
                j["p_stop"][arcs[a]],
                j["slow_to"][arcs[a]],
                net.length_m[idx[a]],
                net.length_m[idx[a + 1]],
            )
            tot = cost[:, None, None] + cl[a][None, :, None] + kin  # (va, vi, vb)
            best_i = np.argmin(tot, axis=1)  # the lane's best speed for each (va, vb)
            via = np.take_along_axis(tot, best_i[:, None, :], axis=1)[:, 0, :]
            best_a = np.argmin(via, axis=0)
            cost = via[best_a, np.arange(via.shape[1])] + ce[a + 1]
            back_edge.append(best_a)
            back_lane.append(best_i[best_a, np.arange(via.shape[1])])
        cost = cost + np.array([end_kinetic_j(train, mass, float(v)) for v in ve[-1]])
        if not np.all(np.isfinite(cost)):
            return None
        b = int(np.argmin(cost))
        ie, il = np.zeros(idx.size, dtype=np.int64), np.zeros(arcs.size, dtype=np.int64)
        ie[-1] = b
        for a in range(arcs.size - 1, -1, -1):
            il[a] = back_lane[a][ie[a + 1]]
            ie[a] = back_edge[a][ie[a + 1]]
        r = np.arange(idx.size)
        return ve[r, ie], vl[np.arange(arcs.size), il]

    def path_speeds(self, path: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Edge speeds, internal-lane speeds and time of ``path`` at time price ``mu``: the per-segment optimum
        (:meth:`priced_speeds`), or with a lossy drivetrain the speeds chosen together (:meth:`chain_speeds`)."""
        chained = self.chain_speeds(path, mu=mu)
        if chained is None:
            return self.priced_speeds(path, mu)
        n = self.network.n_edges
        arcs = self.network.arc_index(path[:-1], path[1:]) if path.size > 1 else np.zeros(0, dtype=np.int64)
        seg = np.concatenate([path, n + arcs])
        return chained[0], chained[1], float(self.costs.time_at(np.concatenate(chained), seg).sum())

    def _at(self, route: Route, depart_s: float | None) -> Route:
        return route if depart_s is None else self.timed(route, depart_s)

    @property
    def segment_limits_ms(self) -> np.ndarray:
        """Speed limit (m/s) of every segment: the edges, then the arcs (connections)."""
        return self._segments["limit"]

    def fastest_segment_times(self) -> np.ndarray:
        """Time (s) to drive each segment (edges, then arcs) at ``hi`` x its limit, waits included."""
        return self.costs.seg_length_m / self.costs.seg_hi_ms + self.costs.seg_wait_s

    def fastest_path(self, origin: Endpoint, destination: Endpoint) -> np.ndarray:
        """Edge indices of the fastest route at ``hi`` x speed limit (internal lanes included)."""
        s, t = self._ends(origin, destination)
        return self._search(s, t, self.fastest_segment_times(), None)

    def path_time(self, path: np.ndarray, seg_time: np.ndarray) -> float:
        """Time of a path from per-segment times (edges and the internal lanes between them)."""
        n = self.network.n_edges
        arcs = self.network.arc_index(path[:-1], path[1:]) if path.size > 1 else np.zeros(0, dtype=np.int64)
        return float(seg_time[path].sum() + seg_time[n + arcs].sum())

    def fastest_time(self, origin: Endpoint, destination: Endpoint) -> float:
        """Shortest possible travel time (s), every segment at ``hi`` x its speed limit."""
        path = self.fastest_path(origin, destination)
        return self.path_time(path, self.fastest_segment_times())

    def limit_speeds(self, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Speed limits of a path's edges and of the internal lanes between them."""
        net = self.network
        arcs = net.arc_index(path[:-1], path[1:]) if path.size > 1 else np.zeros(0, dtype=np.int64)
        return net.speed_limit_ms[path], net.arcs.speed_limit_ms[arcs]

    def simple_path(self, s: int, t: int, mode: str = "eq21", mu: float = 0.0) -> np.ndarray:
        """Route of the simple model (edge indices): eq (21) energy + ``mu`` x time at the limits, or fastest."""
        if mode == "eq21":
            m = self.environment.mass_kg
            edge, arc = simple_costs(self.network, m)
            if mu:
                net = self.network
                edge = edge + mu * net.length_m / net.speed_limit_ms
                arc = arc + mu * (net.arcs.length_m / net.arcs.speed_limit_ms + net.arcs.signal_wait_s)
            return shortest_path(
                self.network, edge, s, t, m * G * self.network.node_z[self.network.head], arc
            )
        if mode == "fastest":
            n = self.network.n_edges
            seg_t = self.costs.seg_length_m / self._segments["limit"] + self.costs.seg_wait_s
            return shortest_path(self.network, seg_t[:n], s, t, None, seg_t[n:])
        raise InputError(f"unknown simple-route mode {mode!r} (use 'eq21' or 'fastest')")

    def simple_route(
        self, origin: Endpoint, destination: Endpoint, mode: str = "eq21", depart_s: float | None = None
    ) -> Route:
        """Route a vehicle with the simple model would take, driven at the speed limits.

        ``mode="eq21"``: minimise the eq (21) energy at the limits (no wind, no
        HVAC, fixed rolling coefficient); ``mode="fastest"``: minimise time.
        Scored by the grey-box model at the limit speeds (``depart_s``: for that departure, :meth:`timed`).
        """
        s, t = self._ends(origin, destination)
        path = self.simple_path(s, t, mode)
        v, vi = self.limit_speeds(path)
        return self._at(self.score(path, v, label=f"simple-{mode}", internal_speeds=vi), depart_s)

    def compare(
        self, origin: Endpoint, destination: Endpoint, mode: str = "eq21", depart_s: float | None = None
    ) -> Comparison:
        """Grey-box route vs simple-model route, both scored by the grey-box model (Table VIII).

        ``depart_s``: all three routes driven against the lights for that departure (:meth:`timed`).
        """
        gb = self.route(origin, destination, depart_s)
        simple = self.simple_route(origin, destination, mode, depart_s)
        eco = self._at(self._eco(simple.index, "simple-route-eco-speeds"), depart_s)
        return Comparison(gb, simple, eco, saving_pct(simple, gb))

    def route_with_budget(
        self, origin: Endpoint, destination: Endpoint, budget_s: float, **kwargs
    ) -> _budget.BudgetResult:
        """Minimum energy subject to time <= ``budget_s`` (route and speeds together), see :mod:`.budget`."""
        s, t = self._ends(origin, destination)
        return _budget.solve_budget(self, s, t, float(budget_s), **kwargs)

    def simple_route_with_budget(
        self, origin: Endpoint, destination: Endpoint, budget_s: float, mode: str = "eq21"
    ) -> _budget.SimpleBudgetRoute:
        """The simple model's best route (at the limits) that meets ``budget_s``, see :mod:`.budget`."""
        s, t = self._ends(origin, destination)
        return _budget.simple_with_budget(self, s, t, float(budget_s), mode)

    def pareto_front(
        self, origin: Endpoint, destination: Endpoint, n_points: int = 25
    ) -> list[_budget.ParetoPoint]:
        """Energy-time trade-off (supported Pareto points), see :mod:`.budget`; ``n_points``: a whole number >= 1."""
        n = count(n_points, "n_points")  # the sweep's time prices
        s, t = self._ends(origin, destination)
        return _budget.pareto_front(self, s, t, n)

    # -- used by .budget ------------------------------------------------------
    def priced_path(self, s: int, t: int, mu: float) -> tuple[np.ndarray, float]:
        """Route minimising energy + mu * time with per-segment speeds re-optimised for mu.

        Returns the edge indices and the minimum Lagrangian value (J).
        """
        v, e, tt = self.costs.priced(mu)
        lag = e + mu * tt
        path = self._search(s, t, lag, self._potential)
        n = self.network.n_edges
        arcs = self.network.arc_index(path[:-1], path[1:]) if path.size > 1 else np.zeros(0, dtype=np.int64)
        ends = self.costs.end_kinetic(float(v[path[0]]), float(v[path[-1]]))  # start and stop: fixed ends
        return path, float(lag[path].sum() + lag[n + arcs].sum()) + ends

    def priced_speeds(self, path: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Edge speeds, internal-lane speeds and time of ``path`` at time price ``mu``."""
        n = self.network.n_edges
        arcs = self.network.arc_index(path[:-1], path[1:]) if path.size > 1 else np.zeros(0, dtype=np.int64)
        seg = np.concatenate([path, n + arcs])
        v, _, tt = self.costs.priced(mu, seg)
        return v[: path.size], v[path.size :], float(tt.sum())
