"""Segment weights from the current grey-box coefficients, all segments in one vectorised call.

A *segment* is an edge or the internal junction lane(s) of an arc (see
:mod:`.network`); the cost arrays hold the ``n`` edges first, then the ``m``
arcs.  For a segment of length L with temperature T, headwind w (see
:mod:`~gbe_filters.router.environment`), grade sine s = dz / L (see :mod:`~gbe_filters.router.elevation`; 0 on
internal lanes) and the vehicle mass m, the coefficients
``beta = [b_-1, b_0, b_1, b_2, b_3]`` come from eq (12), the speed v* from
:mod:`.speed` over ``[lo, hi]`` and

    energy = E(v*) * L / d_u   (eq 10 scaled from the unit distance),
    time   = L / v*,

then bounded by the vehicle's :class:`~gbe_filters.model.regen.RegenLimits` (no free downhill).
With a lossy drivetrain each arc also carries the expected energy its speed
changes lose (:mod:`.kinetic`, at v*; ``seg_kinetic_j``), and a route scored
at other speeds gets its own (:meth:`EdgeCosts.route_kinetic`).
An arc through a traffic light adds its expected signal wait ``w_s`` (see
:mod:`.network`) to its time and ``(b_-1 / d_u) w_s`` to its energy: ``b_-1 / d_u``
is the model's HVAC power (eq 10: its energy over L at v is
``(b_-1 / d_u) L / v``), the one load that runs while the car stands.

Speed range: ``[lo_frac, hi_frac] x limit``, with ``lo`` raised to the model's
validity floor (Table IV, 5 m/s) where the limit allows it; segments whose
limit is below the floor are driven at their limit and *marked*
(:attr:`EdgeCosts.below_model_speed`).

The gravity part of an edge's energy is ``m b_03 s L / d_u = kappa dz`` with
``kappa = m b_03 / d_u`` (J per metre of rise) -- the handle for the exact
potentials of :mod:`.search`.  The "simple model" of eq (21) (fixed rolling
coefficient, no HVAC, no wind) gives the comparison weights of
:func:`simple_costs`, at the speed limit.

Eq (12) is evaluated here term by term (:func:`coefficients`) rather than
through the (5, 21) design of :func:`gbe_filters.model.greybox.beta_design`: the
same numbers (tested), about 6x faster on 10k segments, which is most of a
re-weight (``benchmarks/bench_router.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from gbe_filters.model.greybox import GreyBoxModel, is_tail
from gbe_filters.model.inputs import SPEED_RANGE_MS
from gbe_filters.model.physics import (
    PAPER_VEHICLE,
    SIMPLE_ROLLING_COEFF,
    G,
    VehicleParams,
    air_density_ratio,
    simple_energy,
)
from gbe_filters.model.regen import RegenLimits
from gbe_filters.router.environment import Environment, LocalField, edge_conditions
from gbe_filters.router.kinetic import arc_kinetic_j, end_kinetic_j, junction_arrays, start_kinetic_j
from gbe_filters.router.network import Network
from gbe_filters.router.speed import optimal_speed, unit_energy
from gbe_filters.router.timing import Drivetrain

B03 = 8
"""Index of b_03 (the grade coefficient) in the 21-vector theta."""

MODEL_MIN_SPEED_MS = SPEED_RANGE_MS[0]
"""Lowest speed of the model's validity (Table IV)."""


def coefficients(model: GreyBoxModel, temperature: np.ndarray, mass: float, wind: np.ndarray) -> np.ndarray:
    """``[b_-1, b_0 (no grade), b_1, b_2, b_3]`` per segment, eq (12), shape (k, 5).

    Equal to ``model.coefficients(temperature, mass, 0, wind)``.
    """
    tail = is_tail(wind, model.wind_switch_ms)
    th = (
        np.where(tail[:, None], model.theta["tail"], model.theta["main"])
        if tail.any()
        else model.theta["main"]
    )
    t = np.broadcast_to(np.asarray(temperature, dtype=float), wind.shape)
    w2 = wind * wind
    out = np.empty(wind.shape + (5,))
    if th.ndim == 1:
        th = th[None, :]
    out[:, 0] = th[:, 0] + t * (th[:, 1] + t * (th[:, 2] + t * (th[:, 3] + t * (th[:, 4] + t * th[:, 5]))))
    law = model.vehicle.air_density_law
    r = 1.0 if law == "constant" else air_density_ratio(t, law)  # the aerodynamic columns' factor
    out[:, 1] = mass * (th[:, 6] + th[:, 7] * t) + th[:, 9] + r * (th[:, 10] * wind + th[:, 11] * w2)
    out[:, 2] = th[:, 12] + r * (th[:, 13] * wind + th[:, 14] * w2)
    out[:, 3] = mass * (th[:, 15] + th[:, 16] * t) + r * (th[:, 17] + th[:, 18] * wind + th[:, 19] * w2)
    out[:, 4] = np.where(tail, r * th[:, 20], 0.0)
    return out


class _View:
    """Read-only view of a segment array: its first ``n_edges`` entries (edges) or the rest (arcs)."""

    def __init__(self, name: str, arcs: bool = False) -> None:
        self.name, self.arcs = name, arcs

    def __get__(self, obj, owner=None) -> np.ndarray:
        a = getattr(obj, self.name)
        return a[obj.n_edges :] if self.arcs else a[: obj.n_edges]


@dataclass
class EdgeCosts:
    """Per-segment model inputs and weights: arrays of shape (n + m,), edges then arcs.

    The edge views (``energy_j``, ``speed_ms`` ...) are the first ``n_edges``
    entries; ``arc_energy_j`` and ``arc_time_s`` the internal lanes of each arc.
    """

    n_edges: int
    seg_temperature_c: np.ndarray
    seg_wind_ms: np.ndarray
    mass_kg: float
    seg_beta: np.ndarray  # (n + m, 5)
    seg_lo_ms: np.ndarray
    seg_hi_ms: np.ndarray
    scale: np.ndarray  # L / d_u
    seg_length_m: np.ndarray
    unit_distance_m: float
    seg_kappa: np.ndarray  # J per m of rise
    seg_speed_ms: np.ndarray
    seg_energy_j: np.ndarray  # bounded by ``regen``
    seg_time_s: np.ndarray
    below_model_speed: np.ndarray  # bool, limit below the model's floor
    seg_wait_s: np.ndarray  # expected signal wait (arcs through traffic lights)
    regen: RegenLimits
    tail_basis: str = "cubic"
    train: Drivetrain | None = (
        None  # the drivetrain whose speed-change losses the arcs carry (None: lossless)
    )
    seg_kinetic_j: np.ndarray | None = (
        None  # expected speed-change energy per segment at v* (:mod:`.kinetic`)
    )
    junctions: dict | None = None  # per arc p_stop / slow_to (:func:`.kinetic.junction_arrays`)

    # -- edge / arc views ------------------------------------------------------
    energy_j = _View("seg_energy_j")
    speed_ms = _View("seg_speed_ms")
    time_s = _View("seg_time_s")
    wind_ms = _View("seg_wind_ms")
    temperature_c = _View("seg_temperature_c")
    kappa = _View("seg_kappa")
    beta = _View("seg_beta")
    lo_ms = _View("seg_lo_ms")
    hi_ms = _View("seg_hi_ms")
    arc_energy_j = _View("seg_energy_j", arcs=True)
    arc_time_s = _View("seg_time_s", arcs=True)

    # -- evaluation ------------------------------------------------------------
    def model_energy(self, v: np.ndarray, idx: np.ndarray | slice) -> np.ndarray:
        """Lossless grey-box energy (J) of segments ``idx`` at speeds ``v``."""
        return unit_energy(self.seg_beta[idx], v, self.seg_wind_ms[idx], self.tail_basis) * self.scale[idx]

    def wait_energy(self, idx: np.ndarray | slice) -> np.ndarray:
        """HVAC energy (J) of the expected signal waits of segments ``idx``."""
        return self.seg_beta[idx, 0] / self.unit_distance_m * self.seg_wait_s[idx]

    def time_at(self, v: np.ndarray, idx: np.ndarray | slice) -> np.ndarray:
        """Time (s) of segments ``idx`` at speeds ``v``, signal waits included."""
        return self.seg_length_m[idx] / v + self.seg_wait_s[idx]

    def device_energy(self, v: np.ndarray, idx: np.ndarray | slice) -> np.ndarray:
        """Device (HVAC, auxiliary) energy (J) of segments ``idx`` at speeds ``v``: ``b_-1 / v`` over ``L / d_u``."""
        return self.seg_beta[idx, 0] / v * self.scale[idx]

    def linked(self, e_model: np.ndarray, v: np.ndarray, idx: np.ndarray | slice) -> np.ndarray:
        """Battery energy of model energies: devices plus the road-load part through the regeneration link."""
        if self.regen.lossless:
            return e_model
        dev = self.device_energy(v, idx)
        return dev + self.regen.bound(e_model - dev, self.seg_length_m[idx] / v, v)

    def link_slope(self, e_model: np.ndarray, v: np.ndarray, idx: np.ndarray | slice) -> np.ndarray:
        """d(battery energy) / d(road-load energy) of segments ``idx``: 1, the link's efficiency, or 0."""
        dev = self.device_energy(v, idx)
        return self.regen.slope(e_model - dev, self.seg_length_m[idx] / v, v)

    def route_kinetic(
        self, network: Network, edges: np.ndarray, arcs: np.ndarray, v: np.ndarray, vi: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """Expected speed-change energy of a route at its speeds: (start from rest, per arc), J (:mod:`.kinetic`)."""
        if self.train is None:
            return 0.0, np.zeros(arcs.shape)
        j = cast(dict, self.junctions)  # edge_costs() sets it with train
        per_arc = arc_kinetic_j(
            self.train,
            self.mass_kg,
            v[:-1],
            vi,
            v[1:],
            j["p_stop"][arcs],
            j["slow_to"][arcs],
            network.length_m[edges[:-1]],
            network.length_m[edges[1:]],
        )
        return self.end_kinetic(float(v[0]), float(v[-1])), per_arc

    def end_kinetic(self, v_first: float, v_last: float) -> float:
        """Speed-change energy of a route's start from rest and stop at its end (J; 0 when lossless)."""
        if self.train is None:
            return 0.0
        return start_kinetic_j(self.train, self.mass_kg, v_first) + end_kinetic_j(
            self.train, self.mass_kg, v_last
        )

    def energy_at(self, v: np.ndarray, idx: np.ndarray | slice) -> np.ndarray:
        """Battery energy (J) of segments ``idx`` at speeds ``v`` (model energy, regeneration link, waits)."""
        return self.linked(self.model_energy(v, idx), v, idx) + self.wait_energy(idx)

    def priced(self, mu: float, idx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Speeds, energies and times minimising energy + mu * time per segment (all or ``idx``)."""
        if mu == 0.0 and idx is None:
            return self.seg_speed_ms, self.seg_energy_j, self.seg_time_s
        sl = slice(None) if idx is None else idx
        return self._solve(sl, mu)

    def _solve(self, sl, mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        beta, w, lo, hi = self.seg_beta[sl], self.seg_wind_ms[sl], self.seg_lo_ms[sl], self.seg_hi_ms[sl]
        v = optimal_speed(beta, w, lo, hi, mu * self.unit_distance_m, self.tail_basis)
        length = self.seg_length_m[sl]
        e_model = unit_energy(beta, v, w, self.tail_basis) * self.scale[sl]
        e = self.linked(e_model, v, sl)
        if not self.regen.lossless:  # the battery's best speed where the link bends the energy curve
            moved = self._linked_rows(sl, e_model - self.device_energy(v, sl), length, v)
            if moved.size:
                v, e = v.copy(), e.copy()
                v[moved], e[moved] = self._grid_best(sl, moved, v[moved], mu)
        kin = 0.0 if self.seg_kinetic_j is None else self.seg_kinetic_j[sl]  # at v*, fixed under a time price
        return v, e + self.wait_energy(sl) + kin, length / v + self.seg_wait_s[sl]

    def _linked_rows(self, sl, road: np.ndarray, length: np.ndarray, v: np.ndarray, k: int = 9) -> np.ndarray:
        """Rows of ``sl`` whose battery energy is not the lossless curve near v*: a negative road-load
        energy at v* or at any of ``k`` speeds over [lo, hi] (the link's efficiency, power cap or cut-off
        then weighs it), so that the lossless v* need not be the battery's best speed."""
        neg = road < 0.0
        sel = np.arange(self.seg_length_m.shape[0])[sl]
        frac = np.linspace(0.0, 1.0, k)[None, :]
        lo, hi = self.seg_lo_ms[sel, None], self.seg_hi_ms[sel, None]
        cand = lo + frac * (hi - lo)
        em = unit_energy(self.seg_beta[sel][:, None, :], cand, self.seg_wind_ms[sel, None], self.tail_basis)
        dev = self.seg_beta[sel, 0][:, None] / cand
        neg |= np.any(em - dev < 0.0, axis=1)
        return np.flatnonzero(neg)

    def _battery(self, sel: np.ndarray, cand: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray]:
        """Battery energy (regeneration bounded) and energy + mu * time of segments ``sel`` at speeds ``cand``."""
        em = unit_energy(self.seg_beta[sel][:, None, :], cand, self.seg_wind_ms[sel, None], self.tail_basis)
        em = em * self.scale[sel, None]
        tt = self.seg_length_m[sel, None] / cand
        dev = self.seg_beta[sel, 0][:, None] / cand * self.scale[sel, None]
        eb = dev + self.regen.bound(em - dev, tt, cand)
        return eb, eb + mu * tt

    def _grid_best(self, sl, rows: np.ndarray, v0: np.ndarray, mu: float, k: int = 65, iters: int = 40):
        """Speed minimising battery energy + mu * time over [lo, hi]: the best of v0 and ``k`` grid speeds,
        refined by a golden-section search between the best grid speed's neighbours (kept only where it
        improves: the curve may bend at the link's kinks)."""
        sel = np.arange(self.seg_length_m.shape[0])[sl][rows]
        lo, hi = self.seg_lo_ms[sel], self.seg_hi_ms[sel]
        frac = np.linspace(0.0, 1.0, k)[None, :]
        grid = lo[:, None] + frac * (hi - lo)[:, None]
        cand = np.concatenate([v0[:, None], grid], axis=1)
        eb, obj = self._battery(sel, cand, mu)
        j = np.argmin(obj, axis=1)
        r = np.arange(sel.size)
        best_v, best_e, best_o = cand[r, j], eb[r, j], obj[r, j]
        g = np.argmin(obj[:, 1:], axis=1)  # best grid point: bracket with its neighbours
        a = grid[r, np.maximum(g - 1, 0)]
        b = grid[r, np.minimum(g + 1, k - 1)]
        phi = (np.sqrt(5.0) - 1.0) / 2.0
        for _ in range(iters):
            c, d = b - phi * (b - a), a + phi * (b - a)
            _, oc = self._battery(sel, c[:, None], mu)
            _, od = self._battery(sel, d[:, None], mu)
            left = oc[:, 0] <= od[:, 0]
            b, a = np.where(left, d, b), np.where(left, a, c)
        vr = (a + b) / 2.0
        er, orf = self._battery(sel, vr[:, None], mu)
        better = orf[:, 0] < best_o
        return np.where(better, vr, best_v), np.where(better, er[:, 0], best_e)


def segment_arrays(network: Network) -> dict[str, np.ndarray]:
    """Edges then arcs: length, limit, tangent, mid point, grade sine (0 on internal lanes)."""
    a = network.arcs
    return {
        "length": np.concatenate([network.length_m, a.length_m]),
        "limit": np.concatenate([network.speed_limit_ms, a.speed_limit_ms]),
        "direction": np.concatenate([network.direction, a.direction]),
        "midpoint": np.concatenate([network.midpoint_xy, a.midpoint_xy]),
        "grade_sine": np.concatenate([network.grade_sine, np.zeros(network.n_connections)]),
        "wait": np.concatenate([np.zeros(network.n_edges), network.arcs.signal_wait_s]),
    }


def edge_costs(
    network: Network,
    model: GreyBoxModel,
    env: Environment,
    local: LocalField | None = None,
    speed_fraction: tuple[float, float] = (0.6, 1.0),
    regen: RegenLimits | None = None,
    segments: dict[str, Any] | None = None,  # arrays, and the per-arc junction arrays once built
    train: Drivetrain | None = None,
) -> EdgeCosts:
    """Re-weight every segment for ``model`` and the environment (one vectorised pass).

    ``train``: a lossy drivetrain's expected speed-change energy is added to the arcs (:mod:`.kinetic`).
    """
    seg: dict[str, Any] = segments if segments is not None else segment_arrays(network)
    regen = regen or RegenLimits()
    temp, wind = edge_conditions(seg["direction"], seg["midpoint"], env, local)
    beta = coefficients(model, temp, env.mass_kg, wind)
    limit = seg["limit"]
    hi = speed_fraction[1] * limit
    below = limit < MODEL_MIN_SPEED_MS
    lo = np.minimum(np.maximum(speed_fraction[0] * limit, MODEL_MIN_SPEED_MS), hi)
    lo = np.where(below, np.minimum(limit, hi), lo)
    tb = getattr(model, "tail_basis", "cubic")
    scale = seg["length"] / model.unit_distance_m
    b03 = np.where(is_tail(wind, model.wind_switch_ms), model.theta["tail"][B03], model.theta["main"][B03])
    beta[:, 1] += env.mass_kg * b03 * seg["grade_sine"]  # b_0's m b_03 sin(theta), eq (12)
    veh = model.vehicle
    if veh.device is not None:
        # a device law (HVAC in T and v, beside the sub-parameters): folded into b_-1 as the constant power
        # at each segment's top speed -- its change within the segment's speed band is not searched over
        beta[:, 0] += model.unit_distance_m * (veh.aux_w + veh.device.power(temp, np.maximum(hi, 0.1)))
    c = EdgeCosts(
        n_edges=network.n_edges,
        seg_temperature_c=temp,
        seg_wind_ms=wind,
        mass_kg=env.mass_kg,
        seg_beta=beta,
        seg_lo_ms=lo,
        seg_hi_ms=hi,
        scale=scale,
        seg_length_m=seg["length"],
        unit_distance_m=model.unit_distance_m,
        seg_kappa=env.mass_kg * b03 / model.unit_distance_m,
        seg_speed_ms=lo,
        seg_energy_j=lo,
        seg_time_s=lo,
        below_model_speed=below,
        seg_wait_s=seg["wait"],
        regen=regen,
        tail_basis=tb,
    )
    c.seg_speed_ms, c.seg_energy_j, c.seg_time_s = c._solve(slice(None), 0.0)
    if train is not None and not train.lossless:  # a lossy drivetrain pays for speed changes (.kinetic)
        if "junctions" not in seg:  # static per network: kept in the router's segment arrays
            seg["junctions"] = junction_arrays(network)
        c.train, c.junctions = train, seg["junctions"]
        n, v = network.n_edges, c.seg_speed_ms
        kin = np.zeros_like(v)
        tail, head = network.arc_tail, network.succ_indices
        kin[n:] = arc_kinetic_j(
            train,
            env.mass_kg,
            v[tail],
            v[n:],
            v[head],
            c.junctions["p_stop"],
            c.junctions["slow_to"],
            network.length_m[tail],
            network.length_m[head],
        )
        c.seg_kinetic_j = kin
        c.seg_energy_j = c.seg_energy_j + kin
    return c


def simple_costs(
    network: Network,
    mass_kg: float,
    params: VehicleParams = PAPER_VEHICLE,
    rolling_coeff: float = SIMPLE_ROLLING_COEFF,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq (21) energy (J) of every edge and every arc's internal lanes at their speed limits.

    No wind, no HVAC, fixed f_r.  The gravity part of an edge is ``m g dz``
    (potential coefficient ``m g``); internal lanes have none.
    """
    flat = simple_energy(
        network.speed_limit_ms, mass_kg, 0.0, params, rolling_coeff, distance=network.length_m
    )
    a = network.arcs
    arc = simple_energy(a.speed_limit_ms, mass_kg, 0.0, params, rolling_coeff, distance=a.length_m)
    return flat + mass_kg * G * network.dz, arc  # cos(theta) ~ 1 as in the grey-box
