"""python-can log formats (ASC, BLF, TRC, CSV, MF4, SQLite) and python-can messages as :class:`CanFrames`.

A python-can ASC line looks like::

    0.012345 1  1DB             Rx   d 8 01 23 45 67 89 AB CD EF

Files are read through :class:`can.LogReader`; live messages (a python-can
bus) are batched with :func:`frames_from_messages`.  Error and remote frames
are counted and skipped like the candump reader's bad lines.
"""

from __future__ import annotations

import logging
import math
import os

import numpy as np

from gbe_filters.errors import GbeError, LogError

from .frames import DEFAULT_MAX_JUMP_S, CanFrames, LineStats, time_order

logger = logging.getLogger(__name__)

PYTHON_CAN_SUFFIXES = (".asc", ".blf", ".trc", ".csv", ".mf4", ".db")
"""Log formats read through python-can's :class:`can.LogReader`."""


def is_candump(path: str | os.PathLike) -> bool:
    """True unless the suffix (ignoring ``.gz``) names a python-can format."""
    name = os.fspath(path).lower()
    if name.endswith(".gz"):
        name = name[:-3]
    return not name.endswith(PYTHON_CAN_SUFFIXES)


def frames_from_messages(messages, line_offset: int = 0, stats: LineStats | None = None,
                         prev_t: float = -math.inf, max_jump_s: float = DEFAULT_MAX_JUMP_S
                         ) -> tuple[CanFrames, LineStats, float]:  # fmt: skip
    """Columnar frames from python-can messages (error/remote frames counted and skipped).

    Returns the frames, the skip counts (added to ``stats`` if given) and the
    latest timestamp (pass it back as ``prev_t`` for the next batch).
    """
    stats = LineStats() if stats is None else stats
    ts, ids, ext, dlc, fd, chans, lines, rows = [], [], [], [], [], [], [], []
    names: dict[str, int] = {}
    for i, msg in enumerate(messages):
        ln = line_offset + i + 1
        if msg.is_error_frame:
            stats.add("error_frame", [ln])
            continue
        if msg.is_remote_frame:
            stats.add("remote", [ln])
            continue
        t = float(msg.timestamp)
        if not math.isfinite(t):
            stats.add("malformed", [ln])
            continue
        payload = bytes(msg.data or b"")[:64]
        ts.append(t)
        ids.append(msg.arbitration_id)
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
    frames = CanFrames(t_arr, np.array(ids, dtype=np.uint32), np.array(ext, dtype=bool),
                       np.array(dlc, dtype=np.uint8), data, np.array(fd, dtype=bool),
                       np.array(chans, dtype=np.int16), list(names), line_no).take(np.flatnonzero(~back))  # fmt: skip
    return frames, stats, latest


def read_log(path: str | os.PathLike, max_jump_s: float = DEFAULT_MAX_JUMP_S) -> tuple[CanFrames, LineStats]:
    """Read any CAN log: candump through the fast reader, others through ``can.LogReader``."""
    if is_candump(path):
        from .candump import read_candump

        return read_candump(path, max_jump_s=max_jump_s)
    if not os.path.exists(path):
        raise LogError(f"{path}: no such file")
    import can

    try:
        with can.LogReader(path) as reader:
            frames, stats, _ = frames_from_messages(reader)
            logger.debug("read %s with python-can: %d frames, %d skipped", path, len(frames), stats.total)
            return frames, stats
    except GbeError:
        raise
    except Exception as exc:  # python-can readers raise many types on bad files
        raise LogError(f"{path}: cannot read as {os.path.splitext(os.fspath(path))[1]} log "
                       f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None  # fmt: skip
