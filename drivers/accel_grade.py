"""Road grade from a longitudinal accelerometer (streaming, chunk-invariant, bounded memory).

An accelerometer fixed to the car measures the *specific force* along its
axis: the car's acceleration plus the component of gravity along the road,

    a_x = dv/dt + g sin(grade)                                              (A1)

so ``sin(grade) = (a_x - dv/dt) / g``: the grade the car actually climbs,
sample by sample, without a map, a GPS fix or an elevation model.  Many
loggers have one (the BMW i3 logs of the TUM data set carry
``Longitudinal Acceleration [m/s^2]`` at 10 Hz; phone and OBD loggers often
do).  Both terms are noisy per sample, so the grade is their mean over a
trailing window of ``window_s`` seconds, computed from integrals (no
differentiation of the speed)::

    sin(grade(t)) = [ integral_{t-w}^{t} a_x dt  -  (v(t) - v(t - w)) ] / (g w)   (A2)

with the trapezoid integral of ``a_x`` and ``v(t - w)`` interpolated linearly.
The window is causal (nothing waits: the grade lags by about ``w / 2``); at
the start of a *stretch* (a gap-free run, as in the segmenter: a step in time
larger than ``max_gap_s`` or backwards starts a new one) it is clipped to the
stretch, and a sample with less than ``min_span_s`` of stretch behind it (or
without a valid acceleration in its window) keeps the grade it came with --
the profile default -- and is counted (``rows_default_grade``).  Grades are
clipped to +-``max_grade_deg``.

What it is worth on the i3 drives (``benchmarks/bench_drives.py``): the
logged elevation explains no segment energy (R^2 < 0.01); (A2) brings the
per-segment error of a physics fit of the motor's mechanical energy from 26 %
to 15 % (the elevation: 26 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gbe_filters.errors import InputError

from .elevation import check_numbers
from .telemetry import Telemetry

STANDARD_GRAVITY = 9.80665
"""g (m/s^2), the accelerometer's unit of ``g``."""


@dataclass(frozen=True)
class AccelGradeConfig:
    """Grade-from-acceleration settings (see the module docstring)."""

    window_s: float = 2.0
    min_span_s: float = 0.5
    max_grade_deg: float = 30.0
    max_gap_s: float = 5.0

    def __post_init__(self) -> None:
        check_numbers(self, ("window_s", "max_gap_s", "max_grade_deg"), positive=True)
        v = self.min_span_s
        if not (isinstance(v, int | float) and math.isfinite(v) and 0 < v <= self.window_s):
            raise InputError(f"min_span_s must be > 0 and <= window_s ({self.window_s}) (got {v!r})")
        if self.max_grade_deg > 45.0:
            raise InputError(f"max_grade_deg must be <= 45 (got {self.max_grade_deg!r})")


class AccelerationGrade:
    """Streaming grade from a longitudinal accelerometer: :meth:`push` telemetry + acceleration, get it with grade.

    Parameters
    ----------
    config : settings; ``max_gap_s`` should be the segmenter's

    Attributes
    ----------
    counts : ``rows`` (samples emitted), ``rows_default_grade`` (samples that
        kept their incoming grade: too little stretch or no valid acceleration)
    """

    def __init__(self, config: AccelGradeConfig | None = None) -> None:
        self.config = config or AccelGradeConfig()
        self.counts = {"rows": 0, "rows_default_grade": 0}
        # the stretch in progress: its start time and the recent samples (t, integral of a_x, v, a_x valid)
        self._t0 = math.nan
        self._hist = np.zeros((0, 4))
        self._prev_a = 0.0  # the last sample's acceleration (0 where it was invalid)

    @property
    def pending(self) -> int:
        """Samples held back: always 0 (the window is causal)."""
        return 0

    def push(self, tel: Telemetry, accel_ms2: np.ndarray) -> Telemetry:
        """Add samples (``accel_ms2`` NaN where unknown); return them with their grade (the same samples)."""
        a = np.asarray(accel_ms2, dtype=float).reshape(-1)
        n = len(tel)
        if a.shape[0] != n:
            raise InputError(f"acceleration has {a.shape[0]} samples, telemetry {n}")
        if n == 0:
            return Telemetry.empty()
        t = tel.t
        prev_t = self._hist[-1, 0] if len(self._hist) else math.nan
        dt = np.diff(np.concatenate([[prev_t], t]))
        breaks = np.flatnonzero(~((dt >= 0) & (dt <= self.config.max_gap_s))).tolist()
        grade = np.array(tel.grade_deg, dtype=float)
        bounds = sorted(set([0] + breaks)) + [n]
        for lo, hi in zip(bounds[:-1], bounds[1:]):
            if lo in breaks:  # a new stretch
                self._t0 = float(t[lo])
                self._hist = np.zeros((0, 4))
            self._extend(t[lo:hi], tel.speed_ms[lo:hi], a[lo:hi], grade[lo:hi])
        out = tel.slice(0, n)
        out.grade_deg = grade
        return out

    def flush(self) -> Telemetry:
        """End the stretch in progress (nothing is held back, so nothing is emitted)."""
        self._t0 = math.nan
        self._hist = np.zeros((0, 4))
        self._prev_a = 0.0
        return Telemetry.empty()

    # -- internals ------------------------------------------------------------
    def _extend(self, t: np.ndarray, v: np.ndarray, a: np.ndarray, grade: np.ndarray) -> None:
        """Samples of one stretch; writes the grades of the samples that have one into ``grade``."""
        cfg, h = self.config, self._hist
        ok = np.isfinite(a)
        a0 = np.where(ok, a, 0.0)
        if len(h):
            tt, vv = np.concatenate([h[:, 0], t]), np.concatenate([h[:, 2], v])
            aa = np.concatenate([[self._prev_a], a0])
            okk = np.concatenate([h[:, 3].astype(bool), ok])
            inc = 0.5 * (aa[1:] + aa[:-1]) * np.diff(np.concatenate([[h[-1, 0]], t]))
            A = np.concatenate(
                [h[:-1, 1], np.cumsum(np.concatenate([[h[-1, 1]], inc]))]
            )  # sequential: chunk-invariant
        else:
            tt, vv, okk = t, v, ok
            inc = 0.5 * (a0[1:] + a0[:-1]) * np.diff(t)
            A = np.concatenate([[0.0], np.cumsum(inc)])
        k = len(tt) - len(t)  # the new samples are tt[k:]
        tn = tt[k:]
        start = np.maximum(tn - cfg.window_s, self._t0)
        span = tn - start
        vs = np.interp(start, tt, vv)
        As = np.interp(start, tt, A)
        # a sample's window is valid when every acceleration in it is (count of invalid ones in the window)
        bad = np.cumsum(~okk)
        j = np.maximum(
            np.searchsorted(tt, start, side="right") - 1, 0
        )  # the sample at or before the window start
        clean = (bad[k:] - np.where(j > 0, bad[np.maximum(j - 1, 0)], 0)) == 0
        use = (span >= cfg.min_span_s - 1e-12) & clean
        with np.errstate(invalid="ignore", divide="ignore"):
            s = ((A[k:] - As) - (v - vs)) / (STANDARD_GRAVITY * span)  # (A2)
        lim = math.sin(math.radians(cfg.max_grade_deg))
        grade[use] = np.rad2deg(np.arcsin(np.clip(s[use], -lim, lim)))
        self.counts["rows"] += len(t)
        self.counts["rows_default_grade"] += int(len(t) - np.count_nonzero(use))
        # keep the samples a later window can reach (and one before)
        keep_from = int(np.searchsorted(tt, tt[-1] - cfg.window_s, side="right")) - 1
        keep_from = max(keep_from, 0)
        self._hist = np.column_stack(
            [tt[keep_from:], A[keep_from:], vv[keep_from:], okk[keep_from:].astype(float)]
        )
        self._prev_a = float(a0[-1])

    # -- checkpointing --------------------------------------------------------
    def state_dict(self) -> dict:
        """Plain-number state (JSON round-trips exactly)."""
        return {
            "t0": self._t0,
            "hist": self._hist.tolist(),
            "prev_a": self._prev_a,
            "counts": dict(self.counts),
        }

    def load_state_dict(self, d: dict) -> None:
        self._t0 = float(d["t0"])
        h = np.array(d["hist"], dtype=float).reshape(-1, 4)
        self._hist = h
        self._prev_a = float(d["prev_a"])
        self.counts = {k: int(v) for k, v in d["counts"].items()}
