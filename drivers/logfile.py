"""Log files as byte streams: open (plain or gzip, by magic bytes), resume at an offset, cut into lines.

Shared by the line-oriented log readers (:mod:`.candump`, :mod:`.csv_log`):
:func:`open_log_bytes`, :func:`skip_to` and :class:`LineBlocks` (bounded
chunks of whole lines, over-long lines and damaged streams as events).
Failures to open are one-line :class:`~gbe_filters.errors.LogError` s.
"""

from __future__ import annotations

import gzip
import logging
import os
import zlib

from gbe_filters.errors import LogError

logger = logging.getLogger(__name__)


def open_log_bytes(path: str | os.PathLike):
    """Open a log as a binary stream, transparently decompressing gzip (by magic bytes).

    Only regular files: a FIFO, a device (``/dev/zero``, ``/dev/urandom``) or a
    directory is one :class:`~gbe_filters.errors.LogError` line, never an endless read.
    """
    from gbe_filters.files.fileio import open_regular

    fh = open_regular(path, "log", LogError)
    magic = fh.read(2)
    fh.seek(0)
    if magic == b"\x1f\x8b":
        logger.debug("%s: gzip", path)
        return GzipStream(fh, path)
    return fh


class GzipStream:
    """A gzip file's content, decompressed by :mod:`zlib`, that gives up every byte before damage.

    :class:`gzip.GzipFile` raises on the read that meets a damaged block, a cut-off end or trailing
    garbage, and the bytes that read decompressed are lost with it (a whole small log).  Here the
    compressed file is fed in pieces of :data:`PIECE` bytes; at damage the piece is fed again byte by
    byte from the decompressor's state before it, so the content up to the damaged byte is delivered,
    and only the *next* read raises :class:`OSError` naming the damage (what
    :class:`LineBlocks` reports as ``CORRUPT``).  What is delivered does not depend on the sizes read.
    Concatenated members are read one after the other; trailing zero padding is ignored.
    """

    PIECE = 1 << 16
    MAX_RATIO = 200
    """Decompressed bytes per compressed byte beyond which (after :attr:`RATIO_AFTER`) the stream is a bomb.

    Logs compress 5-30 times (candump about 8, CSV 10-25); 2 MB of gzipped blank lines give 2 GB."""
    RATIO_AFTER = 16 << 20
    """Decompressed bytes before the ratio is judged (small files may compress better)."""

    def __init__(self, raw, path: str | os.PathLike = "") -> None:
        self.raw = raw
        self.path = path
        self._d = zlib.decompressobj(16 + zlib.MAX_WBITS)
        self._buf = bytearray()
        self._done = False
        self.damage: str | None = None  # what stopped the stream (None: it ended well)
        self._fed = False  # the member in progress has been fed data
        self._n_in = 0  # compressed bytes read
        self._n_out = 0  # bytes decompressed

    def __enter__(self) -> GzipStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.raw.close()

    def read(self, n: int = -1) -> bytes:
        while (n < 0 or len(self._buf) < n) and not self._done:
            self._fill()
        if not self._buf and self.damage is not None:
            raise OSError(f"{self.path}: {self.damage}")
        k = len(self._buf) if n < 0 else min(n, len(self._buf))
        out = bytes(self._buf[:k])
        del self._buf[:k]
        return out

    def readline(self, limit: int = -1) -> bytes:
        """One line (with its newline), or at most ``limit`` bytes of it; b"" at the end."""
        while not self._done:
            j = self._buf.find(b"\n")
            if j >= 0 or (0 <= limit <= len(self._buf)):
                break
            self._fill()
        j = self._buf.find(b"\n")
        k = j + 1 if j >= 0 else len(self._buf)
        if limit >= 0:
            k = min(k, limit)
        if k == 0 and self.damage is not None:
            raise OSError(f"{self.path}: {self.damage}")
        out = bytes(self._buf[:k])
        del self._buf[:k]
        return out

    def _fill(self) -> None:
        piece = self.raw.read(self.PIECE)
        if not piece:
            if self._fed and not self._d.eof:
                self._stop("the compressed stream is cut off")
            self._done = True
            return
        self._n_in += len(piece)
        before = len(self._buf)
        self._feed(piece)
        self._n_out += len(self._buf) - before
        if self._n_out > self.RATIO_AFTER and self._n_out > self.MAX_RATIO * self._n_in:
            self._stop(f"decompresses over {self.MAX_RATIO} times (a decompression bomb): read no further")

    def _feed(self, data: bytes) -> None:
        while data:
            before = self._d.copy()
            try:
                self._buf += self._d.decompress(data)
                self._fed = True
            except zlib.error:  # salvage: byte by byte from the state before this piece, up to the damage
                for i in range(len(data)):
                    try:
                        self._buf += before.decompress(data[i : i + 1])
                    except zlib.error:
                        break
                self._stop("the compressed stream is damaged")
                return
            if not self._d.eof:
                return
            data = self._d.unused_data  # after a member: another, or the end
            while len(data) < 2:  # the magic may straddle a piece boundary (cat a.gz b.gz)
                more = self.raw.read(self.PIECE)
                if not more:
                    break
                data += more
            self._d, self._fed = zlib.decompressobj(16 + zlib.MAX_WBITS), False
            if not data:
                self._done = True
                return
            if not data.startswith(b"\x1f\x8b"):
                while data and not data.strip(b"\x00"):  # zero padding to the end is fine
                    data = self.raw.read(self.PIECE)
                if data:
                    self._stop("trailing garbage after the compressed data")
                else:
                    self._done = True
                return

    def _stop(self, why: str) -> None:
        self.damage = why
        self._done = True
        logger.warning("%s: %s; the content before it is read", self.path, why)


def skip_to(fh, offset: int, path: str | os.PathLike) -> None:
    """Move a stream from :func:`open_log_bytes` to ``offset`` bytes of (decompressed) content."""
    if offset <= 0:
        return
    if isinstance(fh, GzipStream | gzip.GzipFile):
        left = offset
        while left > 0:
            got = fh.read(min(left, 16 << 20))
            if not got:
                raise LogError(f"{path}: shorter than the resume position ({offset} bytes)")
            left -= len(got)
    else:
        fh.seek(offset)


LINES, OVERLONG, SKIPPED, CORRUPT = "lines", "overlong", "skipped", "corrupt"
"""Kinds of :class:`LineBlocks` events."""


class LineBlocks:
    """The line-aligned blocks of a byte stream, read in chunks of bounded size, as events.

    Iterating yields ``(kind, data, n)``:

    ``(LINES, buf, terminated)``  complete lines (``terminated`` 1) or, at the end, the last
                                  unterminated one (0); the consumer parses them and advances
                                  its position by ``len(buf)`` bytes and their lines
    ``(OVERLONG, b"", nbytes)``   no newline within ``max_line`` bytes: the line in progress is
                                  malformed; its first ``nbytes`` are dropped (count it, advance)
    ``(SKIPPED, b"", nbytes)``    more bytes of that line dropped; ``data == b"\\n"`` when the
                                  chunk held its end (the line is over: count it as consumed)
    ``(CORRUPT, carry, 0)``       the stream failed (damaged or cut-off gzip): ``carry`` is the
                                  unterminated rest, the events end

    A LINES event always comes before the OVERLONG that follows it, so a
    position saved after consuming LINES is at a line boundary.
    ``bytes_read`` counts the bytes read from the stream so far.
    """

    def __init__(self, fh, chunk_bytes: int, max_line: int) -> None:
        self.fh = fh
        self.chunk_bytes = max(int(chunk_bytes), 1)
        self.max_line = int(max_line)
        self.bytes_read = 0

    def __iter__(self):
        carry = b""
        skipping = False  # inside an over-long line: drop bytes until its newline
        while True:
            try:
                chunk = self.fh.read(self.chunk_bytes)
            except (EOFError, OSError, zlib.error):
                yield CORRUPT, carry, 0
                return
            self.bytes_read += len(chunk)
            eof = not chunk
            if skipping:
                j = chunk.find(b"\n")
                if j < 0:
                    if chunk:
                        yield SKIPPED, b"", len(chunk)
                    if eof:
                        return
                    continue
                yield SKIPPED, b"\n", j + 1
                chunk, skipping = chunk[j + 1 :], False
            buf = carry + chunk
            if eof:
                if buf:
                    yield LINES, buf, 0
                return
            cut = buf.rfind(b"\n")
            carry = buf[cut + 1 :]
            if cut >= 0:
                yield LINES, buf[: cut + 1], 1
            if len(carry) > self.max_line:
                yield OVERLONG, b"", len(carry)
                carry, skipping = b"", True
