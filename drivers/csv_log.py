"""Delimited time-series logs (CSV, plain or gzip) read through a CSV profile into :class:`~gbe_filters.drivers.telemetry.Telemetry`.

One row per sample, one header line naming the columns (or none), e.g. a
LeafSpy Pro log (comma, °F ambient, Unix time) or a BMW i3 log of the TUM
data set (semicolon, Latin-1, relative time)::

    Date/Time,Lat,Long,Elv,Speed,Gids,SOC,AHr,Pack Volts,Pack Amps,...,Ambient,...,epoch time,...
    05/01/2017 08:00:05,0 0.0,0 0.0,1150,42.5,201,700000,550000,380.10,25.300,...,72,...,1493625605,...

    Time [s];Velocity [km/h];Elevation [m];...;Battery Voltage [V];Battery Current [A];...
    12.3;48.20;521.4;...;385.2;-31.7;...

The file is streamed in chunks of ``chunk_bytes`` (bounded memory, any
size); the result does not depend on the chunk size.  The profile
(:mod:`.csv_profile`) says which columns are the fields, their units, signs
and plausibility ranges; the first line decides whether the file has a header
(``header = "auto"``: it has one if it names a profile column) and resolves
each field to a column -- by name with a header, by index without.

Rows that cannot be used are **counted by kind** (with their first line
numbers, 1-based, in :attr:`CsvLog.stats`, a :class:`~gbe_filters.drivers.frames.LineStats`) and skipped,
never raised:

==================  =========================================================================
``misaligned``      too few fields to hold every column the profile reads, or more than
                    :data:`MAX_TRAILING_FIELDS` beyond the header's (without header: beyond the
                    profile's largest ``csv.fields`` / the first row's); unnamed trailing fields
                    (a logger's newer version appends columns) and a trailing delimiter are fine
``bad_number``      a required field's column is not a finite number (or the time not its format)
``out_of_range``    a required field's raw value is outside its ``valid`` range (the ambient
                    temperature: only beyond :data:`TEMPERATURE_HOLD_S` after its last reading,
                    which a row without one takes, counted as ``held``)
``time_backwards``  time earlier than the latest row kept (a jump back by more than the gap
                    limit is a clock reset: kept, and counted as a time jump)
``time_repeated``   the same time as the row before
``malformed``       an unbalanced quote, or a line longer than ``max_line_bytes``
``bad_encoding``    bytes that are not text in the profile's encoding
``corrupt_file``    the gzip stream is damaged or cut off (reading stops there)
==================  =========================================================================

and ``speed_negative`` (no forward speed read), ``speed_zero_moving`` (speed 0 while the car
regenerates and descends; both :mod:`.plausibility`).
Rows kept with a corrected speed (negative, or stuck on a standing car) are counted in
:attr:`CsvLog.checks` (``checks.flags``, :mod:`.plausibility`).

A header line that reappears inside the file (a logger restarted, an app updated) is taken as
the new header, with its own columns: the rows after it are read by its names.

Steps forward in time longer than the profile's ``max_gap_s`` are counted as
time jumps (:attr:`LineStats.jumps`); the segmenter cuts there.  Optional
fields (HVAC, aux, state of charge, cabin temperature, elevation, grade, mass, wind) with a bad or
implausible value are unknown for that row (their default; NaN for HVAC/aux/SOC/cabin), counted per
field in :attr:`CsvLog.field_counts`.  Blank lines, comment lines and the
profile's ``skip_lines`` are skipped silently.  Only a file that cannot be opened,
or whose header lacks a required column, raises (:class:`~gbe_filters.errors.LogError`).

:class:`CsvLog` is resumable: :meth:`CsvLog.state_dict` after any chunk,
passed back as ``state``, continues bit-identically.
"""

from __future__ import annotations

import csv
import logging
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import cast

import numpy as np

from gbe_filters.errors import CheckpointError, LogError

from .accel_grade import AccelerationGrade
from .csv_profile import OPTIONAL, ColumnSpec, CsvProfile, load_csv_profile
from .elevation import ElevationGrade
from .frames import LineStats, time_order
from .logfile import LINES, OVERLONG, SKIPPED, LineBlocks, open_log_bytes, skip_to
from .plausibility import SpeedChecks
from .telemetry import Telemetry

logger = logging.getLogger(__name__)

DEFAULT_CHUNK_BYTES = 1 << 20
"""Decompressed bytes per chunk."""

MAX_LINE_BYTES = 1 << 16
"""A longer line (no newline within this many bytes) is skipped as ``malformed``."""

TEMPERATURE_HOLD_S = 900.0
"""A row without an ambient reading takes the last one from at most this long before (a quarter of an hour)."""

MAX_TRAILING_FIELDS = 32
"""Unnamed fields a row may carry beyond its header's (or the profile's field count without header);
a profile's ``csv.extra_fields`` raises the bound."""

CSV_KINDS = (
    "misaligned",
    "speed_negative",
    "speed_zero_moving",
    "bad_number",
    "out_of_range",
    "time_backwards",
    "time_repeated",
    "malformed",
    "bad_encoding",
    "corrupt_file",
)
"""Kinds of skipped rows, in report order."""

_UTF8_BOM = b"\xef\xbb\xbf"


@dataclass
class Layout:
    """Where each profile column is in this file (resolved at its first line)."""

    header: bool
    n_fields: tuple[int, ...]  # the header's field count, or the profile's counts without header
    index: dict[str, list[int]]  # spec label -> column index per factor
    missing: list[str]  # spec labels (and fields) the file does not have
    trailing: int = MAX_TRAILING_FIELDS  # unnamed fields accepted beyond n_fields

    def __post_init__(self) -> None:
        need = max((i for v in self.index.values() for i in v), default=-1) + 1
        self.fields_range = (max(need, 1), max(self.n_fields, default=need) + self.trailing)

    def accepts(self, n: int) -> bool:
        """A row of ``n`` fields holds every column read and at most :data:`MAX_TRAILING_FIELDS` unnamed more."""
        lo, hi = self.fields_range
        return lo <= n <= hi

    def to_dict(self) -> dict:
        return {
            "header": self.header,
            "n_fields": list(self.n_fields),
            "index": self.index,
            "missing": self.missing,
            "trailing": self.trailing,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Layout:
        return cls(
            bool(d["header"]),
            tuple(int(x) for x in d["n_fields"]),
            {k: [int(i) for i in v] for k, v in d["index"].items()},
            [str(x) for x in d["missing"]],
            int(d.get("trailing", MAX_TRAILING_FIELDS)),
        )


def _split(line: str, fmt) -> list[str] | None:
    """Fields of one line (csv quoting rules when it has a quote); None if the quoting is broken."""
    if fmt.quotechar not in line:
        return line.split(fmt.delimiter)
    try:
        rows = list(csv.reader([line], delimiter=fmt.delimiter, quotechar=fmt.quotechar, strict=True))
    except csv.Error:
        return None
    return rows[0] if len(rows) == 1 else None


def _numbers(strings: list[str]) -> np.ndarray:
    """Python-float parse of each string; NaN where it is not a number."""
    try:
        return np.array(strings, dtype=float)
    except ValueError:
        out = np.empty(len(strings))
        for i, s in enumerate(strings):
            try:
                out[i] = float(s)
            except ValueError:
                out[i] = math.nan
        return out


def _times(strings: list[str], fmt: str) -> np.ndarray:
    """Date-time text -> Unix seconds (naive times as UTC); NaN where it does not match."""
    out = np.empty(len(strings))
    for i, s in enumerate(strings):
        try:
            d = datetime.strptime(s.strip(), fmt)
        except ValueError:
            out[i] = math.nan
            continue
        out[i] = (d if d.tzinfo else d.replace(tzinfo=UTC)).timestamp()
    return out


class CsvLog:
    """Chunked reader of a CSV log: iterate to get :class:`~gbe_filters.drivers.telemetry.Telemetry` chunks.

    Parameters
    ----------
    path : the log, plain or gzip
    profile : a :class:`~gbe_filters.drivers.csv_profile.CsvProfile`, or a bundled name / path for :func:`~gbe_filters.drivers.csv_profile.load_csv_profile`
    chunk_bytes : decompressed bytes read per chunk (results do not depend on it)
    state : a :meth:`state_dict` to resume from (same file, same profile)
    max_line_bytes : longer lines are skipped as ``malformed``

    Attributes
    ----------
    stats : :class:`~gbe_filters.drivers.frames.LineStats` of the skipped rows (kinds :data:`CSV_KINDS`) and time jumps
    field_counts : per profile column (label): ``values`` used, ``bad_number``, ``out_of_range``
    layout : :class:`Layout` once the first line is read (None before)
    rows : telemetry samples delivered
    grade : the :class:`~gbe_filters.drivers.elevation.ElevationGrade` stage (None if the profile has no elevation column)
    accel_grade : the :class:`~gbe_filters.drivers.accel_grade.AccelerationGrade` stage (None if the profile has no acceleration column)
    """

    def __init__(
        self,
        path: str | os.PathLike,
        profile: CsvProfile | str | os.PathLike,
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        state: dict | None = None,
        max_line_bytes: int = MAX_LINE_BYTES,
    ) -> None:
        self.path = path
        self.profile = profile if isinstance(profile, CsvProfile) else load_csv_profile(profile)
        self.chunk_bytes = max(int(chunk_bytes), 1)
        self.max_line_bytes = max(int(max_line_bytes), 16)
        p = self.profile
        self.specs: list[ColumnSpec] = [s for f in p.columns.values() for s in f]
        self.stats = LineStats()
        self.field_counts = {s.label: {"values": 0, "bad_number": 0, "out_of_range": 0} for s in self.specs}
        self.layout: Layout | None = None
        self.rows = 0
        self.offset = 0  # bytes of the decompressed stream consumed (at a line boundary)
        self.lines = 0  # lines consumed
        self.prev_t = -math.inf
        self._temp_last = (-math.inf, math.nan)  # (time, value) of the last ambient reading
        self.done = False
        self._wanted = {n for s in self.specs for r in s.refs for n in r.names}  # the names a header may have
        self._heads = set(self._wanted)  # a row starting with one of these is a header
        self.grade = ElevationGrade(p.grade) if "elevation" in p.columns else None
        self.accel_grade = AccelerationGrade(p.accel_grade) if "acceleration" in p.columns else None
        self.checks = SpeedChecks()
        if state is not None:
            self.load_state_dict(state)

    # -- checkpointing --------------------------------------------------------
    def state_dict(self) -> dict:
        """Position and everything needed to continue exactly (plain JSON values; NaN/inf as JSON's)."""
        return {
            "profile": self.profile.name,
            "offset": self.offset,
            "lines": self.lines,
            "prev_t": self.prev_t,
            "temp_last": list(self._temp_last),
            "rows": self.rows,
            "done": self.done,
            "layout": None if self.layout is None else self.layout.to_dict(),
            "stats": self.stats.to_dict(),
            "field_counts": {k: dict(v) for k, v in self.field_counts.items()},
            "grade": None if self.grade is None else self.grade.state_dict(),
            "accel_grade": None if self.accel_grade is None else self.accel_grade.state_dict(),
            "speed_checks": self.checks.state_dict(),
        }

    def load_state_dict(self, d: dict) -> None:
        """Continue from a :meth:`state_dict` (raises :class:`~gbe_filters.errors.CheckpointError` if it is malformed or another profile's)."""
        if not isinstance(d, dict) or d.get("profile") != self.profile.name:
            got = d.get("profile") if isinstance(d, dict) else None
            raise CheckpointError(
                f"{self.path}: reader state is for profile {got!r}, not {self.profile.name!r}"
            )
        try:
            self.offset, self.lines, self.rows = int(d["offset"]), int(d["lines"]), int(d["rows"])
            self.prev_t, self.done = float(d["prev_t"]), bool(d["done"])
            tl = d.get("temp_last", [-math.inf, math.nan])  # absent in states written before the hold
            self._temp_last = (float(tl[0]), float(tl[1]))
            self.layout = None if d["layout"] is None else Layout.from_dict(d["layout"])
            self.stats = LineStats.from_dict(d["stats"])
            for k, v in d["field_counts"].items():
                self.field_counts[k] = {kk: int(vv) for kk, vv in v.items()}
            if self.grade is not None:
                self.grade.load_state_dict(d["grade"])
            if self.accel_grade is not None:
                self.accel_grade.load_state_dict(d["accel_grade"])
            if d.get("speed_checks") is not None:  # absent in states written before the checks
                self.checks.load_state_dict(d["speed_checks"])
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
            raise CheckpointError(
                f"{self.path}: reader state is malformed ({type(exc).__name__}: {exc})"
            ) from None

    @property
    def grade_source(self) -> str | None:
        """Where this file's grade comes from: the profile's grade source if the file has its column, else
        the other one it has (``"elevation"``, ``"acceleration"``), else None (a grade column or the default)."""
        if self.layout is None:
            return None
        order = [self.profile.grade_source] + [
            k for k in ("elevation", "acceleration") if k != self.profile.grade_source
        ]
        for k in order:
            if k is not None and k in self.profile.columns and k not in self.layout.missing:
                return k
        return None

    @property
    def missing(self) -> list[str]:
        """Profile columns (labels) this file does not have."""
        return [] if self.layout is None else list(self.layout.missing)

    # -- reading ---------------------------------------------------------------
    def __iter__(self) -> Iterator[Telemetry]:
        if self.done:
            return
        enc = self.profile.format.encoding
        with open_log_bytes(self.path) as fh:
            skip_to(fh, self.offset, self.path)
            for kind, data, n in LineBlocks(fh, self.chunk_bytes, self.max_line_bytes):
                if kind == LINES:
                    tel = self._block(data, enc, terminated=bool(n))
                    if len(tel):
                        yield tel
                elif (
                    kind == OVERLONG
                ):  # one malformed line; the position stays at its start until the next yield
                    self.stats.add("malformed", [self.lines + 1])
                    self.offset += n
                elif kind == SKIPPED:
                    self.offset += n
                    self.lines += data == b"\n"
                else:  # CORRUPT: what was read is used, the rest is lost
                    self.stats.add("corrupt_file", [self.lines + 1])
                    logger.warning(
                        "%s: compressed stream damaged after line %d; reading stops there",
                        self.path,
                        self.lines,
                    )
                    tel = self._block(data, enc, terminated=False) if data else Telemetry.empty()
                    yield from self._finish(tel)
                    return
        yield from self._finish(Telemetry.empty())

    def _finish(self, tel: Telemetry) -> Iterator[Telemetry]:
        """The last chunk: what the final block gave plus the rows the grade stage still holds."""
        if self.grade is not None:
            rest = self.grade.flush()
            self.rows += len(rest)
            tel = Telemetry.concat([tel, rest])
        self.done = True
        if len(tel):
            yield tel

    def _block(self, buf: bytes, enc: str, terminated: bool) -> Telemetry:
        """Parse complete lines (the last one unterminated if not ``terminated``); advance the position."""
        first_line = self.lines + 1
        if self.offset == 0 and buf.startswith(_UTF8_BOM):
            buf_lines = buf[len(_UTF8_BOM) :].split(b"\n")
        else:
            buf_lines = buf.split(b"\n")
        if terminated:
            buf_lines.pop()  # the empty piece after the last newline
        self.offset += len(buf)
        self.lines += len(buf_lines)
        fmt = self.profile.format
        rows: list[list[str]] = []
        nums: list[int] = []
        parts: list[Telemetry] = []
        bad: dict[str, list[int]] = {"bad_encoding": [], "malformed": [], "misaligned": []}
        for k, raw in enumerate(buf_lines):
            ln = first_line + k
            if len(raw) > self.max_line_bytes:  # as if it had been cut off in the carry (chunk-invariant)
                bad["malformed"].append(ln)
                continue
            if raw.endswith(b"\r"):
                raw = raw[:-1]
            if raw.startswith(_UTF8_BOM):  # a concatenated export: each part starts with its BOM
                raw = raw[len(_UTF8_BOM) :]
            if ln <= fmt.skip_lines:
                continue
            try:
                line = raw.decode(enc)
            except UnicodeDecodeError:
                bad["bad_encoding"].append(ln)
                continue
            if not line.strip() or (fmt.comment and line.startswith(fmt.comment)):
                continue
            fields = _split(line, fmt)
            if fields is None:
                bad["malformed"].append(ln)
                continue
            if self.layout is None:
                self.layout = self._resolve(fields)
                if self.layout.header:
                    continue
            elif self._is_header(fields):  # a header again: the rows before it are read by the old one
                if rows:
                    parts.append(self._telemetry(rows, np.asarray(nums, dtype=np.int64)))
                    rows, nums = [], []
                self.layout = self._resolve(fields, header=True)
                logger.info(
                    "%s: line %d is a header again (%d fields): read by it from here",
                    self.path,
                    ln,
                    len(fields),
                )
                continue
            if not self.layout.accepts(len(fields)):
                bad["misaligned"].append(ln)
                continue
            rows.append(fields)
            nums.append(ln)
        for kind, lns in bad.items():
            self.stats.add(kind, lns)
        if rows:
            parts.append(self._telemetry(rows, np.asarray(nums, dtype=np.int64)))
        if not parts:
            return Telemetry.empty()
        return parts[0] if len(parts) == 1 else Telemetry.concat(parts)

    def _is_header(self, fields: list[str]) -> bool:
        """Does this row name the profile's columns (a header line inside the file)?"""
        if self.profile.format.header == "no" or not self._wanted:
            return False
        f0 = fields[0].strip()
        if f0 in self._heads:
            return True
        try:
            float(f0)
            return False  # a number: data
        except ValueError:
            pass
        hits = self._wanted.intersection(f.strip() for f in fields)
        return len(hits) >= min(2, len(self._wanted))

    # -- columns ---------------------------------------------------------------
    def _resolve(self, first: list[str], header: bool | None = None) -> Layout:
        """Header or data? Then the column index of every profile column (LogError if a required one lacks)."""
        fmt = self.profile.format
        names = [f.strip() for f in first]
        wanted = self._wanted
        if header is None:
            header = fmt.header == "yes" or (fmt.header == "auto" and bool(wanted & set(names)))
        if header:
            accepted: tuple[int, ...] = (len(first),)
        else:
            accepted = fmt.fields or (len(first),)
        width = min(accepted)
        index: dict[str, list[int]] = {}
        missing: list[str] = []
        lacking: dict[str, str] = {}  # label -> what is lacking
        for s in self.specs:
            idx = []
            for r in s.refs:
                i = self._find(r, names if header else None, width)
                if i is None:
                    why = "" if header else " (no index)" if r.index is None else f" (only {width} fields)"
                    lacking[s.label] = r.describe() + why
                    break
                idx.append(i)
            else:
                index[s.label] = idx
        for fname, specs in self.profile.columns.items():
            gone = [s for s in specs if s.label in lacking]
            essential = [s for s in gone if not s.optional]
            if essential and fname not in OPTIONAL:
                what = "; ".join(f"{lacking[s.label]} for {s.label}" for s in essential)
                where = "header" if header else "file (no header row naming the profile's columns)"
                raise LogError(f"{self.path}: the {where} has no column {what} (profile {self.profile.name})")
            if essential:  # an essential term lacks: the whole field is unknown in this file
                for s in specs:
                    index.pop(s.label, None)
                missing.append(fname)
            missing.extend(s.label for s in gone)
        for lb in missing:
            logger.info(
                "%s: no column for %s (profile %s): taken as unknown", self.path, lb, self.profile.name
            )
        return Layout(
            header, accepted, index, sorted(set(missing)), max(MAX_TRAILING_FIELDS, fmt.extra_fields)
        )

    def _find(self, ref, names: list[str] | None, width: int) -> int | None:
        if names is not None and ref.names:
            for n in ref.names:
                hits = [i for i, h in enumerate(names) if h == n]
                if len(hits) > 1:
                    raise LogError(f"{self.path}: column {n!r} appears {len(hits)} times in the header")
                if hits:
                    return hits[0]
            return None
        if ref.index is not None and ref.index < width:
            return ref.index
        return None

    def _raw(self, spec: ColumnSpec, cols: dict[int, list[str]], idx: list[int]) -> np.ndarray:
        """The raw value of a column spec per row (product of its factors); NaN where not a finite number."""
        if spec.time_format is not None:
            return _times(cols[idx[0]], spec.time_format)
        out = None
        for i in idx:
            x = _numbers(cols[i])
            out = x if out is None else out * x
        out = cast(np.ndarray, out)  # a spec has at least one column
        out[~np.isfinite(out)] = np.nan
        return out

    def _telemetry(self, rows: list[list[str]], lines: np.ndarray) -> Telemetry:
        """Rows of accepted shape -> telemetry of the usable ones (counting the others)."""
        lay, prof = self.layout, self.profile
        assert lay is not None  # read() resolves the layout before it has rows
        needed = sorted({i for v in lay.index.values() for i in v})
        cols = {i: [r[i] for r in rows] for i in needed}
        n = len(rows)
        keep = np.ones(n, dtype=bool)
        value: dict[str, np.ndarray] = {}  # spec label -> converted value (NaN = unknown)
        bad_num = np.zeros(n, dtype=bool)
        bad_range = np.zeros(n, dtype=bool)
        held: tuple[str, np.ndarray, np.ndarray] | None = None  # the ambient temperature's unread rows
        for s in self.specs:
            if s.label not in lay.index:
                continue
            raw = self._raw(s, cols, lay.index[s.label])
            nan = np.isnan(raw)
            out = ~nan & ~s.conv.in_range(raw)
            fc = self.field_counts[s.label]
            fc["bad_number"] += int(np.count_nonzero(nan))
            fc["out_of_range"] += int(np.count_nonzero(out))
            fc["values"] += int(n - np.count_nonzero(nan | out))
            if s.field in OPTIONAL:
                value[s.label] = np.where(nan | out, np.nan, s.conv.convert(raw))
            elif s.field == "temperature":  # held over a short gap (below), not a reason to drop the row
                value[s.label] = np.where(nan | out, np.nan, s.conv.convert(raw))
                held = (s.label, nan, out)
            else:
                bad_num |= nan
                bad_range |= out & ~bad_num
                value[s.label] = s.conv.convert(raw)
        if held is not None:
            lost_num, lost_range = self._hold_temperature(value, held, value[prof.columns["time"][0].label])
            bad_range |= lost_range & ~bad_num
            bad_num |= lost_num
        self.stats.add("bad_number", lines[bad_num])
        self.stats.add("out_of_range", lines[bad_range & ~bad_num])
        keep &= ~(bad_num | bad_range)
        idx = np.flatnonzero(keep)
        t = value[prof.columns["time"][0].label][idx]
        back, jump, ref = time_order(t, self.prev_t, prof.max_gap_s)
        self.stats.add("time_backwards", lines[idx[back]])
        ok = ~back
        kept_t = t[ok]
        prev = np.concatenate([[self.prev_t], kept_t[:-1]])
        rep = kept_t == prev
        pos = np.flatnonzero(ok)
        self.stats.add("time_repeated", lines[idx[pos[rep]]])
        self.stats.add_jumps(lines[idx[pos[~rep & jump[ok]]]])
        self.prev_t = ref
        idx = idx[pos[~rep]]
        tel = self._assemble(value, idx)
        has_z = any(sp.label in value for sp in prof.columns.get("elevation", ()))
        tel, drops = self.checks.apply(  # the speed as read (negative included)
            tel,
            tel.speed_ms,
            self._field(value, "elevation", idx, math.nan) if has_z else None,
            lines[idx],
        )
        if drops:
            for kind, mask in drops.items():
                self.stats.add(kind, lines[idx[mask]])
            idx = idx[~(drops["speed_negative"] | drops["speed_zero_moving"])]
        source = self.grade_source
        if source == "elevation":
            assert self.grade is not None  # the profile has an elevation column
            tel = self.grade.push(tel, self._field(value, "elevation", idx, math.nan))
        elif source == "acceleration":
            assert self.accel_grade is not None  # the profile has an acceleration column
            tel = self.accel_grade.push(tel, self._field(value, "acceleration", idx, math.nan))
        self.rows += len(tel)
        return tel

    def _hold_temperature(
        self, value: dict[str, np.ndarray], held: tuple[str, np.ndarray, np.ndarray], t: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The last ambient reading over rows without one, for up to :data:`TEMPERATURE_HOLD_S`.

        The ambient temperature drifts by a kelvin or two in a quarter of an hour, and a logger's
        sensor drops out for a row or a few ("no reading"): the row's speed and power are still good.
        Returns the rows that stay unknown (no reading within the hold): (bad number, out of range).
        """
        label, nan, out = held
        temp = value[label]
        bad = nan | out
        if not bad.any():
            if len(temp):
                k = int(np.flatnonzero(np.isfinite(t))[-1]) if np.isfinite(t).any() else -1
                if k >= 0:
                    self._temp_last = (float(t[k]), float(temp[k]))
            return np.zeros_like(bad), np.zeros_like(bad)
        ok = ~bad & np.isfinite(t)
        pos = np.maximum.accumulate(np.where(ok, np.arange(len(temp)), -1))
        last_t = np.where(pos >= 0, t[np.maximum(pos, 0)], self._temp_last[0])
        last_v = np.where(pos >= 0, temp[np.maximum(pos, 0)], self._temp_last[1])
        fill = bad & np.isfinite(t) & (t - last_t <= TEMPERATURE_HOLD_S) & np.isfinite(last_v)
        temp[fill] = last_v[fill]
        self.field_counts[label]["held"] = self.field_counts[label].get("held", 0) + int(
            np.count_nonzero(fill)
        )
        if ok.any():
            k = int(np.flatnonzero(ok)[-1])
            self._temp_last = (float(t[k]), float(temp[k]))
        lost = bad & ~fill
        return lost & nan, lost & out

    def _field(self, value: dict[str, np.ndarray], fname: str, idx: np.ndarray, default: float) -> np.ndarray:
        """A field's value on the kept rows: the sum of its terms present in this file, else ``default``."""
        labels = [s.label for s in self.profile.columns.get(fname, ()) if s.label in value]
        if not labels:
            return np.full(len(idx), default)
        out = np.sum([value[lb][idx] for lb in labels], axis=0)
        return np.where(np.isnan(out), default, out)

    def _assemble(self, value: dict[str, np.ndarray], idx: np.ndarray) -> Telemetry:
        d = self.profile.defaults
        if "power" in self.profile.columns:
            power = self._field(value, "power", idx, math.nan)
        else:
            power = self._field(value, "voltage", idx, math.nan) * self._field(
                value, "current", idx, math.nan
            )
        return Telemetry(
            t=self._field(value, "time", idx, math.nan),
            speed_ms=self._field(value, "speed", idx, math.nan),  # checked (negative: 0) by SpeedChecks
            power_w=power,
            temperature_c=self._field(value, "temperature", idx, math.nan),
            grade_deg=self._field(value, "grade", idx, d["grade_deg"]),
            mass_kg=self._field(value, "mass", idx, d["mass_kg"]),
            wind_ms=self._field(value, "wind", idx, d["wind_ms"]),
            hvac_w=self._field(value, "hvac_power", idx, d["hvac_w"]),
            aux_w=self._field(value, "aux_power", idx, d["aux_w"]),
            soc_pct=self._field(value, "soc", idx, math.nan),
            cabin_c=self._field(value, "cabin_temperature", idx, math.nan),
        )


def read_csv_log(
    path: str | os.PathLike, profile: CsvProfile | str | os.PathLike, chunk_bytes: int = DEFAULT_CHUNK_BYTES
) -> tuple[Telemetry, CsvLog]:
    """Read a whole CSV log into one :class:`~gbe_filters.drivers.telemetry.Telemetry`; returns it and the reader (stats, layout)."""
    reader = CsvLog(path, profile, chunk_bytes=chunk_bytes)
    tel = Telemetry.concat(list(reader))
    return tel, reader
