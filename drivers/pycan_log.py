"""python-can log formats (ASC, BLF, TRC, CSV, MF4, SQLite) and python-can messages as :class:`~gbe_filters.drivers.frames.CanFrames`.

A python-can ASC line looks like::

    0.012345 1  1DB             Rx   d 8 01 23 45 67 89 AB CD EF

Files are *streamed* by :class:`PycanReader` in chunks of frames (bounded
memory, whatever the log's size) with a resumable position; live messages (a
python-can bus) are batched with :func:`frames_from_messages`.  Error and
remote frames are counted and skipped like the candump reader's bad lines.

Bad lines of the text formats (ASC, TRC, CSV; plain or gzip) are counted by
kind like the candump path and never reject the log: python-can reads the
file through a line proxy that knows each line's number, so

================  ==================================================================
``malformed``     a frame line python-can dropped silently, raised on, or longer
                  than :data:`MAX_TEXT_LINE` characters (skipped without being held)
``bad_hex``       a frame line whose identifier or data is not hex/base64
``truncated``     an unterminated last line that does not parse
``corrupt_file``  a binary log (BLF, MF4, SQLite) python-can cannot read on from
                  there (reading stops, like a damaged gzip stream)
================  ==================================================================

After a line python-can raised on, a fresh python-can reader continues after
that line, primed with the header lines of the file.
"""

from __future__ import annotations

import binascii
import gzip
import logging
import math
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from gbe_filters.errors import GbeError, LogError
from gbe_filters.files.fileio import open_regular

from .frames import DEFAULT_MAX_JUMP_S, CanFrames, LineStats, time_order
from .logfile import GzipStream

logger = logging.getLogger(__name__)

PYTHON_CAN_SUFFIXES = (".asc", ".blf", ".trc", ".csv", ".mf4", ".db")
"""Log formats read through python-can's :class:`can.LogReader`."""


def is_candump(path: str | os.PathLike) -> bool:
    """True unless the suffix (ignoring ``.gz``) names a python-can format."""
    name = os.fspath(path).lower()
    if name.endswith(".gz"):
        name = name[:-3]
    return not name.endswith(PYTHON_CAN_SUFFIXES)


MAX_TEXT_LINE = 4096
"""Characters of a text-log line beyond which it is malformed (an ASC CAN FD line is < 400)."""

DEFAULT_CHUNK_FRAMES = 25_000
"""Messages per chunk of :class:`PycanReader` (bounded memory: a few MB per chunk)."""


def frames_from_messages(
    messages,
    line_offset: int = 0,
    stats: LineStats | None = None,
    prev_t: float = -math.inf,
    max_jump_s: float = DEFAULT_MAX_JUMP_S,
    line_numbers: list[int] | None = None,
) -> tuple[CanFrames, LineStats, float]:
    """Columnar frames from python-can messages (error/remote frames counted and skipped).

    Returns the frames, the skip counts (added to ``stats`` if given) and the
    latest timestamp (pass it back as ``prev_t`` for the next batch).  Line
    numbers are ``line_offset + i + 1``, or ``line_numbers[i]`` when given.
    """
    stats = LineStats() if stats is None else stats
    ts, ids, ext, dlc, fd, chans, lines, rows = [], [], [], [], [], [], [], []
    names: dict[str, int] = {}
    for i, msg in enumerate(messages):
        ln = line_numbers[i] if line_numbers is not None else line_offset + i + 1
        if msg.is_error_frame:
            stats.add("error_frame", [ln])
            continue
        if msg.is_remote_frame:
            stats.add("remote", [ln])
            continue
        try:
            t = float(msg.timestamp)
            payload = bytes(msg.data or b"")[:64]
            cid = int(msg.arbitration_id)
        except (TypeError, ValueError, OverflowError):
            stats.add("malformed", [ln])
            continue
        if not math.isfinite(t) or not 0 <= cid < 1 << 29:
            stats.add("malformed", [ln])
            continue
        ts.append(t)
        ids.append(cid)
        ext.append(bool(msg.is_extended_id))
        dlc.append(len(payload))
        fd.append(bool(msg.is_fd))
        chans.append(names.setdefault(str(msg.channel), len(names)))
        lines.append(ln)
        rows.append(payload)
    w = 64 if any(len(r) > 8 for r in rows) else 8
    data = np.zeros((len(rows), w), dtype=np.uint8)
    for i, r in enumerate(rows):
        data[i, : len(r)] = np.frombuffer(r, dtype=np.uint8)
    line_no = np.array(lines, dtype=np.int64)
    t_arr = np.array(ts, dtype=float)
    back, jump, latest = time_order(t_arr, prev_t, max_jump_s)
    stats.add("time_backwards", line_no[back])
    stats.add_jumps(line_no[jump])
    frames = CanFrames(
        t_arr,
        np.array(ids, dtype=np.uint32),
        np.array(ext, dtype=bool),
        np.array(dlc, dtype=np.uint8),
        data,
        np.array(fd, dtype=bool),
        np.array(chans, dtype=np.int16),
        list(names),
        line_no,
    ).take(np.flatnonzero(~back))
    return frames, stats, latest


_FRAME_LINE = {
    ".asc": re.compile(r"^\s*\d+(\.\d*)?\s+(\d+|CANFD)\s+.*\b(Rx|Tx)\b"),
    ".trc": re.compile(r"^\s*[^;$\s]"),
    ".csv": re.compile(r"^\s*[^\s]"),
}
"""Per text format: a line python-can should have turned into a frame (else it is counted)."""

_TEXT_FORMATS = (".asc", ".trc", ".csv")
_PRELUDE_MAX = 1000


def _suffix(path: str | os.PathLike) -> str:
    name = os.fspath(path).lower()
    if name.endswith(".gz"):
        name = name[:-3]
    return os.path.splitext(name)[1]


@dataclass
class PycanState:
    """Position of a :class:`PycanReader`: messages consumed, the physical line reached, the latest time."""

    messages: int = 0
    line: int = 0
    prev_t: float = -math.inf

    def to_dict(self) -> dict:
        return {"messages": self.messages, "line": self.line, "prev_t": self.prev_t}

    @classmethod
    def from_dict(cls, d: dict) -> PycanState:
        return cls(int(d["messages"]), int(d["line"]), float(d["prev_t"]))


class _Lines:
    """Text lines for a python-can reader, numbered; over-long lines skipped without being held."""

    def __init__(self, fh, prelude: list[str]) -> None:
        self.fh = fh
        self.prelude = list(prelude)
        self.line = 0  # physical lines delivered from the file
        self.pending: list[tuple[int, str]] = []  # lines since the last message
        self.too_long: list[int] = []
        self.unterminated = False

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        if self.prelude:
            return self.prelude.pop(0)
        while True:
            raw = self.fh.readline(MAX_TEXT_LINE + 1)
            if not raw:
                raise StopIteration
            self.line += 1
            if len(raw) > MAX_TEXT_LINE and not raw.endswith(b"\n"):
                while raw and not raw.endswith(b"\n"):  # drop the rest of the line in bounded pieces
                    raw = self.fh.readline(1 << 16)
                self.too_long.append(self.line)
                continue
            self.unterminated = not raw.endswith(b"\n")
            text = raw.decode("utf-8", errors="replace")
            self.pending.append((self.line, text))
            if len(self.pending) > 4096:  # many non-frame lines in a row: keep only the numbers' tail
                del self.pending[:-4096]
            return text

    def close(self) -> None:  # python-can closes its file at the end; the real file is ours
        pass


class PycanReader:
    """Chunked, resumable reader of python-can log formats: iterate to get :class:`~gbe_filters.drivers.frames.CanFrames` per chunk.

    Parameters
    ----------
    path : ASC, TRC, CSV (plain or gzip), BLF, MF4 or SQLite log
    chunk_frames : messages per chunk
    max_jump_s : time steps larger than this are counted as jumps
    state : where to resume (:class:`PycanState`; the messages before it are re-read and skipped)
    stats : LineStats
        Counts of skipped lines to continue.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        chunk_frames: int = DEFAULT_CHUNK_FRAMES,
        max_jump_s: float = DEFAULT_MAX_JUMP_S,
        state: PycanState | None = None,
        stats: LineStats | None = None,
    ) -> None:
        self.path = os.fspath(path)
        self.suffix = _suffix(path)
        self.chunk_frames = max(int(chunk_frames), 1)
        self.max_jump_s = max_jump_s
        self.state = state or PycanState()
        self.stats = stats or LineStats()

    def _messages(self, stats: LineStats) -> Iterator[tuple[object, int]]:
        """(message, line number) in file order; bad lines counted into ``stats``."""
        if self.suffix in _TEXT_FORMATS:
            yield from self._text_messages(stats)
            return
        import can

        with open_regular(self.path, "log", LogError):
            pass
        n = 0
        try:
            with can.LogReader(self.path) as reader:
                for msg in reader:
                    n += 1
                    yield msg, n
        except GbeError:
            raise
        except Exception as exc:  # noqa: BLE001 - python-can readers raise many types on bad files
            if n == 0:
                raise LogError(
                    f"{self.path}: cannot read as {self.suffix} log ({type(exc).__name__}: "
                    f"{str(exc).splitlines()[0][:200] if str(exc) else ''})"
                ) from None
            stats.add("corrupt_file", [n + 1])
            logger.warning("%s: unreadable after message %d; reading stops there", self.path, n)

    def _text_messages(self, stats: LineStats) -> Iterator[tuple[object, int]]:
        import can

        cls = {".asc": can.ASCReader, ".trc": can.TRCReader, ".csv": can.CSVReader}[self.suffix]
        looks_like_frame = _FRAME_LINE[self.suffix]
        raw = open_regular(self.path, "log", LogError)
        magic = raw.read(2)
        raw.seek(0)
        fh = GzipStream(raw, self.path) if magic == b"\x1f\x8b" else raw  # the lines before damage are kept
        prelude: list[str] | None = None
        lines = _Lines(fh, [])

        def dropped(items: list[tuple[int, str]]) -> None:
            if prelude is None:
                return  # header lines before the first frame
            bad = [ln for ln, text in items if looks_like_frame.match(text)]
            stats.add("malformed", bad)

        try:
            while True:
                reader = cls(file=lines)
                try:
                    for msg in reader:
                        if prelude is None:
                            prelude = [t for _, t in lines.pending[:-1]][:_PRELUDE_MAX]
                            lines.pending = lines.pending[-1:]
                        *skipped, (ln, _) = lines.pending or [(lines.line, "")]
                        dropped(skipped)
                        stats.add("malformed", lines.too_long)
                        lines.pending, lines.too_long = [], []
                        yield msg, ln
                    break
                except (OSError, EOFError, gzip.BadGzipFile) as exc:  # damaged gzip stream
                    stats.add("corrupt_file", [lines.line + 1])
                    logger.warning(
                        "%s: stream damaged after line %d (%s); reading stops there",
                        self.path,
                        lines.line,
                        exc,
                    )
                    lines.pending = []
                    break
                except Exception as exc:  # noqa: BLE001 - python-can raised on one line: count it, go on after it
                    if prelude is None:
                        prelude = [t for _, t in lines.pending[:-1]][:_PRELUDE_MAX]
                    *skipped, (ln, _) = lines.pending or [(lines.line, "")]
                    dropped(skipped)
                    kind = (
                        "bad_hex" if isinstance(exc, binascii.Error) or "base 16" in str(exc) else "malformed"
                    )
                    stats.add("truncated" if lines.unterminated else kind, [ln])
                    lines.pending = []
                    lines.prelude = list(prelude)
            dropped(lines.pending)
            stats.add("malformed", lines.too_long)
        finally:
            fh.close()
            raw.close()

    def __iter__(self) -> Iterator[CanFrames]:
        st = PycanState(**vars(self.state))
        skip = st.messages
        acc = LineStats()  # what the message source counts; emptied at each chunk (and after a resume's skip)
        batch: list = []
        nums: list[int] = []
        seen = 0
        for msg, ln in self._messages(acc):
            seen += 1
            if seen <= skip:  # before the resume position: its counts are in self.stats already
                if seen == skip:
                    _clear(acc)
                continue
            batch.append(msg)
            nums.append(ln)
            if len(batch) >= self.chunk_frames:
                yield self._flush(batch, nums, acc, st, seen)
                batch, nums = [], []
        if seen < skip:
            raise LogError(f"{self.path}: shorter than the resume position ({skip} messages)")
        yield self._flush(batch, nums, acc, st, seen)

    def _flush(self, batch: list, nums: list[int], acc: LineStats, st: PycanState, seen: int) -> CanFrames:
        frames, _, st.prev_t = frames_from_messages(batch, 0, acc, st.prev_t, self.max_jump_s, nums)
        st.messages = seen
        st.line = nums[-1] if nums else st.line
        self.stats.merge(acc)
        _clear(acc)
        self.state = PycanState(**vars(st))
        return frames


def _clear(stats: LineStats) -> None:
    stats.counts.clear()
    stats.first.clear()
    stats.jumps = 0
    stats.first_jumps.clear()


def read_log(path: str | os.PathLike, max_jump_s: float = DEFAULT_MAX_JUMP_S) -> tuple[CanFrames, LineStats]:
    """Read any CAN log whole: candump through the fast reader, others through :class:`PycanReader`."""
    if not isinstance(path, str | bytes | os.PathLike):
        raise LogError(f"a CAN log is a file path, got {type(path).__name__}")
    if is_candump(path):
        from .candump import read_candump

        return read_candump(path, max_jump_s=max_jump_s)
    reader = PycanReader(path, max_jump_s=max_jump_s)
    frames = CanFrames.concat(list(reader))
    logger.debug("read %s with python-can: %d frames, %d skipped", path, len(frames), reader.stats.total)
    return frames, reader.stats
