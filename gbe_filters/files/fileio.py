"""Reading inputs safely: only regular files, never an unbounded read, never a hang.

Every file the toolbox reads (logs, model files, profiles, DBCs, checkpoints)
is checked with :func:`check_regular` first: a FIFO would block the reader
forever, ``/dev/zero`` or ``/dev/urandom`` would be read without end, a
directory is not a file.  Small structured files (model, profile, DBC,
checkpoint) are read whole with :func:`read_limited`, which refuses files
above a stated limit (:data:`MAX_SMALL_FILE_BYTES`) instead of reading them.

Every path is opened with ``O_NONBLOCK`` and checked again on the open
descriptor (``fstat``), so a file swapped for a FIFO between the check and the
open cannot hang the reader either.
"""

from __future__ import annotations

import hashlib
import os
import stat
from collections.abc import Sequence
from pathlib import Path

from gbe_filters.errors import GbeError, InputError

MAX_SMALL_FILE_BYTES = 64 << 20
"""Model files, profiles, DBCs and checkpoints larger than this (64 MiB) are refused, not read."""


def kind_of(mode: int) -> str:
    """A file type in words (``a FIFO``, ``a character device`` ...)."""
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def check_regular(
    path: str | os.PathLike, what: str = "file", error: type[GbeError] = InputError
) -> os.stat_result:
    """``os.stat`` of ``path``, raising ``error`` (one line) unless it is an existing regular file."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise error(f"{os.fspath(path)}: cannot read {what} (no such file)") from None
    except OSError as exc:
        raise error(f"{os.fspath(path)}: cannot read {what} ({exc.strerror or exc})") from None
    except ValueError:  # a NUL byte in the path: no file can have that name
        raise error(f"{os.fspath(path)!r}: cannot read {what} (a path with a NUL byte)") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{os.fspath(path)}: is {kind_of(st.st_mode)}, not a regular {what}")
    return st


def check_output_dir(path: str | os.PathLike, option: str, error: type[GbeError] = InputError) -> Path:
    """An output directory given as ``option``: an existing directory, or a new one in an existing directory
    (created by the caller); one-line ``error`` for an existing non-directory or a missing parent, as an
    output file's missing directory is refused."""
    p = Path(path)
    if "\0" in os.fspath(path):  # no directory can have that name
        raise error(f"{option} {os.fspath(path)!r}: a path with a NUL byte")
    if p.exists() and not p.is_dir():
        what = "a file" if p.is_file() else kind_of(p.stat().st_mode)
        raise error(f"{option} {os.fspath(path)}: is {what}, not a directory")
    parent = p.absolute().parent
    if not p.exists() and not parent.is_dir():
        raise error(f"{option} {os.fspath(path)}: its directory {os.fspath(parent)} does not exist")
    return p


def open_regular(path: str | os.PathLike, what: str = "file", error: type[GbeError] = InputError):
    """Open a regular file for binary reading (non-blocking open, type checked on the descriptor)."""
    check_regular(path, what, error)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise error(f"{os.fspath(path)}: cannot open {what} ({exc.strerror or exc})") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise error(f"{os.fspath(path)}: is {kind_of(st.st_mode)}, not a regular {what}")
    return os.fdopen(fd, "rb")


def read_limited(
    path: str | os.PathLike,
    what: str = "file",
    error: type[GbeError] = InputError,
    max_bytes: int = MAX_SMALL_FILE_BYTES,
) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (larger: ``error``, without reading it)."""
    with open_regular(path, what, error) as fh:
        data = fh.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise error(f"{os.fspath(path)}: {what} larger than {max_bytes >> 20} MiB, refused")
    return data


def sha256_file(
    path: str | os.PathLike, what: str = "file", error: type[GbeError] = InputError
) -> tuple[int, str]:
    """(size, SHA-256 hex) of a regular file's whole content."""
    h = hashlib.sha256()
    n = 0
    with open_regular(path, what, error) as fh:
        while block := fh.read(1 << 20):
            h.update(block)
            n += len(block)
    return n, h.hexdigest()


def file_identity(path: str | os.PathLike, what: str = "file", error: type[GbeError] = InputError) -> dict:
    """``{"path": absolute path, "size": bytes, "sha256": hex}`` of a regular file (what a resume compares)."""
    size, digest = sha256_file(path, what, error)
    return {"path": str(Path(path).resolve()), "size": size, "sha256": digest}


def check_distinct(paths: Sequence[str | os.PathLike], what: str = "log") -> None:
    """Refuse (InputError) a file given twice (the same file through another path or a link)."""
    seen: dict[tuple[int, int], str] = {}
    for p in paths:
        try:
            st = os.stat(p)
        except (OSError, ValueError):
            continue  # reported by the reader, in one line
        key = (st.st_dev, st.st_ino)
        if key in seen:
            same = "" if os.fspath(p) == seen[key] else f" (as {seen[key]})"
            raise InputError(f"{what} {os.fspath(p)} is given twice{same}: each is replayed once")
        seen[key] = os.fspath(p)
