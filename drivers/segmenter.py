"""Telemetry -> unit-distance :class:`~gbe_filters.model.segment.Segment` (streaming, chunk-invariant).

Battery power and speed are integrated with the trapezoid rule between
consecutive samples (power and speed linear in between).  A segment ends
exactly where the integrated distance reaches ``segment_m`` (default 500 m, the
paper's unit distance d_u): the crossing interval is split at the time where
the (quadratic) distance of the linearly varying speed hits the boundary, and
every integral is split at the same point, so segment sums add up to the
totals exactly.

Steady-state correction (the model of eq (5)/(10) is steady-state): the
battery energy of a segment is corrected by the change of kinetic energy,

    E_steady = E_batt - 0.5 m (v_end^2 - v_start^2)                (default)

with m the segment's mean mass.  Regeneration: ``E_batt`` is the *net* battery
energy (discharge positive; energy recovered while braking counts negative and
is also reported as ``regen_j``, the trapezoid of max(-P, 0) between samples --
within an interval where P changes sign that is slightly more than the exact
integral of a linear P; the net energy is exact).  The kinetic-energy term assumes the energy
of a speed change is bought and recovered at the battery without loss; set
``eta_drive`` / ``eta_regen`` < 1 to charge a gain of kinetic energy as
dKE / eta_drive and to credit a loss only as dKE * eta_regen.  Segments whose
speed varies too much to count as steady -- relative range (v_max - v_min) /
v_mean above ``max_speed_range`` -- or whose mean speed is below
``min_speed_ms`` are flagged (``steady=False``) or dropped
(``unsteady="drop"``); both are counted by reason.

Time gaps longer than ``max_gap_s`` between samples are not integrated; the
segment in progress is discarded (counted as ``broken``) and a new one starts
after the gap.

Bounded work per input: samples outside physical limits
(:data:`SAMPLE_LIMITS`: speed, power, temperature, mass, grade, wind) are
dropped before integration and counted (``samples_out_of_range``), and
``segment_m`` is bounded (:data:`SEGMENT_M_RANGE`), so one interval (at most
``max_gap_s`` long) crosses at most ``150 m/s * max_gap_s / segment_m``
segment boundaries whatever the values.

Sampling variance of the measured energy (``Segment.sampling_var_j2``): the
trapezoid of instantaneous power samples is itself an estimate of the energy,
whose error grows with the spacing of the samples and the power's variation
between them (on LeafSpy's rows, 4-14 s apart, it is a large part of a 500 m
segment's scatter).  Its variance is the *estimation variance* of a line
integral from point samples (geostatistics: Matheron; Journel & Huijbregts,
*Mining Geostatistics*, ch. III): for a process with stationary increments and
variogram ``gamma(u) = 1/2 E[(P(t + u) - P(t))^2]``, the error of the
trapezoid over one interval of length ``h`` has the variance

    Var(e) = 2 int_0^h u gamma(u) du - h^2 gamma(h) / 2                  (S1)

(0 for a linear power, ``h^2 gamma / 2`` for power uncorrelated at the
spacing, ``D h^3 / 12`` for a random walk).  For a power-law variogram
``gamma(u) = A u^beta`` (a fractional Brownian motion, ``0 <= beta <= 2``)
it is ``c(beta) h^2 gamma(h)`` with

    c(beta) = (2 - beta) / (2 (beta + 2))                                (S2)

The segment's own samples give both: ``gamma(h_i)`` by the interval's squared
increment ``(P_i - P_(i-1))^2 / 2`` (the successive-difference estimator of
systematic sampling) and ``beta`` by the ratio of the mean squared lag-2 and
lag-1 increments, ``beta = ln(m_2 / m_1) / (mean ln span_2 - mean ln span_1)``
(``ln 2`` for even spacing), clipped to [0, 2]; where it cannot be estimated
(no lag-2 pair, no variation) ``beta = 0`` (the largest ``c`` of a
non-decreasing variogram).  Summed over the segment's intervals, the errors
taken as independent between intervals::

    sampling_var_j2 = c(beta) sum_i h_i^2 (P_i - P_(i-1))^2 / 2          (S3)

An interval split at a segment boundary gives each side its share of the
interval's terms in proportion to time.  Dense samples give a negligible
variance (10 Hz: ``h = 0.1 s``), two samples 10 s apart across a power step a
large one.  Nothing here is fitted to any vehicle or logger.

The battery's state of charge (``Telemetry.soc_pct``, NaN where unknown; a
value outside 0-100 % is taken as unknown, never as a reason to drop the
sample) is carried per sample to the trace model, where it tapers the
regeneration limit of a vehicle with a taper (:mod:`gbe_filters.model.regen`).

The state between chunks is a handful of floats (:meth:`Segmenter.state_dict`),
and every accumulation is sequential, so feeding the telemetry in any chunking
gives bit-identical segments and totals.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import cast

import numpy as np

from gbe_filters.errors import InputError
from gbe_filters.model.device import WARMUP_LOOKAHEAD_S, WARMUP_PARK_S
from gbe_filters.model.greybox import N_PARAMS
from gbe_filters.model.physics import UNIT_DISTANCE_M
from gbe_filters.model.segment import Segment
from gbe_filters.model.trace import (
    DEVICE,
    GROSS,
    KINETIC,
    KNOWN,
    LAW,
    LAW_MEASURED,
    LAW_MEASURED_J,
    N_TRACE,
    REGEN_KNOWN,
    REGEN_REGRESSOR,
    TAPER_J,
    WARMUP_J,
    TraceModel,
)

from .telemetry import Telemetry

# integrated quantities, in this order in the cumulative vector
_Q = ("dist", "energy", "regen", "time", "temp", "mass", "grade", "wind")
REGRESSORS = ("trace", "mean-speed")
"""Segment regressors: integrated along the speed trace (:mod:`gbe_filters.model.trace`) or the paper's mean speed."""

SEGMENT_M_RANGE = (1.0, 100_000.0)
"""Segment lengths accepted (m)."""

MAX_GAP_S_LIMIT = 3600.0
"""Largest ``max_gap_s`` accepted (s)."""

SAMPLE_LIMITS = np.array(
    [
        (-np.inf, np.inf),  # t (finite is checked separately)
        (-150.0, 150.0),  # speed, m/s
        (-1e7, 1e7),  # battery power, W (2000 V x 5000 A)
        (-80.0, 100.0),  # temperature, degC
        (50.0, 100_000.0),  # mass, kg
        (-45.0, 45.0),  # grade, deg
        (-100.0, 100.0),  # wind, m/s
    ]
)
"""Physical range of the sample columns (t, v, P, T, m, grade, wind); samples outside are dropped, counted."""

DEVICE_POWER_LIMIT_W = 1e6
"""A measured HVAC + auxiliary power beyond this is taken as not measured (the model's device terms apply)."""

SOC_RANGE_PCT = (0.0, 100.0)
"""A state of charge outside this range (percent) is taken as unknown (no taper)."""

N_COLUMNS = 10
"""Columns of the sample matrix: t, v, P, T, m, grade, wind, device power, state of charge, cabin temperature."""

N_SAMPLING = 7
"""Per-interval sums behind a segment's sampling variance (S3): h^2 dP^2 / 2; lag-1 dP^2, count, ln h; lag-2
squared increment, count, ln span."""


def sampling_c(beta: float) -> float:
    """``c(beta) = (2 - beta) / (2 (beta + 2))`` (S2): trapezoid error variance per ``h^2 gamma(h)``.

    Parameters
    ----------
    beta : float
        Exponent of a power-law variogram ``gamma(u) = A u^beta``, clipped to [0, 2].

    Returns
    -------
    float
        1/2 for a power uncorrelated at the sample spacing (``beta = 0``), 1/6 for a random walk
        (``beta = 1``), 0 for a smooth (linear) power (``beta = 2``).
    """
    b = min(max(float(beta), 0.0), 2.0)
    return (2.0 - b) / (2.0 * (b + 2.0))


def sampling_variance(sums: np.ndarray | list[float]) -> float:
    """A segment's sampling variance (J^2) from its per-interval sums (see the module docstring, S1-S3).

    Parameters
    ----------
    sums : array of :data:`N_SAMPLING` floats
        Over the segment's intervals: ``sum h^2 dP^2 / 2``; ``sum dP^2``, the number of intervals with
        ``h > 0`` and ``sum ln h`` over them; ``sum (P_i - P_(i-2))^2``, the number of such lag-2 pairs and
        ``sum ln (h_i + h_(i-1))`` over them.

    Returns
    -------
    float
        ``c(beta) sum h^2 dP^2 / 2`` with ``beta`` from the lag-2 / lag-1 ratio (0 where it cannot be estimated).
    """
    q, s1, n1, l1, s2, n2, l2 = (float(x) for x in sums)
    if not (q > 0.0 and math.isfinite(q)):
        return 0.0
    beta = 0.0
    if n1 > 0.0 and n2 > 0.0 and s1 > 0.0 and s2 > 0.0:
        dl = l2 / n2 - l1 / n1
        if dl > 1e-9:
            beta = math.log((s2 / n2) / (s1 / n1)) / dl
    if not math.isfinite(beta):
        beta = 0.0
    return sampling_c(beta) * q


@dataclass(frozen=True)
class SegmenterConfig:
    """Segmentation settings (see module docstring)."""

    segment_m: float = UNIT_DISTANCE_M  # one segment = the model's unit distance (paper: 500 m)
    max_speed_range: float = 0.6
    min_speed_ms: float = 1.0
    unsteady: str = "flag"  # "flag" or "drop"
    ke_correction: bool = True
    eta_drive: float = 1.0
    eta_regen: float = 1.0
    max_gap_s: float = 5.0
    regressor: str = "trace"  # "trace" (with a TraceModel) or "mean-speed" (the paper's)

    def __post_init__(self) -> None:
        if self.regressor not in REGRESSORS:
            raise InputError(f"regressor must be one of {', '.join(REGRESSORS)} (got {self.regressor!r})")
        lo, hi = SEGMENT_M_RANGE
        if not (math.isfinite(self.segment_m) and lo <= self.segment_m <= hi):
            raise InputError(f"segment length must be in [{lo:g}, {hi:g}] m (got {self.segment_m})")
        if self.unsteady not in ("flag", "drop"):
            raise InputError(f"unsteady must be 'flag' or 'drop' (got {self.unsteady!r})")
        if not (0 < self.eta_drive <= 1 and 0 < self.eta_regen <= 1):
            raise InputError("eta_drive and eta_regen must be in (0, 1]")
        if not self.max_speed_range > 0:
            raise InputError(f"max_speed_range must be > 0 (got {self.max_speed_range})")
        if not 0 < self.max_gap_s <= MAX_GAP_S_LIMIT:  # a CSV profile's [segmenter] max_gap_s, or --max-gap
            raise InputError(
                f"max_gap_s (the time-gap limit) must be in (0, {MAX_GAP_S_LIMIT:g}] s, got {self.max_gap_s:g}"
            )


@dataclass
class SegmenterCounts:
    """What the segmenter produced and rejected."""

    segments: int = 0  # completed segments (steady or not)
    steady: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: {"unsteady": 0, "slow": 0, "nonfinite": 0})
    broken: int = 0  # partial segments discarded at a time gap
    gaps: int = 0
    gap_s: float = 0.0  # their summed duration, forward steps only (s)
    samples_nonfinite: int = 0  # telemetry samples with a NaN/inf field (e.g. V*I overflowing), dropped
    samples_out_of_range: int = 0  # finite but outside SAMPLE_LIMITS (a corrupt value), dropped


def kinetic_correction(
    mass: float, v_start: float, v_end: float, eta_drive: float = 1.0, eta_regen: float = 1.0
) -> float:
    """Battery energy attributed to the change of kinetic energy (J), to subtract from E_batt."""
    dke = 0.5 * mass * (v_end * v_end - v_start * v_start)
    return dke / eta_drive if dke > 0 else dke * eta_regen


class Segmenter:
    """Streaming segmenter: :meth:`push` telemetry chunks, get completed segments.

    The trace regressor (``SegmenterConfig.regressor="trace"``, the default) needs the model's
    :class:`~gbe_filters.model.trace.TraceModel`: ``Segmenter(config, TraceModel.from_model(model))``, as the
    replay pipeline builds it.  Without one the segments carry only their mean speed and environment (the
    paper's mean-speed regressor; :attr:`trace` is None) -- on a stop-and-go drive several times less accurate.

    Attributes
    ----------
    totals : dict
        Integrals over everything pushed (distance_m, energy_out_j net
        discharge-positive, regen_j >= 0, duration_s), including the
        unfinished last segment.
    counts : SegmenterCounts
    """

    def __init__(self, config: SegmenterConfig | None = None, trace: TraceModel | None = None) -> None:
        self.config = config or SegmenterConfig()
        self.trace = trace if self.config.regressor == "trace" else None
        self.counts = SegmenterCounts()
        self._prev: np.ndarray | None = None  # last sample: t, v, p, T, m, g, w, device power, SOC, cabin
        self._cum = np.zeros(len(_Q))  # running integrals (since the last rebase)
        self._base = np.zeros(len(_Q))  # the integrals before the last rebase (totals = base + running)
        self._cum2 = np.zeros(N_TRACE + 1 if self.trace is not None else 0)  # trace integrals + measured time
        self._cumq = np.zeros(N_SAMPLING)  # running sums behind the sampling variance (S3)
        self._pp: tuple[float, float] | None = (
            None  # (t, P) of the sample before the last, same gap-free stretch
        )
        self._seg: dict | None = None  # start of the segment in progress
        self._scratch: tuple[np.ndarray, np.ndarray] | None = None  # trace work buffers, reused across chunks
        self._warm: tuple[float, float] | None = None  # cabin warm-up of the trip: (start time, energy J)
        self._warm_wait: float | None = None  # a trip's start while its cabin reading is awaited

    # -- public --------------------------------------------------------------
    @property
    def totals(self) -> dict[str, float]:
        c = self._base + self._cum
        return {
            "distance_m": float(c[0]),
            "energy_out_j": float(c[1]),
            "regen_j": float(c[2]),
            "duration_s": float(c[3]),
        }

    def rebase(self) -> None:
        """Start the running integrals again at 0 (totals kept): a new log is a new stream.

        The segments are differences of the running integrals; restarted at each log, a log's segments
        are computed as a fresh segmenter computes them, to the last bit (so a replay of several logs
        and one replay per log, continued from the saved model, predict the same).  A segment in
        progress is moved along (a new log starts after a time gap, which ends it anyway).
        """
        if self._seg is not None:
            self._seg["cum"] = self._seg["cum"] - self._cum
            if "cum2" in self._seg:
                self._seg["cum2"] = self._seg["cum2"] - self._cum2
            self._seg["cumq"] = self._seg["cumq"] - self._cumq
        self._base = self._base + self._cum
        self._cum = np.zeros_like(self._cum)
        self._cum2 = np.zeros_like(self._cum2)
        self._cumq = np.zeros_like(self._cumq)

    def partial(self) -> dict[str, float]:
        """Distance and energy of the segment in progress (part of the totals)."""
        if self._seg is None:
            return {"distance_m": 0.0, "energy_j": 0.0}
        c, s = self._cum, self._seg["cum"]
        return {"distance_m": float(c[0] - s[0]), "energy_j": float(c[1] - s[1])}

    def push(self, tel: Telemetry) -> list[Segment]:
        """Integrate a chunk; return the segments completed in it (dropped ones excluded)."""
        if not isinstance(tel, Telemetry):
            raise InputError(
                f"Segmenter.push takes Telemetry (a log reader's chunks, or Telemetry(...)), got {type(tel).__name__}"
            )
        n = len(tel)
        if n == 0:
            return []
        x = np.stack(
            [
                tel.t,
                tel.speed_ms,
                tel.power_w,
                tel.temperature_c,
                tel.mass_kg,
                tel.grade_deg,
                tel.wind_ms,
                self._device_power(tel),
                np.asarray(tel.soc_pct, dtype=float)
                if tel.soc_pct is not None
                else np.full(len(tel.t), np.nan),
                tel.cabin_c if tel.cabin_c is not None else np.full(n, np.nan),
            ],
            axis=1,
        )
        finite = np.all(np.isfinite(x[:, :7]), axis=1)  # the measured device power may be NaN (not measured)
        if not finite.all():  # never integrate a non-finite sample: it would poison every later total
            self.counts.samples_nonfinite += int(np.count_nonzero(~finite))
            x = x[finite]
            if len(x) == 0:
                return []
        inside = np.all((x[:, :7] >= SAMPLE_LIMITS[:, 0]) & (x[:, :7] <= SAMPLE_LIMITS[:, 1]), axis=1)
        x[np.abs(x[:, 7]) > DEVICE_POWER_LIMIT_W, 7] = np.nan  # an absurd measured device power: not measured
        x[~((x[:, 8] >= SOC_RANGE_PCT[0]) & (x[:, 8] <= SOC_RANGE_PCT[1])), 8] = np.nan  # SOC: unknown
        if not inside.all():  # one absurd finite value would make one interval cross ~1e35 boundaries
            self.counts.samples_out_of_range += int(np.count_nonzero(~inside))
            x = x[inside]
            if len(x) == 0:
                return []
        pp = self._pp  # the sample before x[0] (the carried one) in its stretch: lag-2 pairs across chunks
        if self._prev is not None:
            x = np.concatenate([self._prev[None, :], x])
        else:
            pp = (
                None  # the stream's first sample: a trip starts (warm-up from the cabin's logged temperature)
            )
            self._begin_warmup(x[0], parked=False)
        out: list[Segment] = []
        dt = np.diff(x[:, 0])
        gap = (dt > self.config.max_gap_s) | ~np.isfinite(dt) | (dt < 0)
        cuts = np.flatnonzero(gap)
        lo: int | np.integer = 0
        for c in list(cuts) + [None]:
            hi = len(x) if c is None else c + 1
            if lo > 0 and np.isfinite(dt[lo - 1]) and dt[lo - 1] >= WARMUP_PARK_S:
                self._begin_warmup(x[lo], parked=True)  # after a long park the cabin is at ambient
            if self._warm_wait is not None:
                self._find_cabin(x[lo:hi])
            if hi - lo >= 1:
                if self._seg is None:
                    self._start(x[lo])
                self._run(x[lo:hi], out, pp if lo == 0 else None)
            if c is not None:  # interval c -> c+1 is a gap
                self.counts.gaps += 1
                # the time not integrated: a clock that steps back (the next log starts earlier) is a gap
                # of no duration, not a negative one
                self.counts.gap_s += float(dt[c]) if np.isfinite(dt[c]) and dt[c] > 0 else 0.0
                if self._seg is not None and self._cum[0] > self._seg["cum"][0]:
                    self.counts.broken += 1
                self._seg = None
                lo = c + 1
        self._prev = x[-1].copy()
        self._pp = (float(x[-2, 0]), float(x[-2, 2])) if len(x) >= 2 and not gap[-1] else None
        return out

    # -- internals ------------------------------------------------------------
    def _device_power(self, tel: Telemetry) -> np.ndarray:
        """Measured HVAC + auxiliary power per sample (NaN where the HVAC power is not measured).

        A measured HVAC power without a measured auxiliary power takes the
        vehicle's auxiliary base power beside it.
        """
        hv = np.asarray(tel.hvac_w, dtype=float)
        if self.trace is None:
            return np.full(hv.shape, np.nan)
        aux = np.asarray(tel.aux_w, dtype=float) if tel.aux_w is not None else np.full(hv.shape, np.nan)
        return hv + np.where(np.isfinite(aux), aux, self.trace.aux_w)

    def _begin_warmup(self, s: np.ndarray, parked: bool) -> None:
        """A trip starts at sample ``s``: the cabin warm-up still to draw (device-law vehicles).

        The cabin's start temperature is the logged one (column 9), else the
        ambient after a park of at least :data:`WARMUP_PARK_S`, else the set-point (none).
        """
        tr = self.trace
        self._warm_wait = None
        if tr is None or tr.device is None or tr.warmup.capacity_j_per_k == 0.0:
            return
        cabin = float(s[9])
        if not math.isfinite(cabin) and parked:
            cabin = float(s[3])
        if not math.isfinite(cabin):  # the log may read the cabin a little later: wait for it
            self._warm, self._warm_wait = None, float(s[0])
            return
        total = tr.warmup.energy_j(cabin, tr.device.setpoint_c)
        self._warm = (float(s[0]), total) if total > 0.0 else None

    def _find_cabin(self, x: np.ndarray) -> None:
        """The first cabin reading within :data:`WARMUP_LOOKAHEAD_S` of a trip's start starts its warm-up (there)."""
        t0 = self._warm_wait
        if t0 is None or self.trace is None or self.trace.device is None:
            return
        near = x[:, 0] <= t0 + WARMUP_LOOKAHEAD_S
        hit = np.flatnonzero(near & np.isfinite(x[:, 9]))
        if hit.size:
            row = x[hit[0]]
            total = self.trace.warmup.energy_j(float(row[9]), self.trace.device.setpoint_c)
            self._warm = (float(row[0]), total) if total > 0.0 else None
            self._warm_wait = None
        elif not near[-1]:
            self._warm_wait = None  # no reading near the start: the set-point (no warm-up)

    def _warmup_rate(self, t: np.ndarray, dt: np.ndarray) -> np.ndarray | None:
        """Warm-up power (W) per interval of the samples at times ``t`` (None when no warm-up is due)."""
        if self._warm is None or self.trace is None:
            return None
        t0, total = self._warm
        drawn = self.trace.warmup.drawn_j(total, t - t0)
        if drawn[0] >= total:
            return None
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(dt > 0, np.diff(drawn) / dt, 0.0)

    def _start(self, s: np.ndarray) -> None:
        v = float(s[1])
        self._seg = {
            "cum": self._cum.copy(),
            "cumq": self._cumq.copy(),
            "t": float(s[0]),
            "v": v,
            "vmin": v,
            "vmax": v,
        }
        if self.trace is not None:
            self._seg["cum2"] = self._cum2.copy()

    def _run(self, x: np.ndarray, out: list[Segment], pp: tuple[float, float] | None = None) -> None:
        """Integrate samples x[0..K] (x[0] already accounted as a sample) without gaps.

        ``pp``: (t, P) of the sample before x[0] in the same gap-free stretch (None: x[0] starts it).
        """
        if len(x) < 2:
            return
        cfg = self.config
        t, v, p = x[:, 0], x[:, 1], x[:, 2]
        dt = np.diff(t)
        Z = _sampling_terms(t, p, dt, pp)  # per interval (N_SAMPLING, K)
        cumq = np.empty((N_SAMPLING, len(t)))
        cumq[:, 0] = self._cumq
        cumq[:, 1:] = Z
        np.cumsum(cumq, axis=1, out=cumq)  # sequential along time: chunk-invariant
        r = np.maximum(-p, 0.0)
        # quantities in rows (8, K + 1): the running sums are contiguous (a column-wise cumsum is 5x slower)
        Y = np.stack((v, p, r, np.ones_like(t), x[:, 3], x[:, 4], x[:, 5], x[:, 6]))
        cum = np.empty_like(Y)
        cum[:, 0] = self._cum
        np.multiply(0.5 * (Y[:, 1:] + Y[:, :-1]), dt, out=cum[:, 1:])  # trapezoids
        np.cumsum(cum, axis=1, out=cum)  # sequential along time: chunk-invariant
        rates = cum2 = None
        if self.trace is not None:
            cols = [np.ascontiguousarray(x[:, c]) for c in range(3, 8)]  # T, m, grade, wind, device power
            # column 0: the carried integrals; then each interval's contributions (rate x dt, one row per quantity)
            c2, cs = self._trace_buffers(len(dt) + 1)
            c2[:, 0] = self._cum2
            rates = c2[:, 1:]
            soc = np.ascontiguousarray(x[:, 8])
            self.trace.interval_rates_t(  # type: ignore[misc]  # *cols: the 5 columns
                t, v, *cols, out=rates[:N_TRACE], warmup_w=self._warmup_rate(t, dt), soc_pct=soc
            )
            dev = rates[DEVICE]
            np.isfinite(dev, out=rates[N_TRACE])  # + measured time
            dev[np.isnan(dev)] = 0.0
            rates *= dt  # the contributions (c2 itself stays: cumsum writes a new array)
            cum2 = np.cumsum(c2, axis=1, out=cs).T  # sequential along the trace: chunk-invariant
        seg = self._seg
        assert seg is not None  # process() starts a segment before it runs samples
        dist = cum[0]
        first = 0  # first sample index belonging to the segment in progress
        while True:
            boundary = seg["cum"][0] + cfg.segment_m
            if not dist[-1] >= boundary:
                break
            j = int(np.searchsorted(dist, boundary, side="left"))
            j = min(max(j, 1), len(x) - 1)
            rem = boundary - cum[0, j - 1]
            h = dt[j - 1]
            b = h * v[j - 1]
            a = 0.5 * h * (v[j] - v[j - 1])
            den = b + math.sqrt(max(b * b + 4.0 * a * rem, 0.0))
            alpha = min(max(2.0 * rem / den, 0.0), 1.0) if den > 0 else 1.0
            y0, y1 = Y[:, j - 1], Y[:, j]
            at_b = cum[:, j - 1] + h * (y0 * alpha + 0.5 * (y1 - y0) * alpha * alpha)
            at_b[0] = boundary
            v_b = float(v[j - 1] + alpha * (v[j] - v[j - 1]))
            t_b = float(t[j - 1] + alpha * h)
            inside = v[first:j]
            vmin = min(seg["vmin"], v_b, float(inside.min()) if len(inside) else math.inf)
            vmax = max(seg["vmax"], v_b, float(inside.max()) if len(inside) else -math.inf)
            at_b2 = (
                None if cum2 is None else cum2[j - 1] + cast(np.ndarray, rates)[:, j - 1] * alpha
            )  # set with cum2
            at_bq = cumq[:, j - 1] + Z[:, j - 1] * alpha  # the split interval's terms in proportion to time
            self._emit(seg, at_b, v_b, vmin, vmax, out, at_b2, at_bq)
            seg = {"cum": at_b, "cumq": at_bq, "t": t_b, "v": v_b, "vmin": v_b, "vmax": v_b}
            if at_b2 is not None:
                seg["cum2"] = at_b2
            first = j
        rest = v[max(first, 1) :]
        if len(rest):
            seg["vmin"] = min(seg["vmin"], float(rest.min()))
            seg["vmax"] = max(seg["vmax"], float(rest.max()))
        self._seg = seg
        self._cum = cum[:, -1].copy()
        self._cumq = cumq[:, -1].copy()
        if cum2 is not None:
            self._cum2 = cum2[-1].copy()

    def _trace_buffers(self, width: int) -> tuple[np.ndarray, np.ndarray]:
        """Views (N_TRACE + 1, width) of two work arrays kept between chunks (no fresh pages per chunk)."""
        buf = self._scratch
        if buf is None or buf[0].shape[1] < width:
            cap = width + width // 4  # slack: the next chunk is usually about as long
            buf = self._scratch = (np.empty((N_TRACE + 1, cap)), np.empty((N_TRACE + 1, cap)))
        return buf[0][:, :width], buf[1][:, :width]

    def _emit(
        self,
        seg: dict,
        end: np.ndarray,
        v_end: float,
        vmin: float,
        vmax: float,
        out: list[Segment],
        end2: np.ndarray | None = None,
        endq: np.ndarray | None = None,
    ) -> None:
        cfg = self.config
        d = end - seg["cum"]
        qvar = sampling_variance(endq - seg["cumq"]) if endq is not None else 0.0
        dist, e_batt, regen, dur = (float(x) for x in d[:4])
        temp, mass, grade, wind = (float(x) / dur if dur > 0 else math.nan for x in d[4:8])
        speed = dist / dur if dur > 0 else math.nan
        e = e_batt
        trace: dict = {}
        if end2 is not None:  # the trace regressor carries the kinetic energy: no steady-state correction
            d2 = end2 - seg["cum2"]
            measured = d2[N_TRACE] >= (1.0 - 1e-9) * dur
            trace = {
                "regressor": tuple(d2[:N_PARAMS].tolist()),
                "known_j": float(d2[KNOWN]),
                "device_j": float(d2[DEVICE]) if measured else math.nan,
                "regen_regressor": tuple(d2[REGEN_REGRESSOR].tolist()),
                "kinetic_j": float(d2[KINETIC]),
                "regen_known_j": float(d2[REGEN_KNOWN]),
                "gross_j": float(d2[GROSS]),
                "device_s": float(d2[N_TRACE]),
                "taper_j": float(d2[TAPER_J]),
            }
            if self.trace is not None and self.trace.device is not None:
                trace["law_regressor"] = tuple(d2[LAW].tolist())
                trace["law_measured_regressor"] = tuple(d2[LAW_MEASURED].tolist())
                trace["law_measured_j"] = float(d2[LAW_MEASURED_J])
                trace["warmup_j"] = float(d2[WARMUP_J])
        elif cfg.ke_correction:
            e -= kinetic_correction(mass, seg["v"], v_end, cfg.eta_drive, cfg.eta_regen)
        reason = None
        vals = (dist, dur, speed, e, temp, mass, grade, wind)
        if not all(math.isfinite(x) for x in vals):
            reason = "nonfinite"
        elif speed < cfg.min_speed_ms:
            reason = "slow"
        elif (vmax - vmin) / speed > cfg.max_speed_range:
            reason = "unsteady"
        self.counts.segments += 1
        if reason is None:
            self.counts.steady += 1
        else:
            self.counts.rejected[reason] += 1
        if reason is not None and cfg.unsteady == "drop":
            return
        out.append(
            Segment(
                distance_m=dist,
                duration_s=dur,
                speed_ms=speed,
                energy_j=e,
                temperature_c=temp,
                mass_kg=mass,
                grade_deg=grade,
                wind_ms=wind,
                t_start=seg["t"],
                regen_j=regen,
                steady=reason is None,
                sampling_var_j2=qvar,
                **trace,
            )
        )

    # -- checkpointing --------------------------------------------------------
    def state_dict(self) -> dict:
        """Plain-number state (JSON round-trips exactly)."""
        seg = None
        if self._seg is not None:
            seg = {
                **self._seg,
                "cum": [float(x) for x in self._seg["cum"]],
                "cumq": [float(x) for x in self._seg["cumq"]],
            }
            if "cum2" in self._seg:
                seg["cum2"] = [float(x) for x in self._seg["cum2"]]
        return {
            "prev": None if self._prev is None else [float(x) for x in self._prev],
            "cum": [float(x) for x in self._cum],
            "base": [float(x) for x in self._base],
            "cum2": [float(x) for x in self._cum2],
            "cumq": [float(x) for x in self._cumq],
            "pp": None if self._pp is None else list(self._pp),
            "seg": seg,
            "counts": asdict(self.counts),
            "warm": None if self._warm is None else list(self._warm),
            "warm_wait": self._warm_wait,
        }

    def load_state_dict(self, d: dict) -> None:
        prev = None if d["prev"] is None else np.array(d["prev"], dtype=float)
        if prev is not None and prev.shape == (
            N_COLUMNS - 2,
        ):  # a state from before the SOC and cabin columns
            prev = np.append(prev, [np.nan, np.nan])
        if prev is not None and prev.shape != (N_COLUMNS,):
            raise ValueError(f"segmenter state has {prev.size} sample columns, this segmenter {N_COLUMNS}")
        self._prev = prev
        warm = d.get("warm")
        self._warm = None if warm is None else (float(warm[0]), float(warm[1]))
        wait = d.get("warm_wait")
        self._warm_wait = None if wait is None else float(wait)
        self._cum = np.array(d["cum"], dtype=float)
        self._base = np.array(d.get("base", np.zeros(len(_Q))), dtype=float)  # before rebasing: none
        cum2 = _with_law_rows(np.array(d.get("cum2", []), dtype=float), self._cum2.size)
        if cum2.shape != self._cum2.shape:
            raise ValueError(
                f"segmenter state has {cum2.size} trace integrals, this segmenter {self._cum2.size}"
            )
        self._cum2 = cum2
        # a state from before the sampling variance: its sums start now (the segment in progress: from here)
        self._cumq = np.array(d.get("cumq", np.zeros(N_SAMPLING)), dtype=float)
        if self._cumq.shape != (N_SAMPLING,):
            raise ValueError(
                f"segmenter state has {self._cumq.size} sampling sums, this segmenter {N_SAMPLING}"
            )
        pp = d.get("pp")
        self._pp = None if pp is None else (float(pp[0]), float(pp[1]))
        seg = d["seg"]
        self._seg = None if seg is None else {**seg, "cum": np.array(seg["cum"], dtype=float)}
        if self._seg is not None:
            self._seg["cumq"] = np.array(self._seg.get("cumq", self._cumq), dtype=float)
        if self._seg is not None and "cum2" in self._seg:
            self._seg["cum2"] = _with_law_rows(np.array(self._seg["cum2"], dtype=float), self._cum2.size)
        c = d["counts"]
        self.counts = SegmenterCounts(
            int(c["segments"]),
            int(c["steady"]),
            {k: int(v) for k, v in c["rejected"].items()},
            int(c["broken"]),
            int(c["gaps"]),
            float(c["gap_s"]),
            int(c.get("samples_nonfinite", 0)),
            int(c.get("samples_out_of_range", 0)),
        )


_LAW_ROWS = LAW_MEASURED_J + 1 - LAW.start
"""Trace integrals added for the device law (a checkpoint written before them has none: zeros)."""
_LINK_ROWS = TAPER_J + 1 - WARMUP_J
"""Trace integrals added for the warm-up and taper link groups (likewise)."""


def _with_law_rows(cum2: np.ndarray, size: int) -> np.ndarray:
    """Trace integrals of a checkpoint written before the device-law rows or the warm-up and taper rows, with those
    rows (0) inserted."""
    if size and cum2.size == size - _LAW_ROWS - _LINK_ROWS:
        cum2 = np.concatenate([cum2[: LAW.start], np.zeros(_LAW_ROWS), cum2[LAW.start :]])
    if size and cum2.size == size - _LINK_ROWS:
        return np.concatenate([cum2[:WARMUP_J], np.zeros(_LINK_ROWS), cum2[WARMUP_J:]])
    return cum2


def _sampling_terms(
    t: np.ndarray, p: np.ndarray, dt: np.ndarray, pp: tuple[float, float] | None
) -> np.ndarray:
    """Per interval of the gap-free samples (t, p), the :data:`N_SAMPLING` terms of the sampling variance (S3).

    Rows: ``h^2 dP^2 / 2``; ``dP^2``, 1 and ``ln h`` where ``h > 0``; ``(P_i - P_(i-2))^2``, 1 and
    ``ln (h_i + h_(i-1))`` where both intervals are ``> 0`` (the first interval's pair uses ``pp``, the
    sample before ``t[0]``, when there is one).
    """
    dp = np.diff(p)
    pos = dt > 0.0
    Z = np.zeros((N_SAMPLING, len(dt)))
    Z[0] = 0.5 * dt * dt * dp * dp
    Z[1] = np.where(pos, dp * dp, 0.0)
    Z[2] = pos
    Z[3] = np.log(np.where(pos, dt, 1.0))
    d2 = np.empty(len(dt))
    h0 = np.empty(len(dt))  # the interval before each interval
    d2[1:] = p[2:] - p[:-2]
    h0[1:] = dt[:-1]
    if pp is not None:
        d2[0] = p[1] - pp[1]
        h0[0] = t[0] - pp[0]
    else:
        d2[0], h0[0] = 0.0, 0.0
    ok = pos & (h0 > 0.0)
    Z[4] = np.where(ok, d2 * d2, 0.0)
    Z[5] = ok
    Z[6] = np.log(np.where(ok, dt + h0, 1.0))
    return Z


def segment_telemetry(
    tel: Telemetry, config: SegmenterConfig | None = None, trace: TraceModel | None = None
) -> tuple[list[Segment], Segmenter]:
    """One-shot segmentation of a whole telemetry record."""
    seg = Segmenter(config, trace)
    return seg.push(tel), seg
