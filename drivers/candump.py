"""candump ``-l`` logs (plain or gzip): the fast vectorised reader and the writer.

A candump log line looks like::

    (1436.000000) vcan0 1DB#0123456789ABCDEF        classical CAN, 0..8 bytes
    (1436.000000) vcan0 12345678#DEAD              29-bit identifier (8 hex digits)
    (1436.000000) can1 123##1001122...             CAN FD (flags nibble, 0..64 bytes)
    (1436.000000) vcan0 123#R                      remote frame (skipped, counted)
    (1436.000000) vcan0 123#00 R                   optional direction flag (R/T)

The whole buffer is parsed with numpy: newline and delimiter positions are
found once, every field is gathered into fixed-width byte matrices and decoded
with lookup tables, so no Python code runs per line.  Lines that cannot be
parsed are *counted by kind* (with the first few line numbers) and skipped,
never raised:

``malformed``       structure wrong: parentheses, spaces, ``#``, ID length, timestamp
``truncated``       an unterminated last line that does not parse, odd number of hex digits
``bad_hex``         non-hex character in the identifier or the data
``bad_dlc``         more than 8 data bytes on a classical frame, invalid CAN FD length
``time_backwards``  timestamp slightly earlier than the latest one kept (frame dropped)
``remote``, ``error_frame``  valid lines without signal data (skipped)
``corrupt_file``    the gzip stream is damaged or cut off (reading stops there)

Jumps of the clock by more than ``max_jump_s``, forward or backward (a
reset, or a corrupt timestamp and the return from it), are counted separately
(:attr:`LineStats.jumps`); those frames are kept and the segmenter treats the
step as a gap (see :func:`time_order`).

Timestamps are parsed exactly as ``float(text)`` would: the digits are read as
integers and divided once by a power of ten (exact while the value times
10**decimals stays below 2**53, i.e. up to 9e9 s at microsecond resolution).

The writer side is :func:`candump_lines` / :class:`CandumpWriter` (what
``gbe sumo --can-log`` and the demo write).  Other formats (ASC, BLF, TRC,
CSV, ...) go through python-can: :mod:`gbe_filters.drivers.pycan_log`.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Generator, Iterator
from dataclasses import dataclass
from typing import TypeVar

from gbe_filters.files.atomic import AtomicWriter

from .candump_parse import MAX_LINE, parse_lines
from .frames import DEFAULT_MAX_JUMP_S, CanFrames, LineStats
from .logfile import LINES, OVERLONG, SKIPPED, LineBlocks, open_log_bytes, skip_to

logger = logging.getLogger(__name__)

DEFAULT_CHUNK_BYTES = 1 << 20
"""Decompressed bytes per chunk: small enough for the per-line temporaries to stay in cache."""

DEFAULT_EPOCH_S = 1_700_000_000.0
"""Epoch added to frame times by the writer (the encoder's frames start at t = 0)."""


@dataclass
class ReaderState:
    """Position of a :class:`CandumpReader` (checkpointable: plain numbers)."""

    offset: int = 0  # bytes of the (decompressed) stream consumed, at a line boundary
    lines: int = 0  # lines consumed
    prev_t: float = -math.inf

    def to_dict(self) -> dict:
        return {"offset": self.offset, "lines": self.lines, "prev_t": self.prev_t}

    @classmethod
    def from_dict(cls, d: dict) -> ReaderState:
        return cls(int(d["offset"]), int(d["lines"]), float(d["prev_t"]))


class CandumpReader:
    """Chunked candump reader: iterate to get :class:`~gbe_filters.drivers.frames.CanFrames` per chunk.

    Results do not depend on ``chunk_bytes``.  ``state`` (see :class:`ReaderState`)
    is the position after the last chunk yielded; pass it back to resume.

    Parameters
    ----------
    path : path of a candump ``-l`` log, plain or gzip
    chunk_bytes : decompressed bytes per chunk
    max_jump_s : forward time steps larger than this are counted as jumps
    state : where to resume (offset must be a line boundary written by this class)
    stats : LineStats
        Counts of skipped lines to continue.
    prefetch : read and parse the next chunk in a background thread while the
        caller works on this one (same results)
    """

    def __init__(
        self,
        path: str | os.PathLike,
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        max_jump_s: float = DEFAULT_MAX_JUMP_S,
        state: ReaderState | None = None,
        stats: LineStats | None = None,
        prefetch: bool = False,
    ) -> None:
        self.path = path
        self.prefetch = bool(prefetch)
        self.chunk_bytes = max(int(chunk_bytes), 1024)
        self.max_jump_s = max_jump_s
        self.state = state or ReaderState()
        self.stats = stats or LineStats()
        self.bytes_read = 0

    def __iter__(self) -> Iterator[CanFrames]:
        src = self._chunks(ReaderState(**vars(self.state)))
        if self.prefetch:
            src = _prefetch(src)
        for frames, state, delta, nbytes in src:
            self.state = state
            self.stats.merge(delta)
            self.bytes_read += nbytes
            yield frames

    def _chunks(self, st: ReaderState) -> Generator[tuple[CanFrames, ReaderState, LineStats, int]]:
        """(frames, position after them, skip counts in them, bytes read) per chunk."""
        delta = LineStats()
        nread = 0

        def out(frames: CanFrames):
            nonlocal delta, nread
            item = (frames, ReaderState(**vars(st)), delta, nread)
            delta, nread = LineStats(), 0
            return item

        def parse(buf: bytes, terminated: bool) -> CanFrames:
            delta.lines_seen = 0
            frames, _, st.prev_t = parse_lines(buf, st.lines, st.prev_t, self.max_jump_s, delta, terminated)
            st.lines += delta.lines_seen
            st.offset += len(buf)
            return frames

        with open_log_bytes(self.path) as fh:
            skip_to(fh, st.offset, self.path)
            blocks = LineBlocks(fh, self.chunk_bytes, 4 * MAX_LINE)
            seen = 0
            for kind, data, n in blocks:
                nread += blocks.bytes_read - seen
                seen = blocks.bytes_read
                if kind == LINES:
                    yield out(parse(data, terminated=bool(n)))
                elif (
                    kind == OVERLONG
                ):  # one malformed line; the state stays at its start until the next yield
                    delta.add("malformed", [st.lines + 1])
                    st.offset += n
                elif kind == SKIPPED:
                    st.offset += n
                    st.lines += data == b"\n"
                else:  # CORRUPT
                    delta.add("corrupt_file", [st.lines + 1])
                    logger.warning(
                        "%s: compressed stream damaged after line %d; reading stops there",
                        self.path,
                        st.lines,
                    )
                    yield out(parse(data, terminated=False) if data else CanFrames.empty())
                    return
            nread += blocks.bytes_read - seen
        if delta.total or delta.jumps or nread:
            yield out(CanFrames.empty())


_END = object()
_T = TypeVar("_T")


def _prefetch(gen: Generator[_T], depth: int = 2) -> Generator[_T]:
    """Run ``gen`` in a background thread, ``depth`` items ahead (zlib and numpy release the GIL)."""
    import queue
    import threading

    q: queue.Queue = queue.Queue(depth)
    stop = threading.Event()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            for item in gen:
                if not put(item):
                    return
            put(_END)
        except BaseException as exc:  # handed to the consumer, raised there
            put(("__error__", exc))
        finally:
            gen.close()

    th = threading.Thread(target=work, name="candump-prefetch", daemon=True)
    th.start()
    try:
        while True:
            item = q.get()
            if item is _END:
                return
            if isinstance(item, tuple) and len(item) == 2 and item[0] == "__error__":
                raise item[1]
            yield item
    finally:
        stop.set()


def read_candump(
    path: str | os.PathLike, max_jump_s: float = DEFAULT_MAX_JUMP_S, chunk_bytes: int = DEFAULT_CHUNK_BYTES
) -> tuple[CanFrames, LineStats]:
    """Read a whole candump log (plain or gzip) into one :class:`~gbe_filters.drivers.frames.CanFrames`.

    Returns the frames and the counts of skipped lines; raises :class:`~gbe_filters.errors.LogError`
    only if the file cannot be opened.
    """
    reader = CandumpReader(path, chunk_bytes=chunk_bytes, max_jump_s=max_jump_s)
    frames = CanFrames.concat(list(reader))
    return frames, reader.stats


def candump_lines(frames: CanFrames, epoch_s: float = DEFAULT_EPOCH_S) -> str:
    """candump ``-l`` text for classical frames: ``(1700000012.345600) vcan0 100#0011...``."""
    out = []
    for i in range(len(frames)):
        name = frames.channels[int(frames.channel[i])] if frames.channels else "vcan0"
        cid = int(frames.can_id[i])
        ident = f"{cid:08X}" if frames.extended[i] else f"{cid:03X}"
        payload = bytes(frames.data[i, : int(frames.dlc[i])]).hex().upper()
        out.append(f"({epoch_s + float(frames.t[i]):.6f}) {name} {ident}#{payload}\n")
    return "".join(out)


class CandumpWriter(AtomicWriter):
    """Write a candump log atomically (:class:`gbe_filters.files.atomic.AtomicWriter`; ``.gz`` compresses).

    Use as a context manager; on an exception the target is left untouched.
    """

    def __init__(self, path: str | os.PathLike, epoch_s: float = DEFAULT_EPOCH_S) -> None:
        super().__init__(path)
        self.epoch_s = float(epoch_s)
        self.frames_written = 0

    def write_frames(self, frames: CanFrames) -> None:
        """Append frames as candump lines."""
        self.write(candump_lines(frames, self.epoch_s).encode("ascii"))
        self.frames_written += len(frames)
