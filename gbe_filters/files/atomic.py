"""Atomic output files: written to a temp file next to the target, renamed only on success.

A crash, an exception or Ctrl-C in the middle never leaves a half-written
output: either the old target (or none) or the complete new one exists.
A writer killed outright (SIGKILL) cannot remove its temp file; its name carries the writer's process
id, and the next writer of the same target removes those whose process is gone
(:func:`remove_stale_temps`).  A target that exists but is not a regular file (a device such as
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
    if st is not None:
        if not stat.S_ISREG(st.st_mode):
            from gbe_filters.files.fileio import kind_of

            raise OutputError(f"cannot write {p}: it is {kind_of(st.st_mode)}, not a regular file (refused)")
        for q in inputs:
            if q is None:
                continue
            try:
                qs = os.stat(q)
            except OSError:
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
    except OSError:  # another user's process (PermissionError): alive
        return True
    return True


def remove_stale_temps(path: str | os.PathLike) -> int:
    """Remove the temp files that writers of ``path`` killed outright (SIGKILL, power loss) left behind.

    A writer's temp file is ``NAME.<pid>.<random>.tmp`` next to the target; one whose process is gone
    is stale and removed (a living process's, or one of another format, is never touched).  Returns how
    many were removed (logged).
    """
    p = Path(path)
    removed = 0
    try:
        names = os.listdir(p.parent)
    except OSError:
        return 0
    prefix = p.name + "."
    for name in names:
        if not (name.startswith(prefix) and name.endswith(".tmp")):
            continue
        pid = name[len(prefix) :].split(".", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid() or _alive(int(pid)):
            continue
        try:
            os.unlink(p.parent / name)
        except OSError:
            continue
        removed += 1
        logger.info("removed %s, left by a writer of %s that was killed", p.parent / name, p.name)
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
