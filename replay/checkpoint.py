"""Crash-safe checkpoints of a replay or stream: estimator state + position, written atomically.

File layout (JSON)::

    {"format": "gbe-filters/checkpoint", "version": 1, "sha256": "<hex of payload>", "payload": {...}}

Writing: the new file goes to a temp file in the same directory, is fsync'ed,
the current checkpoint (if any) is hard-linked to ``FILE.prev``, then the temp
file is renamed over ``FILE`` and the directory fsync'ed.  A crash at any point
leaves ``FILE`` either the old or the new complete checkpoint, and ``FILE.prev``
the previous good one.  Reading checks the format, the version and the
SHA-256 of the payload, so a truncated or corrupted file is a clear
:class:`~gbe_filters.errors.CheckpointError` (naming ``FILE.prev`` when it exists) -- it is never
overwritten by a failed resume.

Floats are written with ``repr`` precision (``json``), so a resumed run
continues bit-identically.  Checkpoints larger than
:data:`gbe_filters.files.fileio.MAX_SMALL_FILE_BYTES` and paths that are not regular
files are refused without reading; a payload with the right checksum but wrong
field types is a :class:`~gbe_filters.errors.CheckpointError` too (:func:`restoring`).

:class:`RunLock` keeps a second run off the same checkpoint or output: a lock
file ``FILE.lock`` held with ``flock`` for the run's lifetime (the kernel
drops it when the process dies, even by SIGKILL, so a stale lock file never
blocks a later run).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
from collections.abc import Iterator
from pathlib import Path

from gbe_filters.errors import CheckpointError

logger = logging.getLogger(__name__)

FORMAT = "gbe-filters/checkpoint"
VERSION = 2
"""Version 2 (issue 15): inputs identified by content hash, CSV by length and CRC-32, several logs."""


def _digest(payload_text: str) -> str:
    return hashlib.sha256(payload_text.encode("utf-8")).hexdigest()


def prev_path(path: str | os.PathLike) -> Path:
    """Where the previous good checkpoint is kept."""
    p = Path(path)
    return p.with_name(p.name + ".prev")


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def save_checkpoint(path: str | os.PathLike, payload: dict) -> None:
    """Write ``payload`` atomically (temp + fsync + rename), keeping the previous file as ``.prev``."""
    from gbe_filters.files.atomic import AtomicWriter

    path = Path(path)
    body = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    text = (
        f'{{"format":{json.dumps(FORMAT)},"version":{VERSION},"sha256":"{_digest(body)}","payload":{body}}}\n'
    )
    if _is_good(path):  # keep the current good checkpoint as FILE.prev (never a corrupt one), atomically
        keep = prev_path(path)
        link_tmp = Path(str(keep) + ".tmp")
        try:
            link_tmp.unlink(missing_ok=True)
            os.link(path, link_tmp)
            os.replace(link_tmp, keep)
        except OSError:  # no hard links on this file system: copy instead
            keep.write_bytes(path.read_bytes())
    with AtomicWriter(path, compress=False) as w:
        w.write(text)
    logger.debug("checkpoint saved to %s (%d bytes)", path, len(text))
    _fsync_dir(path.parent if str(path.parent) else Path("."))


def _is_good(path: Path) -> bool:
    try:
        load_checkpoint(path)
    except CheckpointError:
        return False
    return True


def load_checkpoint(path: str | os.PathLike) -> dict:
    """Read and verify a checkpoint; raises :class:`~gbe_filters.errors.CheckpointError` (one line) if unusable."""
    path = Path(path)
    prev = prev_path(path)
    hint = (
        f"; the previous good checkpoint is {prev} (resume with --checkpoint {prev})"
        if prev.exists()
        else "; a run stopped before its first chunk writes none: run it again without --resume"
    )
    from gbe_filters.files.fileio import read_limited

    if not path.exists():
        raise CheckpointError(f"no checkpoint {path} to resume from{hint}")
    try:
        raw = read_limited(path, "checkpoint", CheckpointError)
    except CheckpointError as exc:
        raise CheckpointError(f"{exc}{hint}") from None

    def bad(why: str) -> CheckpointError:
        return CheckpointError(f"checkpoint {path} is corrupt or truncated ({why}){hint}")

    try:
        d = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise bad("not UTF-8") from None
    except json.JSONDecodeError as exc:
        raise bad(f"JSON error at line {exc.lineno} column {exc.colno}") from None
    except RecursionError:
        raise bad("nested too deeply") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise bad("not a gbe-filters checkpoint")
    if d.get("version") != VERSION:
        raise CheckpointError(
            f"checkpoint {path}: unknown version {d.get('version')!r} (this version reads {VERSION})"
        )
    payload = d.get("payload")
    if not isinstance(payload, dict):
        raise bad("no payload")
    body = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    if _digest(body) != d.get("sha256"):
        raise bad("checksum mismatch")
    return payload


def settings_diff(new: dict, old: object) -> list[str]:
    """The settings that differ between a run and its checkpoint, as ``key`` or ``key.subkey`` (one level into
    a nested mapping: ``online.estimator``), for the one-line refusal of a resume with other options."""
    saved = old if isinstance(old, dict) else {}
    out = []
    for k in sorted(new):
        a, b = new[k], saved.get(k)
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            out += [f"{k}.{s}" for s in sorted(set(a) | set(b)) if a.get(s) != b.get(s)]
        else:
            out.append(k)
    return out


@contextlib.contextmanager
def restoring(path: str | os.PathLike) -> Iterator[None]:
    """Turn any error while restoring a checkpoint's fields into one :class:`~gbe_filters.errors.CheckpointError` line.

    A payload can have a valid checksum and still hold the wrong types (hand
    made, or from a buggy writer); whatever breaks while it is applied is
    reported as such, never as a traceback.
    """
    try:
        yield
    except CheckpointError:
        raise
    except Exception as exc:  # noqa: BLE001 - wrong types anywhere in the payload
        from gbe_filters.errors import GbeError

        if isinstance(exc, GbeError):
            raise
        raise CheckpointError(
            f"checkpoint {path} has malformed fields ({type(exc).__name__}: {str(exc)[:200]})"
        ) from None


class RunLock:
    """An exclusive lock on ``PATH.lock`` for one run; a second run on the same path fails at once.

    Use as a context manager.  The lock file is removed when the run ends;
    one left by a killed run is not locked any more and is simply taken over.
    """

    def __init__(self, path: str | os.PathLike, what: str = "output") -> None:
        self.target = Path(path)
        self.path = self.target.with_name(self.target.name + ".lock")
        self.what = what
        self._fd: int | None = None

    def __enter__(self) -> RunLock:
        import fcntl

        from gbe_filters.files.atomic import check_output

        check_output(self.path)
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise CheckpointError(
                    f"cannot lock {self.what} {self.target}: {exc.strerror or exc}"
                ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                raise CheckpointError(
                    f"{self.what} {self.target} is in use by another run (lock {self.path})"
                ) from None
            try:  # the file may have been removed by the run that held it just before: lock the current one
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        os.close(self._fd)
        self._fd = None
