"""Atomic output files: written to a temp file next to the target, renamed only on success.

A crash, an exception or Ctrl-C in the middle never leaves a half-written
output: either the old target (or none) or the complete new one exists.
A writer killed outright (SIGKILL) cannot remove its temp file; its name carries the writer's process
id, and the next writer of the same target removes those whose process is gone and that are over an
hour old (:func:`remove_stale_temps`).  A target that exists but is not a regular file (a device such as
``/dev/full``, a FIFO, a directory) is refused before anything is written
(:func:`check_output`), and so is a target that is one of the run's inputs
(same file, by device and inode), so an output can never replace an input.
"""

from __future__ import annotations

import gzip
import logging
import os
import stat
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO, Self

from gbe_filters.errors import OutputError

logger = logging.getLogger(__name__)


def check_outputs(
    outputs: Mapping[str, str | os.PathLike | None], inputs: Iterable[str | os.PathLike | None] = ()
) -> None:
    """:func:`check_output` for every output of a command (option name -> path; None: not asked for),
    and no two of them on one file: OutputError naming both options."""
    ins = list(inputs)
    seen: dict[str, str] = {}
    for opt, path in outputs.items():
        if path is None:
            continue
        check_output(path, ins)
        real = os.path.realpath(path)
        if real in seen:
            raise OutputError(
                f"{seen[real]} and {opt} name the same file {os.fspath(path)} (one would be lost)"
            )
        seen[real] = opt


def check_output(path: str | os.PathLike, inputs: Iterable[str | os.PathLike | None] = ()) -> None:
    """Refuse (:class:`~gbe_filters.errors.OutputError`) an output path that would harm something.

    Refused: an existing target that is not a regular file (directory, device,
    FIFO, socket), a target that is the same file as one of ``inputs`` (same
    device and inode, through any path or link), and a missing directory.
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputError(f"cannot write {p}: {exc.strerror or exc}") from None
    except ValueError:  # a NUL byte in the path
        raise OutputError(f"cannot write {os.fspath(p)!r}: a path with a NUL byte") from None
    if st is not None:
        if not stat.S_ISREG(st.st_mode):
            from gbe_filters.files.fileio import kind_of

            raise OutputError(f"cannot write {p}: it is {kind_of(st.st_mode)}, not a regular file (refused)")
        for q in inputs:
            if q is None:
                continue
            try:
                qs = os.stat(q)
            except (OSError, ValueError):
                continue
            if (qs.st_dev, qs.st_ino) == (st.st_dev, st.st_ino):
                raise OutputError(
                    f"cannot write {p}: it is the input {os.fspath(q)} (refused, the input is kept)"
                )
    parent = p.parent
    if not parent.is_dir():
        raise OutputError(f"cannot write {p}: no such directory {parent}")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OSError, OverflowError, ValueError):  # another user's process (PermissionError), odd pid: alive
        return True
    return True


STALE_AGE_S = 3600.0
"""A killed writer's temp file is removed only when it is at least this old (a slow or paused writer
on another host or in another PID namespace shares no process table with us)."""


def remove_stale_temps(path: str | os.PathLike) -> int:
    """Remove the temp files that writers of ``path`` killed outright (SIGKILL, power loss) left behind.

    A writer's temp file is exactly ``NAME.<pid>.<8 random characters>.tmp`` next to the target (as
    :class:`AtomicWriter` makes them); one whose process is gone and that is older than
    :data:`STALE_AGE_S` is stale and removed.  Anything else -- a living process's, a young one, a file of
    another name such as ``NAME.2024.tmp`` or the temp file of a target ``NAME.<digits>`` -- is never
    touched.  Returns how many were removed (logged).
    """
    import re
    import time

    p = Path(path)
    pattern = re.compile(rf"{re.escape(p.name)}\.([0-9]{{1,10}})\.[a-z0-9_]{{8}}\.tmp")
    removed = 0
    try:
        names = os.listdir(p.parent)
    except OSError:
        return 0
    now = time.time()
    for name in names:
        m = pattern.fullmatch(name)
        if m is None:
            continue
        pid = int(m.group(1))
        if pid == os.getpid() or _alive(pid):
            continue
        f = p.parent / name
        try:
            st = os.lstat(f)
            if not stat.S_ISREG(st.st_mode) or now - st.st_mtime < STALE_AGE_S:
                continue
            os.unlink(f)
        except OSError:
            continue
        removed += 1
        logger.info("removed %s, left by a writer of %s that was killed", f, p.name)
    return removed


class AtomicWriter:
    """Context manager writing ``path`` atomically (temp file, fsync, rename).

    On an exception inside the ``with`` block (or :meth:`discard`) the temp file
    is removed and the target is left as it was.

    Parameters
    ----------
    path
        Target file.
    compress
        Gzip the content; None (default) = if ``path`` ends in ``.gz``.
        The gzip header carries time 0, so equal content gives identical bytes.
    """

    def __init__(self, path: str | os.PathLike, compress: bool | None = None) -> None:
        self.path = Path(path)
        self.compress = self.path.suffix == ".gz" if compress is None else bool(compress)
        self.bytes_written = 0
        self._tmp: str | None = None
        self._raw: IO[bytes] | None = None
        self._gz: gzip.GzipFile | None = None

    def __enter__(self) -> Self:
        check_output(self.path)
        parent = self.path.parent
        remove_stale_temps(self.path)
        try:
            fd, self._tmp = tempfile.mkstemp(
                prefix=f"{self.path.name}.{os.getpid()}.", suffix=".tmp", dir=parent
            )
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self._raw = os.fdopen(fd, "wb")
        if self.compress:
            self._gz = gzip.GzipFile(filename="", mode="wb", fileobj=self._raw, compresslevel=9, mtime=0)
        return self

    def write(self, data: bytes | str) -> None:
        """Append bytes (or ASCII/UTF-8 text)."""
        if self._raw is None:
            raise OutputError(f"{self.path}: write outside the with-block")
        b = data.encode("utf-8") if isinstance(data, str) else data
        (self._gz or self._raw).write(b)
        self.bytes_written += len(b)

    def _close(self) -> None:
        if self._gz is not None:
            self._gz.close()  # does not close the underlying file
            self._gz = None
        if self._raw is not None:
            self._raw.flush()
            os.fsync(self._raw.fileno())
            self._raw.close()
            self._raw = None

    def discard(self) -> None:
        """Drop everything written so far (the target is not created or changed)."""
        self._close()
        if self._tmp and os.path.exists(self._tmp):
            os.unlink(self._tmp)
        self._tmp = None

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.discard()
            return
        self._close()
        if self._tmp:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(self._tmp, 0o666 & ~umask)  # mkstemp makes 0600; outputs are ordinary files
            os.replace(self._tmp, self.path)
            self._tmp = None
            logger.debug("wrote %s (%d bytes)", self.path, self.bytes_written)


def write_atomic(path: str | os.PathLike, data: bytes | str, compress: bool | None = None) -> None:
    """Write a whole file atomically (see :class:`AtomicWriter`)."""
    with AtomicWriter(path, compress) as w:
        w.write(data)


FIGURE_FORMATS = ("png", "pdf", "svg", "jpg", "jpeg")
"""Formats :func:`save_figure` writes (by the path's suffix; no suffix: PNG)."""


def save_figure(
    fig, path: str | os.PathLike, dpi: int = 110, inputs: Iterable[str | os.PathLike | None] = ()
) -> Path:
    """Render a matplotlib ``Figure`` and write it atomically (:func:`check_output` first).

    The format comes from the suffix (one of :data:`FIGURE_FORMATS`, else
    :class:`~gbe_filters.errors.OutputError`); the figure is rendered to memory before the file is
    touched, so a failed rendering never leaves a partial image.
    """
    import io

    p = Path(path)
    fmt = p.suffix.lower().lstrip(".") or "png"
    if fmt not in FIGURE_FORMATS:
        raise OutputError(f"cannot write {p}: unknown image format {fmt!r} (use {', '.join(FIGURE_FORMATS)})")
    check_output(p, inputs)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi)
    write_atomic(p, buf.getvalue(), compress=False)
    return p
