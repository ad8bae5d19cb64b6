"""Speed changes between segments: what a lossy drivetrain loses at junctions, lights and stops.

The grey-box model is steady-state: kinetic energy costs nothing in it, which
is right for the paper's lossless car (what it brakes comes back).  A
drivetrain with efficiencies ``eta_t`` (traction) and ``eta_r``
(regeneration) spends ``dK / eta_t`` to gain kinetic energy dK and gets
``eta_r dK`` back when braking it away.  Over a route from rest to rest the
battery pays

    (1 / eta_t - eta_r) * (sum of the kinetic energy gains)

(the rest telescopes away), so the search needs only the gains, which are
never negative.  Per arc a -> b through the internal lane i, at the planned
speeds v_a, v_i, v_b and ``m_eff`` = mass x rotating-mass factor:

* the speed changes themselves: ``0.5 m_eff [(v_i^2 - v_a^2)+ + (v_b^2 - v_i^2)+]``, where the
  car on a short edge reaches only ``sqrt(v_i^2 + a L)`` (SUMO's 2.6 m/s^2);
* a traffic light stops the car with the probability ``sum r / C`` of its
  red time (:mod:`.signals`): ``0.5 m_eff min(v_a, v_i)^2`` more;
* a minor link slows it to the speed at which it sees the foes
  (:func:`.timing.minor_link_speed`); a stop sign stops it.

The route's start from rest adds ``0.5 m_eff v_first^2``.  Braking (at
SUMO's 4.5 m/s^2) also loses, ``eta_r`` times over, what the regeneration
limit and cut-off speed keep from the battery (:func:`unrecovered_j`; the
stop at the route's end too).  The road load during braking is left out
here (the timed drive, :func:`.timing.kinetic_energy_j`, has it).  For a
lossless drivetrain every term is zero.
"""

from __future__ import annotations

from typing import cast

import numpy as np

from gbe_filters.router.network import Network
from gbe_filters.router.signals import START_ACCEL_MS2, STOP_DECEL_MS2
from gbe_filters.router.timing import MINOR_STATES, STOP_STATES, Drivetrain, minor_link_speed


def loss_factor(train: Drivetrain) -> float:
    """``1 / eta_t - eta_r`` (>= 0): the battery's loss per joule of kinetic energy gained."""
    return max(1.0 / train.eta_t - train.eta_r, 0.0)


def junction_arrays(network: Network) -> dict[str, np.ndarray]:
    """Per arc: the probability of stopping at its light, and the speed a minor link or stop sign slows to.

    ``slow_to`` is ``inf`` on major links, the minor-link speed on minor ones
    and 0 at stop signs.
    """
    a = network.arcs
    p_stop = np.zeros(network.n_connections)
    for k in np.flatnonzero(a.signal >= 0):
        prog = network.signals[int(a.signal[k])]
        green = prog.green(int(a.signal_link[k]))
        cycle = prog.cycle_s
        p_stop[k] = (
            sum(d for g, d in zip(green, prog.durations_s, strict=True) if not g) / cycle
            if cycle > 0
            else 0.0
        )
    state = a.link_state
    slow_to = np.full(network.n_connections, np.inf)
    unsignalled = a.signal < 0
    slow_to[unsignalled & np.isin(state, list(MINOR_STATES))] = minor_link_speed()
    slow_to[unsignalled & np.isin(state, list(STOP_STATES))] = 0.0
    return {"p_stop": p_stop, "slow_to": slow_to}


def unrecovered_j(
    train: Drivetrain, mass_kg: float, v1: np.ndarray, v2: np.ndarray | float, decel: float = STOP_DECEL_MS2
):
    """Kinetic energy (J, at the wheel) a brake from v1 to v2 at ``decel`` cannot regenerate.

    Below the cut-off speed nothing is regenerated; above ``P_max / (eta_r m_eff decel)``
    the power limit caps what reaches the battery (:class:`.timing.Drivetrain`, as the
    plant).  Zero without limits.
    """
    m = train.mass_factor * mass_kg
    v1, v2 = np.asarray(v1, dtype=float), np.asarray(v2, dtype=float)
    drop = 0.5 * m * np.maximum(v1 * v1 - v2 * v2, 0.0)
    if train.regen_max_w == np.inf and train.regen_min_speed_ms == 0.0:
        return np.zeros(np.shape(drop))
    lo = np.maximum(v2, train.regen_min_speed_ms)
    # the limit caps the battery's power eta_r m decel v: it binds above vc (battery side, as the plant)
    cap_w = train.regen_max_w / train.eta_r if train.eta_r > 0 else np.inf  # the cap at the wheel
    vc = cap_w / (m * decel)
    top = np.minimum(v1, vc)
    below = 0.5 * m * np.maximum(top * top - lo * lo, 0.0) * (top > lo)
    above = (
        cap_w / decel * np.maximum(v1 - np.maximum(lo, vc), 0.0)
        if np.isfinite(vc)
        else np.zeros(np.shape(drop))
    )
    return np.maximum(drop - below - above, 0.0)


def arc_kinetic_j(
    train: Drivetrain,
    mass_kg: float,
    v_a: np.ndarray,
    v_i: np.ndarray,
    v_b: np.ndarray,
    p_stop: np.ndarray,
    slow_to: np.ndarray,
    reach_a_m: np.ndarray | None = None,
    reach_b_m: np.ndarray | None = None,
) -> np.ndarray:
    """Expected battery energy (J) of the speed changes of each arc (module docstring).

    ``reach_a_m`` / ``reach_b_m`` (the lengths of the edges before and after): the car
    reaches at most ``sqrt(v_i^2 + a L)`` on them (half an edge to speed up, half to slow down).
    """
    k = loss_factor(train)
    if k == 0.0 and train.regen_max_w == np.inf and train.regen_min_speed_ms == 0.0:
        return np.zeros(np.shape(v_i))
    half_m = 0.5 * train.mass_factor * mass_kg
    a2, i2, b2 = v_a * v_a, v_i * v_i, v_b * v_b
    if reach_a_m is not None:  # a short edge is left, or entered, below its speed (half of it to speed up)
        a2 = np.minimum(a2, i2 + START_ACCEL_MS2 * reach_a_m)
        b2 = np.minimum(b2, i2 + START_ACCEL_MS2 * cast(np.ndarray, reach_b_m))  # given with reach_a_m
        v_a = np.sqrt(a2)
    approach2 = np.minimum(a2, i2)
    gains = np.maximum(i2 - a2, 0.0) + np.maximum(b2 - i2, 0.0)
    gains = gains + p_stop * approach2 + np.maximum(approach2 - slow_to * slow_to, 0.0)
    low = np.sqrt(np.minimum(approach2, slow_to * slow_to))  # slowest point before the internal lane
    lost = (1.0 - p_stop) * unrecovered_j(train, mass_kg, v_a, low) + p_stop * unrecovered_j(
        train, mass_kg, v_a, 0.0
    )
    lost = lost + unrecovered_j(train, mass_kg, v_i, v_b)
    return k * half_m * gains + train.eta_r * lost


def start_kinetic_j(train: Drivetrain, mass_kg: float, v_first: float) -> float:
    """Battery energy (J) of the start from rest to ``v_first`` (the rest telescopes, module docstring)."""
    return loss_factor(train) * 0.5 * train.mass_factor * mass_kg * v_first * v_first


def end_kinetic_j(train: Drivetrain, mass_kg: float, v_last: float) -> float:
    """Battery energy (J) the stop at the route's end cannot regenerate (limits, cut-off)."""
    return float(train.eta_r * unrecovered_j(train, mass_kg, np.array(v_last), np.array(0.0)))
