"""Decode the profile's CAN signals (vectorised) and resample them into :class:`~gbe_filters.drivers.telemetry.Telemetry`.

Only the frames the profile needs are decoded.  For each bound signal the bit
layout is taken from its cantools definition (start bit, length, byte order,
signedness, float, scale/offset, multiplexer) and applied with numpy to all
frames of that id at once (:class:`SignalExtractor`); a signal spanning more than
8 bytes falls back to cantools ``Message.decode`` per frame.  Tests check the
fast path against cantools ``decode_message``.

Resampling onto one timeline: every decoded battery-current frame is a
telemetry sample (power = V * I); all other fields are *sample-and-hold*: the
latest value received before that frame **in stream order** (log line or bus
arrival), so the result does not depend on how the stream is chunked.  Speed
and voltage held longer than ``max_hold_s`` count as stale and the sample is
dropped; slow environment fields are held indefinitely.  Optional fields that
never arrive take the profile's defaults.

Counted, never raised: frames of ids no DBC knows (``frames_unknown``), frames
of known ids the profile does not use (``frames_unused``), and per signal
``short`` (frame too short for the signal), ``nan`` (non-finite value) and
``invalid`` (outside the profile's ``valid`` range, or, after conversion,
outside the field's physical range
:data:`~gbe_filters.drivers.units.PHYSICAL_LIMITS` -- checked even when
the profile has no ``valid`` range).  IEEE float signals of 16, 32 and 64 bits
decode like cantools.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from gbe_filters.drivers.frames import CanFrames
from gbe_filters.errors import ProfileError

from .can_profile import OPTIONAL_FIELDS, BoundSignal, CanProfile, bind_profile
from .telemetry import Telemetry

if TYPE_CHECKING:
    from cantools.database.can import Database

DEFAULT_MAX_HOLD_S = 2.0
"""Speed and voltage older than this at a current sample make the sample stale (dropped)."""

_FAST_FIELDS = ("speed", "voltage")


class SignalExtractor:
    """Vectorised raw-bit extraction of one cantools signal.

    Parameters
    ----------
    signal : cantools ``Signal``
    """

    def __init__(self, signal) -> None:
        self.name = signal.name
        self.length = int(signal.length)
        self.big = signal.byte_order == "big_endian"
        self.signed = bool(signal.is_signed)
        self.is_float = bool(signal.is_float)
        self.scale = float(signal.scale)
        self.offset = float(signal.offset)
        start = int(signal.start)
        b0 = start // 8
        if self.big:
            msb = start % 8  # bit position of the MSB in its byte (Motorola "sawtooth" numbering)
            rest = self.length - (msb + 1)
            b1 = b0 + (-(-rest // 8) if rest > 0 else 0)
            self.shift = 8 * (b1 - b0) + msb - self.length + 1
        else:
            b1 = (start + self.length - 1) // 8
            self.shift = start - 8 * b0
        self.b0, self.b1 = b0, b1
        self.bytes_needed = b1 + 1
        self.vectorised = b1 - b0 + 1 <= 8 and self.length <= 64

    def raw(self, data: np.ndarray) -> np.ndarray:
        """Raw unsigned field value per row of ``data`` (uint64); rows must hold ``bytes_needed`` bytes."""
        span = self.b1 - self.b0 + 1
        cols = data[:, self.b0 : self.b1 + 1].astype(np.uint64)
        word = np.zeros(len(data), dtype=np.uint64)
        for k in range(span):
            sh = 8 * (span - 1 - k) if self.big else 8 * k
            word |= cols[:, k] << np.uint64(sh)
        word >>= np.uint64(self.shift)
        if self.length < 64:
            word &= np.uint64((1 << self.length) - 1)
        return word

    def physical(self, data: np.ndarray) -> np.ndarray:
        """Scaled physical values (float64), like cantools ``decode(scaling=True, decode_choices=False)``."""
        raw = self.raw(data)
        if self.is_float:
            width = {16: np.float16, 32: np.float32}.get(self.length)
            if width is None:
                vals = raw.view(np.float64)
            else:
                uint = np.uint16 if self.length == 16 else np.uint32
                vals = raw.astype(uint).view(width).astype(np.float64)
        elif self.signed:  # sign-extend: move the field's top bit to bit 63, arithmetic shift back
            pad = np.uint64(64 - self.length)
            vals = ((raw << pad).view(np.int64) >> pad.astype(np.int64)).astype(np.float64)
        else:
            vals = raw.astype(np.float64)
        return vals * self.scale + self.offset


@dataclass
class SignalCounts:
    """Per-signal decode counts."""

    decoded: int = 0
    short: int = 0
    nan: int = 0
    invalid: int = 0
    not_selected: int = 0  # multiplexed: frame carried another multiplexer value


@dataclass
class DecodeStats:
    """Frame and signal counts of a :class:`CanDecoder`."""

    frames: int = 0
    frames_decoded: int = 0
    frames_unknown: int = 0
    frames_unused: int = 0
    samples: int = 0
    samples_waiting: int = 0  # before every required field had a value
    samples_stale: int = 0  # speed or voltage held longer than max_hold_s
    signals: dict[str, SignalCounts] = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = {
            k: getattr(self, k)
            for k in (
                "frames",
                "frames_decoded",
                "frames_unknown",
                "frames_unused",
                "samples",
                "samples_waiting",
                "samples_stale",
            )
        }
        d["signals"] = {k: vars(v).copy() for k, v in self.signals.items()}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> DecodeStats:
        s = cls(**cast(dict[str, Any], {k: int(v) for k, v in d.items() if k != "signals"}))  # the int counts
        s.signals = {k: SignalCounts(**v) for k, v in d.get("signals", {}).items()}
        return s


@dataclass
class _Rows:
    """The frames of one id: time, length, payload and stream sequence number."""

    t: np.ndarray
    dlc: np.ndarray
    data: np.ndarray
    seq: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class _Term:
    field: str
    bound: BoundSignal
    key: tuple[int, bool]
    ext: SignalExtractor
    mux: SignalExtractor | None
    mux_ids: tuple[int, ...]
    label: str


class CanDecoder:
    """Decode frames chunk by chunk into :class:`~gbe_filters.drivers.telemetry.Telemetry` (stateful, chunk-invariant).

    Parameters
    ----------
    profile : the signal profile
    dbcs : list of (path, cantools database) as from :func:`gbe_filters.drivers.can_profile.load_dbcs`
    max_hold_s : staleness limit of held speed and voltage
    """

    def __init__(
        self,
        profile: CanProfile,
        dbcs: Sequence[tuple[str, Database]],
        max_hold_s: float = DEFAULT_MAX_HOLD_S,
    ) -> None:
        self.profile = profile
        self.max_hold_s = float(max_hold_s)
        bound = bind_profile(profile, dbcs)
        self.terms: list[_Term] = []
        mux: SignalExtractor | None
        mux_ids: tuple[int, ...]
        for fname, bsigs in bound.items():
            for i, b in enumerate(bsigs):
                mux, mux_ids = None, ()
                if b.signal.multiplexer_ids:
                    mux_sig = next(
                        (
                            s
                            for s in b.message.signals
                            if s.is_multiplexer and s.name == b.signal.multiplexer_signal
                        ),
                        None,
                    )
                    if mux_sig is None or mux_sig.multiplexer_ids:
                        raise ProfileError(
                            f"profile {profile.name}: signal {b.signal.name!r} uses nested multiplexing (not supported)"
                        )
                    mux, mux_ids = SignalExtractor(mux_sig), tuple(int(x) for x in b.signal.multiplexer_ids)
                label = fname if len(bsigs) == 1 else f"{fname}[{i}]"
                key = (int(b.message.frame_id), bool(b.message.is_extended_frame))
                self.terms.append(_Term(fname, b, key, SignalExtractor(b.signal), mux, mux_ids, label))
        self.needed = sorted({t.key for t in self.terms})
        known = {(int(m.frame_id), bool(m.is_extended_frame)) for _, db in dbcs for m in db.messages}
        self._known = np.array(sorted(_key_code(i, e) for i, e in known), dtype=np.int64)
        self._needed = np.array(sorted(_key_code(i, e) for i, e in self.needed), dtype=np.int64)
        self.current_terms = [t for t in self.terms if t.field == "current"]
        self.stats = DecodeStats(signals={t.label: SignalCounts() for t in self.terms})
        # held state per term label: (sequence, time, value) of the latest valid value
        self.hold: dict[str, tuple[float, float, float]] = {}
        self.seq = 0  # frames seen (stream order)

    # -- state ---------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "hold": {k: list(v) for k, v in self.hold.items()},
            "stats": self.stats.to_dict(),
            "seq": self.seq,
        }

    def load_state_dict(self, d: dict) -> None:
        self.hold = {k: (float(a), float(b), float(c)) for k, (a, b, c) in d["hold"].items()}
        self.seq = int(d["seq"])
        self.stats = DecodeStats.from_dict(d["stats"])

    def new_log(self) -> None:
        """The next frames come from another log: no value is held over from the previous one (a log's
        samples are then those it decodes alone, so that one replay of several logs and one replay per log,
        continued from the saved model, give the same segments).  Counts and the frame sequence go on."""
        self.hold = {}

    # -- decoding ------------------------------------------------------------
    def _values(self, term: _Term, fr: _Rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(sequence, time, converted value) of the valid values of one term in frames of its id."""
        st = self.stats.signals[term.label]
        ext = term.ext
        if len(fr) == 0:
            return np.zeros(0), np.zeros(0), np.zeros(0)
        short = fr.dlc < ext.bytes_needed
        if term.mux is not None:
            short |= fr.dlc < term.mux.bytes_needed
        if ext.vectorised and ext.bytes_needed <= fr.data.shape[1]:
            vals = ext.physical(fr.data)
        elif ext.vectorised:
            vals = np.full(len(fr), np.nan)
            short[:] = True
        else:
            vals = self._slow(term, fr)
        sel = ~short
        if term.mux is not None:
            mv = (
                term.mux.raw(fr.data)
                if term.mux.bytes_needed <= fr.data.shape[1]
                else np.zeros(len(fr), np.uint64)
            )
            chosen = np.isin(mv.astype(np.int64), term.mux_ids)
            st.not_selected += int(np.count_nonzero(sel & ~chosen))
            sel &= chosen
        st.short += int(np.count_nonzero(short))
        finite = np.isfinite(vals)
        st.nan += int(np.count_nonzero(sel & ~finite))
        sel &= finite
        lo, hi = term.bound.spec.valid
        inr = (vals >= lo) & (vals <= hi)
        with np.errstate(over="ignore", invalid="ignore"):
            conv = term.bound.spec.convert(np.where(sel & inr, vals, 0.0))
        plo, phi = term.bound.spec.limits
        inr &= (conv >= plo) & (conv <= phi)  # physical range, whatever the profile says
        st.invalid += int(np.count_nonzero(sel & ~inr))
        sel &= inr
        st.decoded += int(np.count_nonzero(sel))
        return fr.seq[sel].astype(np.float64), fr.t[sel], conv[sel]

    @staticmethod
    def _slow(term: _Term, fr: _Rows) -> np.ndarray:
        out = np.full(len(fr), np.nan)
        msg, name = term.bound.message, term.bound.signal.name
        for i in range(len(fr)):
            try:
                # a plain (not container) message: decode() gives the signal dict
                v = cast("dict[str, Any]", msg.decode(bytes(fr.data[i, : fr.dlc[i]]), decode_choices=False))
                out[i] = float(v[name])
            except Exception:  # a frame cantools cannot decode counts as short
                pass
        return out

    def decode(self, frames: CanFrames) -> Telemetry:
        """Telemetry samples of one chunk of frames (frames in stream order)."""
        st = self.stats
        n = len(frames)
        st.frames += n
        if n == 0:
            return Telemetry.empty()
        # stream order, counted here so that it does not depend on the source's line numbers
        seq = self.seq + np.arange(n, dtype=np.int64)
        self.seq += n
        codes = _key_code(frames.can_id.astype(np.int64), frames.extended)
        need = np.isin(codes, self._needed)
        known = np.isin(codes, self._known)
        st.frames_decoded += int(np.count_nonzero(need))
        st.frames_unknown += int(np.count_nonzero(~known))
        st.frames_unused += int(np.count_nonzero(known & ~need))
        by_key = {}
        for key in self.needed:
            idx = np.flatnonzero(codes == _key_code(key[0], key[1]))
            by_key[key] = _Rows(frames.t[idx], frames.dlc[idx], frames.data[idx], seq[idx])
        series = {t.label: self._values(t, by_key[t.key]) for t in self.terms}
        return self._resample(series)

    def _resample(self, series: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]) -> Telemetry:
        st = self.stats
        cur = self.current_terms[0]
        seq_i, t_i, i_val = series[cur.label]
        # advance the held state of every term to the end of this chunk (after using it)
        out: dict[str, np.ndarray] = {}
        searched: dict[tuple[int, bool], tuple[np.ndarray, np.ndarray]] = {}
        for term in self.terms:
            if term is cur:
                continue
            s, t, v = series[term.label]
            if len(s) == len(seq_i) and np.array_equal(s, seq_i):  # the current's own frames (same message)
                out[term.label] = v
            else:
                prev = self.hold.get(term.label, (-math.inf, math.nan, math.nan))
                s_all = np.concatenate([[prev[0]], s])
                t_all = np.concatenate([[prev[1]], t])
                v_all = np.concatenate([[prev[2]], v])
                hit = searched.get(term.key)
                if hit is not None and np.array_equal(hit[0], s_all):
                    k = hit[1]  # another signal of the same frames: same positions
                else:
                    k = (
                        np.searchsorted(s_all, seq_i, side="right") - 1
                    )  # latest value at or before the sample
                    searched[term.key] = (s_all, k)
                val = v_all[k]
                if term.field in _FAST_FIELDS:  # inf marks stale, NaN not yet seen
                    val = np.where(t_i - t_all[k] > self.max_hold_s, np.inf, val)
                out[term.label] = val
            if len(s):
                self.hold[term.label] = (float(s[-1]), float(t[-1]), float(v[-1]))
        if len(seq_i):
            self.hold[cur.label] = (float(seq_i[-1]), float(t_i[-1]), float(i_val[-1]))

        def field_sum(fname: str) -> np.ndarray | None:
            labels = [t.label for t in self.terms if t.field == fname]
            if not labels:
                return None
            return np.sum([out[lb] for lb in labels], axis=0) if len(labels) > 1 else out[labels[0]]

        # required fields (parse_profile checks that each has a signal): never None
        speed = cast(np.ndarray, field_sum("speed"))
        volt = cast(np.ndarray, field_sum("voltage"))
        temp = cast(np.ndarray, field_sum("temperature"))
        stale = np.isinf(speed) | np.isinf(volt)
        waiting = np.isnan(speed) | np.isnan(volt) | np.isnan(temp)
        st.samples_waiting += int(np.count_nonzero(waiting))
        st.samples_stale += int(np.count_nonzero(stale & ~waiting))
        ok = ~(waiting | stale)
        st.samples += int(np.count_nonzero(ok))
        d = self.profile.defaults
        fallback = {
            "hvac_power": d["hvac_w"],
            "grade": d["grade_deg"],
            "mass": d["mass_kg"],
            "wind": d["wind_ms"],
            "soc": math.nan,  # unknown (no profile default: a state of charge is not a constant)
        }
        opt = {}
        for fname in OPTIONAL_FIELDS:
            opt_v = field_sum(fname)  # not ``v``: an array above, this may be None
            opt[fname] = (
                np.full(int(ok.sum()), fallback[fname])
                if opt_v is None
                else np.where(np.isnan(opt_v[ok]), fallback[fname], opt_v[ok])
            )
        return Telemetry(
            t=t_i[ok],
            speed_ms=np.maximum(speed[ok], 0.0),
            power_w=volt[ok] * i_val[ok],
            temperature_c=temp[ok],
            grade_deg=opt["grade"],
            mass_kg=opt["mass"],
            wind_ms=opt["wind"],
            hvac_w=opt["hvac_power"],
            soc_pct=opt["soc"],
        )


def _key_code(can_id, extended):
    """One integer per (id, extended) pair for fast membership tests."""
    return np.asarray(can_id, dtype=np.int64) | (np.asarray(extended, dtype=np.int64) << 40)


@dataclass(frozen=True, kw_only=True)
class DecoderConfig:
    """How CAN frames become telemetry: the signal profile, its DBCs and the staleness limit.

    Attributes
    ----------
    profile : bundled profile name (``gbe-sim``, ``leaf-ze1``) or path of a profile TOML.
    dbc : DBC files; empty: the profile's own DBCs.
    max_hold_s : staleness limit of held speed and voltage (s).
    """

    profile: str | os.PathLike = "gbe-sim"
    dbc: tuple[str | os.PathLike, ...] = ()
    max_hold_s: float = DEFAULT_MAX_HOLD_S

    def __post_init__(self) -> None:
        object.__setattr__(self, "dbc", tuple(os.fspath(p) for p in (self.dbc or ())))
        if not (math.isfinite(float(self.max_hold_s)) and float(self.max_hold_s) > 0):
            raise ProfileError(f"max_hold_s must be a finite number of seconds > 0, got {self.max_hold_s!r}")

    def build(self, mass_kg: float | None = None) -> CanDecoder:
        """Load the profile and DBCs and bind them into a fresh :class:`CanDecoder`.

        ``mass_kg``: the mass where the bus carries no mass signal (a replay passes ``--mass`` or the model's
        vehicle's driving mass; without it the library's placeholder, 1100 kg).
        """
        from dataclasses import replace

        from .can_profile import load_dbcs, load_profile, resolve_dbc_paths

        profile = load_profile(self.profile)
        if mass_kg is not None:
            profile = replace(profile, defaults={**profile.defaults, "mass_kg": float(mass_kg)})
        return CanDecoder(profile, load_dbcs(resolve_dbc_paths(profile, list(self.dbc))), self.max_hold_s)

    def settings(self) -> dict:
        """What a checkpoint must agree with (absolute DBC paths)."""
        return {
            "profile": os.fspath(self.profile),
            "dbc": [os.path.abspath(p) for p in self.dbc],
            "max_hold_s": float(self.max_hold_s),
        }
