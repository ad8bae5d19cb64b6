"""Library-level replay: one or more CAN logs through the ``gbe replay`` pipeline, no CLI.

:func:`replay_logs` is what ``gbe replay`` does for one log, as a function:
the same pipeline (:func:`gbe_filters.replay.can_setup.build_pipeline` -> decoder ->
segmenter -> :class:`gbe_filters.replay.pipeline.OnlineTracker`), the same frame source
(:class:`LogFrames`, also used by ``gbe replay``) and the same summary
(:meth:`gbe_filters.replay.pipeline.CanPipeline.summary`).  Several logs of one vehicle
are fed one after the other into one pipeline, so its estimator carries on
from log to log (time gaps between logs end the segment in progress, as a gap
inside a log would).  ``gbe fleet`` runs it per vehicle on Dask workers.

Settings are the ``gbe replay`` options by their argparse names (``profile``,
``dbc``, ``model``, ``estimator``, ``forgetting``, ``saturation``,
``segment_m``, ``max_speed_range``, ``unsteady``, ``no_ke_correction``);
options not given take the CLI's defaults.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from typing import Any

from .can_setup import add_pipeline_args

NO_LIBRARY_OPTIONS = ("checkpoint", "checkpoint_every", "resume", "json", "quiet")
"""CLI-only options of ``gbe replay`` that :func:`replay_logs` does not take."""


class LogFrames:
    """Chunks of frames from any log, with a resumable position.

    candump ``-l`` logs (plain or gzip) stream through the fast
    :class:`~gbe_filters.drivers.candump.CandumpReader`; other formats are read whole by
    python-can and cut into chunks.
    """

    def __init__(self, path: str, chunk_bytes: int, position: dict | None, stats) -> None:
        from gbe_filters.drivers.candump import CandumpReader, ReaderState
        from gbe_filters.drivers.pycan_log import is_candump, read_log

        self.candump = is_candump(path)
        if self.candump:
            state = ReaderState.from_dict(position) if position else None
            self.reader = CandumpReader(path, chunk_bytes=chunk_bytes, state=state, stats=stats)
            self.stats = self.reader.stats
        else:
            frames, self.stats = read_log(path)
            self.all = frames
            self.next = int(position["frame"]) if position else 0
            self.step = max(chunk_bytes // 40, 1)

    def __iter__(self):
        if self.candump:
            yield from self.reader
            return
        import numpy as np

        while self.next < len(self.all):
            idx = np.arange(self.next, min(self.next + self.step, len(self.all)))
            self.next = int(idx[-1]) + 1
            yield self.all.take(idx)

    def position(self) -> dict:
        return self.reader.state.to_dict() if self.candump else {"frame": self.next}

    def progress(self) -> int:
        return self.reader.state.offset if self.candump else self.next


def pipeline_option_names() -> tuple[str, ...]:
    """argparse names of the ``gbe replay`` pipeline options :func:`replay_logs` accepts."""
    p = argparse.ArgumentParser(add_help=False)
    add_pipeline_args(p)
    return tuple(a.dest for a in p._actions if a.dest not in NO_LIBRARY_OPTIONS)


def pipeline_namespace(settings: dict[str, Any]) -> argparse.Namespace:
    """The ``gbe replay`` options (defaults filled in) for a settings dict; ``profile`` is required."""
    from gbe_filters.errors import InputError

    names = pipeline_option_names()
    unknown = sorted(set(settings) - set(names))
    if unknown:
        raise InputError(f"unknown replay setting(s) {', '.join(unknown)} (known: {', '.join(names)})")
    if not settings.get("profile"):
        raise InputError("replay settings need a profile")
    p = argparse.ArgumentParser(add_help=False)
    add_pipeline_args(p)
    args = p.parse_args(["--profile", str(settings["profile"])])
    for k, v in settings.items():
        setattr(args, k, v)
    return args


@dataclass
class ReplayResult:
    """Outcome of :func:`replay_logs`.

    Attributes
    ----------
    summary : the ``gbe replay --json`` summary over all logs (``bad_lines`` merged).
    online : the final :class:`~gbe_filters.online.OnlineModel` (its ``state_dict()``
        continues the estimator exactly).
    logs : per log: ``path``, ``frames`` (decoded from it), ``bad_lines``.
    rows : per-segment CSV rows (only with ``keep_rows``).
    """

    summary: dict[str, Any]
    online: Any
    logs: list[dict[str, Any]] = field(default_factory=list)
    rows: list[dict[str, Any]] = field(default_factory=list)


def replay_logs(paths: list[str | os.PathLike], settings: dict[str, Any], keep_rows: bool = False,
                chunk_bytes: int = 8 << 20) -> ReplayResult:  # fmt: skip
    """Replay logs in the given order through one ``gbe replay`` pipeline (see the module docstring).

    Raises :class:`~gbe_filters.errors.GbeError` subclasses for a missing or
    unreadable log, profile, DBC or model; bad lines inside a log are counted.
    """
    from gbe_filters.drivers.frames import LineStats

    from gbe_filters.errors import LogError

    from .can_setup import build_pipeline

    args = pipeline_namespace(settings)
    args.resume, args.checkpoint = False, None
    pipe = build_pipeline(args)
    total = LineStats()
    logs, rows = [], []
    for path in map(os.fspath, paths):
        if not os.path.exists(path):
            raise LogError(f"{path}: no such file")
        if os.path.isdir(path):
            raise LogError(f"{path}: is a directory, not a log file")
        before = pipe.decoder.stats.frames
        frames = LogFrames(path, chunk_bytes, None, LineStats())
        for chunk in frames:
            out = pipe.feed(chunk)
            if keep_rows:
                rows.extend(out)
        total.merge(frames.stats)
        logs.append({"path": path, "frames": pipe.decoder.stats.frames - before, "bad_lines": frames.stats.to_dict()})
    return ReplayResult(pipe.summary(total), pipe.tracker.online, logs, rows)
