"""Road grade from a logged elevation (streaming, chunk-invariant, bounded memory).

Logs without a grade signal often carry an elevation: the BMW i3 logs a
smooth ``Elevation [m]`` at 10 Hz with occasional artefact jumps of tens of
metres, LeafSpy a GPS ``Elv`` in whole metres every 5 s (0 = no fix).  A
grade per sample is formed in three steps, all along the distance travelled
(the trapezoid of speed, as the segmenter integrates it):

1. **De-spiking.**  A valid elevation farther from the last accepted one than
   ``max_step_m`` plus a road's climb over the distance between them
   (:data:`MAX_ROAD_GRADE`, or ``max_step_grade`` if larger) is a spike: the
   sample is replaced by the last good level plus its own climb, and the next
   good sample climbs from the last good one, so the road's climb on both sides
   is kept (``spikes_replaced``).  When a spike goes on for more than
   :data:`SPIKE_MAX_M` of road it is a lasting offset: its step is not climbed,
   the climb along it is (``steps_removed``).
2. **A profile with bounded memory.**  The first valid sample of every
   distance bin of ``window_m / 20`` becomes a point of a piecewise-linear
   elevation profile; a standstill adds nothing.
3. **A difference over ``window_m``.**  ``mode = "centred"`` (the default):
   grade at distance s = (z(s + w/2) - z(s - w/2)) / w, the slope of the
   boxcar-smoothed profile, so a segment's grade is its own climb, not a
   climb shifted by w/2.  A sample waits (is held back) until the profile
   reaches w/2 beyond it, ``max_lookahead_s`` has passed, or the stretch
   ends; the result does not depend on how the input is chunked.
   ``mode = "trailing"``: (z(s) - z(s - w)) / w, causal (nothing waits), the
   same smoothing shifted back by w/2 (see ``benchmarks/bench_drives.py`` for
   what the shift costs on real drives).

The window is clipped at the ends of a *stretch* (a gap-free run: a step in
time larger than ``max_gap_s`` or backwards starts a new one, as in the
segmenter; distance across a gap is unknown).  Where fewer than
``min_span_m`` of profile are available (or no valid elevation at all) the
sample keeps the grade it came with -- the profile default -- and is counted
(``rows_default_grade``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, cast

import numpy as np

from gbe_filters.checks import number
from gbe_filters.errors import InputError

from .telemetry import Telemetry

GRADE_MODES = ("centred", "trailing")
MAX_ROAD_GRADE = 0.15
"""A climb of up to 15 % of the road between two samples is the road's (the steep end of public roads)."""
SPIKE_MAX_M = 100.0
"""Road over which samples beyond the step limit are a spike (not used); beyond it, a lasting offset.

Elevation artefacts (a GPS fix jumping, a barometer's glitch) last a few seconds: 100 m at town speed."""
POINTS_PER_WINDOW = 20
"""Profile points per window length (the bin width is ``window_m / POINTS_PER_WINDOW``)."""


def check_numbers(obj: object, names: tuple[str, ...], positive: bool) -> None:
    """Each named field of a settings object is a finite number, > 0 (``positive``) or >= 0 (raises InputError)."""
    for name in names:
        number(getattr(obj, name), name, lo=0.0, lo_open=positive)


_OPTIONAL_TEL = ("aux_w", "soc_pct", "cabin_c")
"""Telemetry fields a pending-buffer checkpoint may lack (NaN: unknown)."""


@dataclass(frozen=True)
class GradeConfig:
    """Grade-from-elevation settings (see the module docstring)."""

    window_m: float = 200.0
    mode: str = "centred"
    max_step_m: float = 0.5
    max_step_grade: float = 0.0
    min_span_m: float = 20.0
    max_lookahead_s: float = 60.0
    max_gap_s: float = 5.0

    def __post_init__(self) -> None:
        if self.mode not in GRADE_MODES:
            raise InputError(f"grade mode must be one of {', '.join(GRADE_MODES)} (got {self.mode!r})")
        check_numbers(self, ("window_m", "max_lookahead_s", "max_gap_s"), positive=True)
        check_numbers(self, ("max_step_m", "max_step_grade", "min_span_m"), positive=False)
        if self.min_span_m > self.window_m:
            raise InputError(f"min_span_m ({self.min_span_m}) must not exceed window_m ({self.window_m})")


@dataclass
class _Stretch:
    """Scalars of the gap-free stretch in progress."""

    s: float = 0.0  # distance of the latest sample
    t: float = math.nan
    v: float = math.nan
    z_raw: float = math.nan  # latest valid raw elevation (NaN: none yet)
    s_z: float = math.nan  # its distance
    zc: float = math.nan  # its cleaned elevation
    bin: int = -1  # bin of the latest profile point
    s_first: float = math.nan  # distance of the stretch's first profile point
    spike_z: float = math.nan  # raw elevation of the first sample of the spike in progress (NaN: none)
    spike_s: float = math.nan  # its distance
    spike_last_z: float = math.nan  # the latest sample rejected as a spike, and its distance
    spike_last_s: float = math.nan
    last_s: float = math.nan  # the latest valid sample (a spike's too): distance and cleaned elevation
    last_zc: float = math.nan


_PENDING_KEYS = ("ps", "tail_s", "tail_z")


@dataclass
class _Pending:
    """Rows waiting for their lookahead: telemetry, distance and the last valid (s, z_clean) at each."""

    tel: Telemetry = field(default_factory=Telemetry.empty)
    ps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tail_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tail_z: np.ndarray = field(default_factory=lambda: np.zeros(0))


class ElevationGrade:
    """Streaming grade from elevation: :meth:`push` telemetry + elevation, get telemetry with grade.

    Parameters
    ----------
    config : settings; ``max_gap_s`` should be the segmenter's

    Attributes
    ----------
    counts : ``spikes_replaced`` and ``steps_removed`` (elevation artefacts), ``rows_default_grade``
        (samples that kept their incoming grade), ``rows`` (samples emitted)
    """

    def __init__(self, config: GradeConfig | None = None) -> None:
        self.config = config or GradeConfig()
        self.counts = {"rows": 0, "steps_removed": 0, "spikes_replaced": 0, "rows_default_grade": 0}
        self._st: _Stretch | None = None  # None: no stretch in progress
        self._pend = _Pending()
        self._pts_s = np.zeros(0)
        self._pts_z = np.zeros(0)

    @property
    def pending(self) -> int:
        """Samples held back (waiting for their lookahead)."""
        return len(self._pend.tel)

    # -- public --------------------------------------------------------------
    def push(self, tel: Telemetry, elevation_m: np.ndarray) -> Telemetry:
        """Add samples (``elevation_m`` NaN where unknown); return the samples that are ready, in order."""
        z = np.asarray(elevation_m, dtype=float).reshape(-1)
        n = len(tel)
        if z.shape[0] != n:
            raise InputError(f"elevation has {z.shape[0]} samples, telemetry {n}")
        if n == 0:
            return Telemetry.empty()
        t = tel.t
        prev_t = self._st.t if self._st is not None else math.nan
        dt = np.diff(np.concatenate([[prev_t], t]))
        breaks = ~((dt >= 0) & (dt <= self.config.max_gap_s))  # NaN (no stretch yet) breaks too
        starts = np.flatnonzero(breaks).tolist()
        out = []
        bounds = sorted(set([0] + starts)) + [n]
        for a, b in zip(bounds[:-1], bounds[1:]):
            if a in starts:
                out.append(self.flush())
                self._st = _Stretch()
            out.append(self._extend(tel.slice(a, b), z[a:b]))
        return Telemetry.concat([o for o in out if len(o)])

    def flush(self) -> Telemetry:
        """End the stretch in progress (a gap, or the end of the input): emit every waiting sample."""
        if self._st is None:
            return Telemetry.empty()
        out = self._emit(final=True)
        self._st = None
        self._pts_s = np.zeros(0)
        self._pts_z = np.zeros(0)
        return out

    # -- internals ------------------------------------------------------------
    def _extend(self, tel: Telemetry, z: np.ndarray) -> Telemetry:
        """Samples of one stretch (the stretch in progress, or one just started)."""
        cfg, st = self.config, self._st
        assert st is not None
        first = math.isnan(st.t)
        t, v = tel.t, tel.speed_ms
        if first:
            inc = 0.5 * (v[1:] + v[:-1]) * np.diff(t)
            s = np.cumsum(np.concatenate([[0.0], inc]))
        else:
            inc = 0.5 * (v + np.concatenate([[st.v], v[:-1]])) * np.diff(np.concatenate([[st.t], t]))
            s = np.cumsum(np.concatenate([[st.s], inc]))[1:]
        valid = np.isfinite(z)
        zv, sv = z[valid], s[valid]
        zc = np.zeros(0)
        # the last valid sample before this chunk (a spike's too), as inside a chunk
        prev_s_z, prev_zc = (st.s_z, st.zc) if math.isnan(st.last_s) else (st.last_s, st.last_zc)
        if len(zv):
            zc = self._clean(zv, sv)
            bins = np.floor(sv / (cfg.window_m / POINTS_PER_WINDOW)).astype(np.int64)
            new = bins > np.concatenate([[st.bin], bins[:-1]])
            self._pts_s = np.concatenate([self._pts_s, sv[new]])
            self._pts_z = np.concatenate([self._pts_z, zc[new]])
            if math.isnan(st.s_first):
                st.s_first = float(sv[0])
            st.bin = int(bins[-1])
        # the last valid (s, z_clean) at or before each sample
        k = np.cumsum(valid) - 1
        tail_s = np.where(k >= 0, sv[np.maximum(k, 0)] if len(sv) else np.nan, prev_s_z)
        tail_z = np.where(k >= 0, zc[np.maximum(k, 0)] if len(zc) else np.nan, prev_zc)
        if len(zv):
            st.last_s, st.last_zc = float(sv[-1]), float(zc[-1])
        st.s, st.t, st.v = float(s[-1]), float(t[-1]), float(v[-1])
        p = self._pend
        self._pend = _Pending(
            Telemetry.concat([p.tel, tel]),
            np.concatenate([p.ps, s]),
            np.concatenate([p.tail_s, tail_s]),
            np.concatenate([p.tail_z, tail_z]),
        )
        return self._emit(final=False)

    def _clean(self, zv: np.ndarray, sv: np.ndarray) -> np.ndarray:
        """De-spiking (module docstring, step 1): the cleaned elevation of each valid sample.

        Each sample is compared with the last one accepted: within ``max_step_m`` plus a road's climb
        (``max(max_step_grade, MAX_ROAD_GRADE) * ds``) it is accepted and its climb kept; beyond, it is a
        spike: it takes the last good level plus its own climb since the spike began, and the next good
        sample climbs from the last good one -- unless the spike goes on beyond :data:`SPIKE_MAX_M`, which
        makes it a lasting offset: its step is not climbed, the climb along it is.
        """
        cfg, st = self.config, self._st
        assert st is not None
        have = not math.isnan(st.z_raw)
        z0 = np.concatenate([[st.z_raw], zv]) if have else zv
        s0 = np.concatenate([[st.s_z], sv]) if have else sv
        dz, ds = np.diff(z0), np.diff(s0)
        if math.isnan(st.spike_z) and np.all(np.abs(dz) <= cfg.max_step_m + cfg.max_step_grade * ds):
            base = st.zc if have else zv[0]  # the common case: no artefact, every climb kept
            zc = (
                np.cumsum(np.concatenate([[base], dz]))[1:]
                if have
                else np.cumsum(np.concatenate([[base], dz]))
            )
            st.z_raw, st.s_z, st.zc = float(zv[-1]), float(sv[-1]), float(zc[-1])
            return zc
        zc = np.empty(len(zv))
        ref_z, ref_s, ref_c = st.z_raw, st.s_z, st.zc
        r_z, r_s, q_z, q_s = st.spike_z, st.spike_s, st.spike_last_z, st.spike_last_s

        def near(a: float, sa: float, b: float, sb: float) -> bool:  # within a road's climb of each other
            return abs(a - b) <= cfg.max_step_m + max(cfg.max_step_grade, MAX_ROAD_GRADE) * abs(sa - sb)

        for i in range(len(zv)):
            zi, si = float(zv[i]), float(sv[i])
            if math.isnan(ref_z):
                ref_z, ref_s, ref_c = zi, si, zi
            elif near(zi, si, ref_z, ref_s):
                ref_c += zi - ref_z
                ref_z, ref_s, r_z, r_s = zi, si, math.nan, math.nan
            else:
                if math.isnan(r_z) or not near(zi, si, q_z, q_s):  # a new level: a spike begins
                    r_z, r_s = zi, si
                q_z, q_s = zi, si
                if si - r_s <= SPIKE_MAX_M:  # the spike's own climb on the last good level, ref kept
                    zc[i] = ref_c + (zi - r_z)
                    self.counts["spikes_replaced"] = self.counts.get("spikes_replaced", 0) + 1
                    continue
                # a lasting offset: its step is not climbed, the climb along the new level is
                ref_c += zi - r_z
                ref_z, ref_s, r_z, r_s = zi, si, math.nan, math.nan
                self.counts["steps_removed"] += 1
            zc[i] = ref_c
        st.z_raw, st.s_z, st.zc = ref_z, ref_s, ref_c
        st.spike_z, st.spike_s, st.spike_last_z, st.spike_last_s = r_z, r_s, q_z, q_s
        return zc

    def _emit(self, final: bool) -> Telemetry:
        """Emit the waiting samples whose lookahead is complete (all of them if ``final``)."""
        cfg, st, p = self.config, self._st, self._pend
        assert st is not None  # both callers, flush() and _extend(), have a stretch in progress
        n = len(p.tel)
        if n == 0:
            return Telemetry.empty()
        if cfg.mode == "trailing":
            j = np.arange(n)
        else:
            h = 0.5 * cfg.window_m
            j = np.minimum(
                np.searchsorted(p.ps, p.ps + h, side="left"),
                np.searchsorted(p.tel.t, p.tel.t + cfg.max_lookahead_s, side="left"),
            )
        r = n if final else int(np.count_nonzero(j < n))  # j is non-decreasing: the ready rows are a prefix
        if r == 0:
            return Telemetry.empty()
        j = np.minimum(j[:r], n - 1)
        ts, tz, s = p.tail_s[j], p.tail_z[j], p.ps[:r]
        if cfg.mode == "trailing":
            hi = ts
            lo = np.maximum(ts - cfg.window_m, st.s_first)
        else:
            hi = np.minimum(s + h, ts)
            lo = np.maximum(s - h, st.s_first)
        span = hi - lo
        ok = np.isfinite(ts) & (span >= max(cfg.min_span_m, 1e-9))
        grade = np.array(p.tel.grade_deg[:r])
        if ok.any():
            dz = self._z_at(hi[ok], ts[ok], tz[ok]) - self._z_at(lo[ok], ts[ok], tz[ok])
            grade[ok] = np.rad2deg(np.arctan(dz / span[ok]))
        self.counts["rows"] += r
        self.counts["rows_default_grade"] += int(r - np.count_nonzero(ok))
        ready = p.tel.slice(0, r)
        ready.grade_deg = grade
        self._pend = _Pending(p.tel.slice(r, n), p.ps[r:], p.tail_s[r:], p.tail_z[r:])
        self._prune()
        return ready

    def _z_at(self, x: np.ndarray, tail_s: np.ndarray, tail_z: np.ndarray) -> np.ndarray:
        """Profile elevation at ``x`` using only the points before each tail, then the tail itself.

        The points a sample may use are those laid down by the samples up to
        its lookahead end, whose last valid elevation is (tail_s, tail_z):
        the committed points with s < tail_s, and the tail.  So the value
        does not depend on how much input has arrived since.
        """
        ps, pz = self._pts_s, self._pts_z
        m = np.searchsorted(ps, tail_s, side="left")  # points strictly before the tail
        last = np.maximum(m - 1, 0)
        inside = (m > 0) & (x <= ps[last]) if len(ps) else np.zeros(len(x), dtype=bool)
        out = np.empty(len(x))
        if inside.any():
            out[inside] = np.interp(x[inside], ps, pz)
        o = ~inside
        if o.any():
            if len(ps):
                s0 = np.where(m[o] > 0, ps[last[o]], tail_s[o])
                z0 = np.where(m[o] > 0, pz[last[o]], tail_z[o])
            else:
                s0, z0 = tail_s[o], tail_z[o]
            w = np.where(tail_s[o] > s0, (x[o] - s0) / np.where(tail_s[o] > s0, tail_s[o] - s0, 1.0), 1.0)
            out[o] = z0 + w * (tail_z[o] - z0)
        return out

    def _prune(self) -> None:
        """Drop profile points no waiting or future sample can reach (keep one before the reach)."""
        if self._st is None or not len(self._pts_s):
            return
        if self.config.mode == "trailing":  # a later sample's window ends at its last valid elevation
            reach = min(self._st.s, self._st.s_z) - self.config.window_m
        else:  # a waiting or later sample's window starts at its own distance - w/2
            reach = (
                float(self._pend.ps[0]) if len(self._pend.ps) else self._st.s
            ) - 0.5 * self.config.window_m
        k = int(np.searchsorted(self._pts_s, reach, side="right")) - 1  # last point at or before the reach
        if k > 0:
            self._pts_s, self._pts_z = self._pts_s[k:], self._pts_z[k:]

    # -- checkpointing --------------------------------------------------------
    def state_dict(self) -> dict:
        """Plain-number state (JSON round-trips exactly; NaN and inf as JSON's NaN/Infinity)."""
        p = self._pend
        return {
            "stretch": None if self._st is None else vars(self._st).copy(),
            "points": [self._pts_s.tolist(), self._pts_z.tolist()],
            "pending": {
                "tel": {f.name: getattr(p.tel, f.name).tolist() for f in fields(Telemetry)},
                **{k: getattr(p, k).tolist() for k in _PENDING_KEYS},
            },
            "counts": dict(self.counts),
        }

    def load_state_dict(self, d: dict) -> None:
        st = d["stretch"]
        self._st = (
            None
            if st is None
            else _Stretch(
                **cast(dict[str, Any], {k: (int(v) if k == "bin" else float(v)) for k, v in st.items()})
            )
        )
        self._pts_s = np.array(d["points"][0], dtype=float)
        self._pts_z = np.array(d["points"][1], dtype=float)
        pd = d["pending"]
        tel = Telemetry(  # the optional fields may be absent (a checkpoint written before soc_pct existed)
            **{
                f.name: np.array(pd["tel"][f.name], dtype=float)
                for f in fields(Telemetry)
                if f.name in pd["tel"] or f.name not in _OPTIONAL_TEL
            }
        )
        self._pend = _Pending(tel, *(np.array(pd[k], dtype=float) for k in _PENDING_KEYS))
        self.counts = {k: int(v) for k, v in d["counts"].items()}
