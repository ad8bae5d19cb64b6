"""Sample plausibility of time-series logs: speed against power and elevation (counted flags, never silent).

A logger's speed can be wrong while its other signals are right. :class:`SpeedChecks` looks at each
row's speed beside its battery power, its measured device power and its elevation, and flags (counts,
with the first line numbers) what cannot be:

``speed_negative``
    A negative speed: not a measurement of the car's forward motion (LeafSpy writes -3.6 km/h when it
    has no reading, also while the battery delivers 30 kW).  The row is dropped; the segmenter bridges
    the rows beside it (within its gap limit), which is the speed interpolated across it.
``speed_zero_moving``
    Speed 0 while the battery takes back more than :data:`REGEN_AT_REST_W` and the elevation falls
    by at least :data:`ELEVATION_MOVING_M` from the row before: a car that stands regenerates
    nothing and keeps its height (charging at a standstill keeps its height, so it is not flagged).
    The row is dropped; the segmenter bridges the rows beside it (within its gap limit).
``speed_stuck``
    The same speed, above :data:`STUCK_MIN_KMH`, row after row for more than :data:`STUCK_S` while the
    car's propulsion power (battery minus measured HVAC and auxiliaries) stays within
    :data:`STANDING_POWER_W` of zero and its elevation within :data:`ELEVATION_MOVING_M`: a car that
    moves on a level road draws power, one that stands does not, so the speed signal is stuck on a
    standing car.  From :data:`STUCK_S` on (the check is causal: it streams) the rows' speed is 0.

The checks stream (state across chunks; the result does not depend on the chunk size).
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np

from .frames import LineStats
from .telemetry import Telemetry

REGEN_AT_REST_W = 3000.0
"""Charge power into the battery (W) that a standing car cannot regenerate."""
ELEVATION_MOVING_M = 2.0
"""An elevation change (m) between rows that a standing car does not make (GPS noise is smaller)."""
STUCK_S = 60.0
"""How long an unchanged speed on a car that draws no propulsion power is believed (s)."""
STUCK_MIN_KMH = 5.0
"""Speeds below this are not checked for being stuck (creeping)."""
STANDING_POWER_W = 500.0
"""Propulsion power (W) within which a car on a level road is standing: at 20 km/h on the flat an EV
draws about 1.5 kW, at 5 km/h a few hundred watts more than its devices."""

FLAGS = ("speed_stuck",)
"""Rows kept with their speed corrected; ``speed_negative`` and ``speed_zero_moving`` rows are dropped (a
reader's skipped kinds)."""


class SpeedChecks:
    """Streaming speed plausibility (module docstring); :attr:`flags` counts the rows it corrected
    (``speed_stuck``) with their first line numbers."""

    def __init__(self) -> None:
        self.flags = LineStats()
        self._prev_z = math.nan  # the previous row's elevation
        self._run_v = math.nan  # the speed of the run of equal speeds in progress
        self._run_t = math.nan  # when it began
        self._run_ok = False  # every row of the run looked like a standing car

    def state_dict(self) -> dict:
        return {
            "flags": self.flags.to_dict(),
            "prev_z": self._prev_z,
            "run_v": self._run_v,
            "run_t": self._run_t,
            "run_ok": self._run_ok,
        }

    def load_state_dict(self, d: dict) -> None:
        self.flags = LineStats.from_dict(d["flags"])
        self._prev_z, self._run_v, self._run_t = float(d["prev_z"]), float(d["run_v"]), float(d["run_t"])
        self._run_ok = bool(d["run_ok"])

    def _stuck(self, t: np.ndarray, v: np.ndarray, standing: np.ndarray) -> np.ndarray:
        """Rows whose speed has not changed for over STUCK_S while every row of that run looked standing."""
        n = len(v)
        if not standing.any():  # a car that draws power: no run stays standing past this chunk
            self._run_v, self._run_t, self._run_ok = float(v[-1]), math.nan, False
            return np.zeros(n, dtype=bool)
        rows = np.arange(n, dtype=np.int32)
        new_run = v != np.concatenate([[self._run_v], v[:-1]])
        start = np.maximum.accumulate(
            np.where(new_run, rows, np.int32(-1))
        )  # -1: the run carried from before
        del new_run
        t_start = np.where(start >= 0, t[np.maximum(start, 0)], self._run_t)
        last_bad = np.maximum.accumulate(
            np.where(standing, np.int32(-2), rows)
        )  # the latest row that drew power
        del rows
        # every row of the run so far looked like a standing car (a carried run: so far, and before)
        ok = np.where(start >= 0, last_bad < start, self._run_ok & (last_bad < 0))
        del start, last_bad
        self._run_v, self._run_t, self._run_ok = float(v[-1]), float(t_start[-1]), bool(ok[-1])
        ok &= v >= STUCK_MIN_KMH / 3.6
        ok &= t - t_start > STUCK_S
        return ok

    def apply(
        self, tel: Telemetry, raw_speed_ms: np.ndarray, elevation_m: np.ndarray | None, lines: np.ndarray
    ) -> tuple[Telemetry, dict[str, np.ndarray]]:
        """The rows kept, their speed checked (stuck set to 0), and the rows dropped by kind (masks over the
        input: ``speed_negative``, ``speed_zero_moving``; the caller counts them as skipped rows)."""
        n = len(tel)
        if n == 0:
            return tel, {}
        v = np.array(raw_speed_ms, dtype=float)
        neg = v < 0.0
        v[neg] = 0.0
        dz = None  # the elevation change from the row before (NaN where unknown: compares False below)
        if elevation_m is not None:
            z = np.asarray(elevation_m, dtype=float)
            dz = z - np.concatenate([[self._prev_z], z[:-1]])
            self._prev_z = float(z[-1])  # NaN too: the next row's change is unknown, as inside a chunk
        zero_moving = (v == 0.0) & (tel.power_w < -REGEN_AT_REST_W)
        if zero_moving.any():
            zero_moving &= (dz <= -ELEVATION_MOVING_M) if dz is not None else False
        prop = tel.power_w.copy()  # propulsion: battery power less the measured devices
        for dev in (tel.hvac_w, tel.aux_w):
            if dev is None:
                continue
            known = np.isfinite(dev)
            if known.any():
                prop[known] -= dev[known]
        standing = np.abs(prop, out=prop) <= STANDING_POWER_W
        del prop
        if dz is not None:
            np.abs(dz, out=dz)
            standing &= ~(dz >= ELEVATION_MOVING_M)
            del dz
        stuck = self._stuck(tel.t, v, standing)
        self.flags.add("speed_stuck", lines[stuck])
        v[stuck] = 0.0
        drops = {"speed_negative": neg, "speed_zero_moving": zero_moving & ~neg}
        keep = ~(neg | zero_moving)
        if keep.all():  # the common case: no copy but of the speed
            return replace(tel, speed_ms=v), drops
        d = {f.name: getattr(tel, f.name)[keep] for f in fields(Telemetry)}
        d["speed_ms"] = v[keep]
        return Telemetry(**d), drops
