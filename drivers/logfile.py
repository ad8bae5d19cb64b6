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
        return gzip.GzipFile(fileobj=fh, mode="rb")
    return fh


def skip_to(fh, offset: int, path: str | os.PathLike) -> None:
    """Move a stream from :func:`open_log_bytes` to ``offset`` bytes of (decompressed) content."""
    if offset <= 0:
        return
    if isinstance(fh, gzip.GzipFile):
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
