"""A route driven against the traffic lights' clocks: waits, stops and time for one departure.

:func:`drive` moves one car along a route's segments (edges and their
internal junction lanes, :mod:`.network`) in steps of ``dt``, the way SUMO's
Krauss car (no driver imperfection) drives it without other traffic:

* on entering a segment its maximum speed becomes the segment's planned
  speed (as ``vehicle.setMaxSpeed`` in the closed loop, :mod:`gbe_filters.replay.closedloop`);
* it accelerates at ``accel`` (SUMO's passenger car: 2.6 m/s^2) and brakes at up to ``decel``
  (4.5 m/s^2) to meet a lower lane limit ahead (``v <= sqrt(u^2 + 2 b d)``),
  a light it must stop at (``v <= sqrt(2 b d)`` to the stop line) and the
  route's end (arrival at rest);
* a light stops it when its link is red or red-yellow, or yellow while the
  car can still stop at ``decel``; an actuated light holds its green for the
  car when it passes the detector (:class:`~.signals.SignalClock`);
* it departs at rest from its length (5 m) into the first edge, as SUMO
  inserts a car at ``departPos="base"``.

The result (:class:`TimedDrive`) gives per light on the route the arrival
time, the wait (time below 0.1 m/s in front of it) and whether the car stopped,
and the whole drive's time against the cruise time ``sum L / v``.  The router
turns it into a route's time and energy for that departure
(:meth:`~.router.Router.timed`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gbe_filters.errors import InputError, RouterError
from gbe_filters.router.network import Network
from gbe_filters.router.signals import GREEN, START_ACCEL_MS2, STOP_DECEL_MS2, SignalClock

MAX_DEPART_S = 7 * 86400.0
"""Latest departure a drive accepts (s on the net's clock): a week."""

CAR_LENGTH_M = 5.0
"""SUMO's default passenger-car length (its departure position, ``departPos="base"``)."""

STOP_GAP_M = 1.0
"""How far before the stop line a car stops at a red light (SUMO's ``jmStoplineGap``)."""

STOPPED_MS = 0.1
"""Speed below which the car counts as waiting (SUMO's halting threshold)."""

QUEUE_M = 50.0
"""A car halted this close before a light is waiting for it."""

FOE_VISIBILITY_M = 4.5
"""SUMO's default ``visibility`` of a connection: how far before a minor link a car sees its foes."""

MINOR_STATES = frozenset("mg=Zos")
"""Link states without priority: the car approaches able to stop until it sees the foes (at a light a
green ``s`` arrow counts as one, a stop of its own is not modelled)."""

STOP_STATES = frozenset("sw")
"""Stop-sign link states: the car halts at the line once."""


def minor_link_speed(decel: float = STOP_DECEL_MS2, step_s: float = 0.2) -> float:
    """Speed (m/s) at which the car reaches the point where it sees a minor link's foes (see :func:`drive`)."""
    bs = 0.5 * decel * step_s
    return math.sqrt(bs * bs + 2.0 * decel * FOE_VISIBILITY_M) - bs


@dataclass(frozen=True)
class TimedDrive:
    """One departure's drive of a route (see module docstring).

    Per light on the route (arrays in route order): ``light_arcs`` (arc
    index), ``arrive_s`` (the car's first time within 1 m of the stop line
    or past it), ``wait_s`` and ``stopped``.
    """

    depart_s: float
    time_s: float
    cruise_time_s: float
    distance_m: float
    light_arcs: np.ndarray
    arrive_s: np.ndarray
    wait_s: np.ndarray
    stopped: np.ndarray
    device_energy_j: float = float("nan")
    profile: np.ndarray | None = None  # (steps, 3): t, position along the route, speed (``record=True``)
    light_ids: tuple[str, ...] = ()
    segment_time_s: np.ndarray | None = None  # per segment (e0, i0, e1, ...): time the car spent on it
    segment_device_j: np.ndarray | None = None  # per segment: device energy drawn on it (with ``device_w``)
    segment_start_m: np.ndarray | None = None  # per segment: where it starts along the route

    @property
    def delay_s(self) -> float:
        """Time beyond cruising every segment at its planned speed: stops, waits, speed changes."""
        return self.time_s - self.cruise_time_s

    def to_dict(self) -> dict:
        return {
            "depart_s": self.depart_s,
            "time_s": self.time_s,
            "cruise_time_s": self.cruise_time_s,
            "delay_s": self.delay_s,
            "signal_wait_s": float(self.wait_s.sum()),
            "stops": int(np.count_nonzero(self.stopped)),
            "lights": [
                {"tls": tls, "arrive_s": round(float(a), 2), "wait_s": round(float(w), 2), "stopped": bool(s)}
                for tls, a, w, s in zip(self.light_ids, self.arrive_s, self.wait_s, self.stopped, strict=True)
            ],
        }


def drive(
    network: Network,
    edges: np.ndarray,
    arcs: np.ndarray,
    speeds_ms: np.ndarray,
    internal_speeds_ms: np.ndarray,
    depart_s: float = 0.0,
    *,
    clock: SignalClock | None = None,
    dt: float = 0.1,
    accel: float = START_ACCEL_MS2,
    decel: float = STOP_DECEL_MS2,
    max_time_s: float | None = None,
    device_w: np.ndarray | None = None,
    record: bool = False,
    step_s: float = 0.2,
) -> TimedDrive:
    """Drive edges ``edges`` (indices; ``arcs`` between them) departing at ``depart_s`` (module docstring).

    ``device_w`` (optional): the device (HVAC) power on each segment, edges
    and internal lanes interleaved (``e0, i0, e1, ..., e_last``); its integral over the drive is
    :attr:`TimedDrive.device_energy_j`.  ``record=True`` keeps the drive's
    (t, position, speed) rows in :attr:`TimedDrive.profile`.  ``step_s`` is
    the simulator's step (the Krauss car's reaction time; gbe's SUMO driver
    runs at 0.2 s): a car approaching a minor link reaches the point where it
    sees the foes at ``sqrt((b s / 2)^2 + 2 b vis) - b s / 2``.
    """
    for name, val, lo in (
        ("dt", dt, 1e-3),
        ("accel", accel, 1e-3),
        ("decel", decel, 1e-3),
        ("step_s", step_s, 0.0),
    ):
        if not (isinstance(val, int | float) and lo <= val <= 60.0):
            raise InputError(f"{name} must be a number in [{lo:g}, 60], got {val!r}")
    net, ga = network, network.arcs
    k = len(edges)
    length, vmax, vlim = np.empty(2 * k - 1), np.empty(2 * k - 1), np.empty(2 * k - 1)
    length[0::2], vmax[0::2], vlim[0::2] = net.length_m[edges], speeds_ms, net.speed_limit_ms[edges]
    if k > 1:
        length[1::2], vmax[1::2], vlim[1::2] = ga.length_m[arcs], internal_speeds_ms, ga.speed_limit_ms[arcs]
    vmax = np.minimum(vmax, vlim)
    start = np.concatenate([[0.0], np.cumsum(length)])
    total = float(start[-1])
    cruise = float(np.sum(np.divide(length, vmax, out=np.zeros_like(length), where=length > 0)))
    clock = SignalClock(net.signals) if clock is None else clock
    b2 = 2.0 * decel
    bs = 0.5 * decel * step_s  # Krauss: the safe speed to stop within d is sqrt(bs^2 + 2 b d) - bs
    u_minor = minor_link_speed(decel, step_s)
    # junctions: stop line, kind, program, link, detector position, index among lights
    junctions: list[tuple[float, str, int, int, float, int]] = []
    n_l = 0
    for i in range(k - 1):
        a, line = int(arcs[i]), float(start[2 * i + 1])
        p = int(ga.signal[a])
        if p >= 0:
            prog, link = clock.programs[p], int(ga.signal_link[a])
            green_s = sum(d for g, d in zip(prog.green(link), prog.durations_s, strict=True) if g)
            if green_s < dt and prog.cycle_s > 0:
                raise RouterError(
                    f"traffic light {prog.tls_id!r} gives link {link} "
                    f"{'no' if green_s == 0 else f'only {green_s:g} s of'} green per cycle: "
                    "the route cannot pass it"
                )
            det = max(float(start[2 * i]), line - clock.programs[p].detector_gap_s * float(vlim[2 * i]))
            junctions.append((line, "tls", p, int(ga.signal_link[a]), det, n_l))
            n_l += 1
        else:
            st = str(ga.link_state[a])
            kind = "stop" if st in STOP_STATES else "minor" if st in MINOR_STATES else ""
            if kind:
                junctions.append((line, kind, -1, -1, line, -1))
    light_arcs = np.array([arcs[i] for i in range(k - 1) if ga.signal[int(arcs[i])] >= 0], dtype=np.int64)
    arrive, wait = np.full(n_l, np.nan), np.zeros(n_l)
    stopped = np.zeros(n_l, dtype=bool)
    seg_t, seg_dev = np.zeros(2 * k - 1), np.zeros(2 * k - 1)
    limit_t = max_time_s if max_time_s is not None else 10.0 * cruise + 3600.0
    pdev = np.zeros(2 * k - 1) if device_w is None else np.asarray(device_w, dtype=float)
    x = x0 = min(CAR_LENGTH_M, float(length[0]))
    v, t, seg, cap, e_dev = 0.0, float(depart_s), 0, float(vmax[0]), 0.0
    t0 = t
    nj = 0  # next junction ahead
    halted = False  # at a stop sign: stopped once already
    braking_for = -1  # the light it brakes for (a yellow it could stop at stays a stop)
    rows: list[tuple[float, float, float]] = []
    while x < total - 1e-6 and t - depart_s < limit_t:
        look = (v + accel * dt) ** 2 / b2 + 1.0
        rest = max(total - x, 0.0)
        ahead = min(
            cap, float(vlim[seg]), math.sqrt(bs * bs + b2 * rest) - bs, rest / dt
        )  # at rest at the end
        j = seg + 1
        while j < len(length) and start[j] - x < look:  # lower lane limits ahead
            ahead = min(ahead, math.sqrt(vlim[j] ** 2 + b2 * (start[j] - x)))
            j += 1
        must_stop = False
        q = nj
        while q < len(junctions) and junctions[q][0] - x < look + v + FOE_VISIBILITY_M + 1.0:
            line, kind, p, link, _, _ = junctions[q]
            gap = max(line - STOP_GAP_M - x, 0.0)
            if kind == "tls":
                st = clock.state(p, link, max(t - step_s, t0))  # the car sees the light one step late
                if st in GREEN:
                    braking_for = -1
                    if st in MINOR_STATES:
                        kind = "minor"
                elif st != "y" or braking_for == q or v * v <= b2 * gap + 1e-9:
                    must_stop = True  # red, or yellow while it can still stop (then it keeps stopping)
                    braking_for = q
            elif kind == "stop" and not (q == nj and halted):
                must_stop = True
            if must_stop:
                ahead = min(
                    ahead, math.sqrt(bs * bs + b2 * gap) - bs, gap / dt
                )  # stop at the line, not past it
                break
            if kind == "minor" and x < line - FOE_VISIBILITY_M:  # be able to stop until the foes are seen
                ahead = min(ahead, math.sqrt(u_minor**2 + b2 * (line - FOE_VISIBILITY_M - x)))
            q += 1
        v_new = max(min(v + accel * dt, ahead), 0.0)
        if not must_stop:
            v_new = max(v_new, v - decel * dt)  # a limit ahead needs no harder braking than ``decel``
        x_new = x + v_new * dt
        while nj < len(junctions):  # the junction ahead, and any this step passes
            line, kind, p, link, det, li = junctions[nj]
            if kind == "tls":
                if x < det <= x_new:
                    clock.hold(p, link, t + dt)
                if v_new < STOPPED_MS and line - x_new < QUEUE_M:
                    wait[li] += dt
                    stopped[li] = True
                if np.isnan(arrive[li]) and line - x_new <= 1.0:
                    arrive[li] = t + dt
            elif kind == "stop" and v_new < STOPPED_MS and line - x_new < 1.0 + STOP_GAP_M:
                halted = True
            if not x_new > line:  # a car standing on the line has not passed it
                break
            nj += 1
            halted = False
        e_dev += pdev[seg] * dt
        seg_t[seg] += dt
        seg_dev[seg] += pdev[seg] * dt
        x, v, t = x_new, v_new, t + dt
        if record:
            rows.append((t, x, v))
        while seg + 1 < len(length) and x >= start[seg + 1]:
            seg += 1
            cap = float(vmax[seg])
    if x < total - 1e-6:
        raise RouterError(f"the timed drive did not reach the route's end within {limit_t:.0f} s")
    return TimedDrive(
        float(depart_s),
        t - float(depart_s),
        cruise,
        total - x0,
        light_arcs,
        arrive,
        wait,
        stopped,
        e_dev if device_w is not None else float("nan"),
        np.array(rows, dtype=float).reshape(-1, 3) if record else None,
        tuple(clock.programs[p].tls_id for _, kind, p, _, _, _ in junctions if kind == "tls"),
        seg_t,
        seg_dev if device_w is not None else None,
        start[:-1].copy(),
    )


@dataclass(frozen=True)
class Drivetrain:
    """The battery-side split a drive's speed changes pass through (:mod:`gbe_filters.model.battery`).

    ``eta_t`` traction, ``eta_r`` regeneration efficiency, ``regen_max_w`` and
    ``regen_min_speed_ms`` the regeneration limits, ``mass_factor`` the
    rotating masses.  The paper's lossless car returns every joule of kinetic
    energy: its speed changes cost nothing over a trip from rest to rest.
    """

    eta_t: float = 1.0
    eta_r: float = 1.0
    regen_max_w: float = math.inf
    regen_min_speed_ms: float = 0.0
    mass_factor: float = 1.0

    @property
    def lossless(self) -> bool:
        return (
            self.eta_t == 1.0
            and self.eta_r == 1.0
            and self.regen_max_w == math.inf
            and self.regen_min_speed_ms == 0.0
        )

    def battery_w(self, force_n: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Battery power (W) of a wheel force at speed v: traction / eta_t, regeneration eta_r, limit, cut-off."""
        regen = np.maximum(self.eta_r * force_n * v, -self.regen_max_w)
        regen = np.where(v >= self.regen_min_speed_ms, regen, 0.0) if self.regen_min_speed_ms > 0 else regen
        return np.where(force_n >= 0.0, force_n * v / self.eta_t, regen)


def kinetic_energy_j(
    td: TimedDrive, road_force_n: np.ndarray, mass_kg: float, train: Drivetrain, n_segments: int
) -> np.ndarray:
    """Battery energy (J) of a recorded drive's speed changes, per segment (e0, i0, e1, ...).

    Each step's wheel force is the segment's steady road-load force
    ``road_force_n`` plus ``m_eff dv/dt`` (the physics plant's
    ``0.5 m (v^2 - v_prev^2) / dt``); what the split makes of the sum, less
    what it makes of the road load alone, is the speed change's cost --
    ``1 / eta_t`` of the kinetic energy gained, ``eta_r`` of the energy
    braked (none below the cut-off, at most the regeneration limit).
    Zero for a lossless drivetrain.
    """
    out = np.zeros(n_segments)
    prof = td.profile
    if train.lossless or prof is None or len(prof) < 2:
        return out
    t, x, v = prof[:, 0], prof[:, 1], prof[:, 2]
    t0 = np.concatenate([[td.depart_s], t[:-1]])
    v0 = np.concatenate([[0.0], v[:-1]])
    x0 = np.concatenate([[x[0] - v[0] * (t[0] - td.depart_s)], x[:-1]])
    dt = t - t0
    assert td.segment_start_m is not None  # drive() always sets it
    seg = np.clip(np.searchsorted(td.segment_start_m, x0, side="right") - 1, 0, n_segments - 1)
    vv = np.maximum(v, 1e-6)
    f_road = road_force_n[seg]
    f_kin = train.mass_factor * mass_kg * (v * v - v0 * v0) / (2.0 * dt * vv)
    de = (train.battery_w(f_road + f_kin, vv) - train.battery_w(f_road, vv)) * dt
    np.add.at(out, seg, de)
    return out
