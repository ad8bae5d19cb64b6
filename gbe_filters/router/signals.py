"""Traffic-light programs of a SUMO net: expected waits for the search, phase clocks for a departure.

A :class:`SignalProgram` is one traffic light's program as the car meets it
with no other traffic: the phases' states and durations (for actuated,
NEMA and delay-based programs the phases' *minimum* durations -- with no
other traffic SUMO's detectors end every phase early) and the offset.
Link ``i`` of a program is green in a phase whose state has ``G``, ``g``,
``O``, ``o`` or ``s`` at position ``i``; yellow (``y``), red-yellow (``u``)
and red (``r``) stop the car.

Two uses:

* :func:`expected_wait` -- a car arriving at a uniformly random time of the
  cycle C waits ``sum r_i^2 / (2 C)`` over the red intervals r_i of its
  link, plus, with the probability ``sum r_i / C`` of stopping, the time
  lost braking to a stop and accelerating back (SUMO's passenger car:
  4.5 m/s^2 and 2.6 m/s^2).  The router's search uses it (a departure time
  is not part of a query's weights).
* :class:`SignalClock` -- the state of every light at a given time, phase
  position ``(t - offset) mod C`` as SUMO counts it, with the green an
  actuated light holds for an approaching car (the car passes its
  detector, 2 s at the lane's limit ahead of the stop line; the phase runs
  on until ``maxGap`` = 3 s after that, at most ``maxDur``, and the rest of
  the cycle shifts).  :mod:`.timing` drives a route against it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

STOP_DECEL_MS2, START_ACCEL_MS2 = 4.5, 2.6
"""SUMO's default passenger-car deceleration and acceleration (for the time lost stopping)."""

GREEN = frozenset("GgOos")
"""State letters a car may drive through."""

DETECTOR_GAP_S = 2.0
"""SUMO's default distance of an actuated light's detector ahead of the stop line, in seconds at the lane's limit."""

MAX_GAP_S = 3.0
"""SUMO's default ``max-gap``: an actuated green holds while cars pass its detector less than this apart."""

ACTUATED_TYPES = frozenset({"actuated", "delay_based", "NEMA"})


@dataclass(frozen=True)
class SignalProgram:
    """One traffic light as a car without other traffic meets it.

    ``durations_s`` are the phases' effective durations (minimum durations
    for actuated programs); ``max_durations_s`` how long an actuated phase
    may hold for an approaching car (equal to ``durations_s`` for fixed
    phases).  ``offset_s`` is the clock's: the phase position at time t is
    ``(t - offset_s) mod cycle``.  For a static program that is SUMO's offset;
    an actuated program SUMO starts afresh at time 0 in the phase its offset
    gives on the static durations (measured with libsumo), so its clock
    offset is minus that phase's start in the effective durations.
    """

    tls_id: str
    states: tuple[str, ...]
    durations_s: tuple[float, ...]
    max_durations_s: tuple[float, ...]
    offset_s: float = 0.0
    actuated: bool = False
    max_gap_s: float = MAX_GAP_S
    detector_gap_s: float = DETECTOR_GAP_S

    @property
    def cycle_s(self) -> float:
        return float(sum(self.durations_s))

    def green(self, link: int) -> list[bool]:
        """Per phase: may a car on link ``link`` drive through (links beyond a state string: yes)?"""
        return [st[link] in GREEN if 0 <= link < len(st) else True for st in self.states]

    def to_dict(self) -> dict:
        return {
            "tls_id": self.tls_id,
            "states": list(self.states),
            "durations_s": list(self.durations_s),
            "max_durations_s": list(self.max_durations_s),
            "offset_s": self.offset_s,
            "actuated": self.actuated,
            "max_gap_s": self.max_gap_s,
            "detector_gap_s": self.detector_gap_s,
        }


def program_of(net, tls_id: str) -> SignalProgram | None:
    """The first program (by id) of traffic light ``tls_id`` of a sumolib net, or None without phases."""
    tls = net._id2tls.get(tls_id) if hasattr(net, "_id2tls") else None
    progs = tls.getPrograms() if tls is not None else {}
    if not progs:
        return None
    prog = progs[sorted(progs)[0]]
    phases = list(prog.getPhases())
    if not phases:
        return None
    actuated = getattr(prog, "_type", "static") in ACTUATED_TYPES
    dur, hold = [], []
    for p in phases:
        d = float(p.duration)
        lo = float(getattr(p, "minDur", -1) or -1)
        hi = float(getattr(p, "maxDur", -1) or -1)
        dur.append(lo if actuated and lo > 0 else d)
        hold.append(max(hi, dur[-1]) if actuated and hi > 0 else dur[-1])
    params = prog.getParams() if hasattr(prog, "getParams") else {}
    offset = _num(getattr(prog, "_offset", 0.0), 0.0)
    if actuated:  # SUMO starts the phase at -offset of the *static* cycle afresh at time 0
        cum = np.concatenate([[0.0], np.cumsum([float(p.duration) for p in phases])])
        j0 = int(np.searchsorted(cum, (-offset) % cum[-1], side="right")) - 1 if cum[-1] > 0 else 0
        offset = -float(sum(dur[: min(j0, len(dur) - 1)]))
    return SignalProgram(
        tls_id,
        tuple(p.state for p in phases),
        tuple(dur),
        tuple(hold),
        offset,
        actuated,
        _num(params.get("max-gap"), MAX_GAP_S),
        _num(params.get("detector-gap"), DETECTOR_GAP_S),
    )


def _num(x, default: float) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return default
    return v if np.isfinite(v) else default


def expected_wait(
    program: SignalProgram | Sequence[tuple[str, float]] | None, link: int, speed_ms: float
) -> float:
    """Expected wait (s) of a car arriving at a random time at link ``link`` (module docstring).

    ``program`` may also be a plain list of ``(state, duration)`` phases.
    """
    if program is None or link < 0:
        return 0.0
    if not isinstance(program, SignalProgram):
        if not program:
            return 0.0
        states, dur = tuple(st for st, _ in program), tuple(float(d) for _, d in program)
        program = SignalProgram("", states, dur, dur)
    green, dur = program.green(link), program.durations_s
    cycle = sum(dur)
    if cycle <= 0 or all(green):
        return 0.0
    k = green.index(True) if any(green) else 0  # start the cycle at a green phase: red runs do not wrap
    reds, run = [], 0.0
    for i in range(len(dur)):
        j = (k + i) % len(dur)
        if green[j]:
            if run:
                reds.append(run)
            run = 0.0
        else:
            run += dur[j]
    if run:
        reds.append(run)
    p_stop = sum(reds) / cycle
    lost = speed_ms * (0.5 / STOP_DECEL_MS2 + 0.5 / START_ACCEL_MS2)
    return sum(r * r for r in reds) / (2.0 * cycle) + p_stop * lost


class SignalClock:
    """Phases of a set of programs over time, with the holds an actuated light gives one car.

    ``state(k, link, t)`` is the state letter of link ``link`` of program
    ``k`` at time ``t`` (s, the net's simulation clock); ``hold(k, link, t)``
    tells an actuated program that the car passed its detector at ``t``.
    """

    def __init__(self, programs: Sequence[SignalProgram]) -> None:
        self.programs = tuple(programs)
        self._cum = [np.concatenate([[0.0], np.cumsum(p.durations_s)]) for p in self.programs]
        self._shift = [0.0] * len(self.programs)
        self._hold: list[tuple[int, float]] = [(-1, -np.inf)] * len(self.programs)
        self._hold_start = [0.0] * len(self.programs)

    def phase(self, k: int, t: float) -> tuple[int, float, float]:
        """(phase index, its start, its end) of program ``k`` at time ``t``."""
        ph, until = self._hold[k]
        p, cum = self.programs[k], self._cum[k]
        cycle = cum[-1]
        if t < until:
            return ph, -np.inf, until
        if cycle <= 0:
            return 0, -np.inf, np.inf
        pos = (t - p.offset_s - self._shift[k]) % cycle
        j = min(int(np.searchsorted(cum, pos, side="right")) - 1, len(p.durations_s) - 1)
        return j, t - (pos - cum[j]), t + (cum[j + 1] - pos)

    def state(self, k: int, link: int, t: float) -> str:
        st = self.programs[k].states[self.phase(k, t)[0]]
        return st[link] if 0 <= link < len(st) else "G"

    def hold(self, k: int, link: int, t: float) -> None:
        """The car passes program ``k``'s detector for ``link`` at ``t``: an actuated green holds for it."""
        p = self.programs[k]
        if not p.actuated:
            return
        j, start, end = self.phase(k, t)
        st = p.states[j]
        if 0 <= link < len(st) and st[link] not in GREEN:
            return
        if start == -np.inf:  # already holding: extend the hold, still within the phase's maximum
            ph, until = self._hold[k]
            new = min(t + p.max_gap_s, self._hold_start[k] + p.max_durations_s[ph])
            if new > until:
                self._hold[k] = (ph, new)
                self._shift[k] += new - until
            return
        new_end = min(max(end, t + p.max_gap_s), start + p.max_durations_s[j])
        if new_end > end:
            self._hold[k] = (j, new_end)
            self._hold_start[k] = start
            self._shift[k] += new_end - end
