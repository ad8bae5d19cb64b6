"""Library-level replay: one or more CAN logs through the pipeline, no CLI.

:func:`replay_logs` is what ``gbe replay`` does, as a function: the same
pipeline (:func:`gbe_filters.replay.pipeline.build_pipeline` from a
:class:`~gbe_filters.replay.config.ReplayConfig`), the same frame source
(:class:`LogFrames`, also used by ``gbe replay``) and the same summary
(:func:`gbe_filters.replay.pipeline.summarize`).  Several logs of one vehicle
are fed one after the other into one pipeline, so its estimator carries on
from log to log (time gaps between logs end the segment in progress, as a gap
inside a log would).  ``gbe fleet`` runs it per vehicle on Dask workers.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, cast

from gbe_filters.drivers.frames import LineStats
from gbe_filters.errors import LogError
from gbe_filters.filters.online import EstimatorSpec

from .config import ReplayConfig
from .pipeline import build_pipeline

logger = logging.getLogger(__name__)


class LogFrames:
    """Chunks of frames (or of telemetry) from any log, with a resumable position, in bounded memory.

    candump ``-l`` logs (plain or gzip) stream through the fast
    :class:`~gbe_filters.drivers.candump.CandumpReader`; python-can formats
    through :class:`~gbe_filters.drivers.pycan_log.PycanReader` (about
    ``chunk_bytes / 40`` messages per chunk); with a CSV profile the file is a
    time-series log read by :class:`~gbe_filters.drivers.csv_log.CsvLog`,
    which yields telemetry.  Paths that are not regular files (FIFO, device,
    directory) are refused before anything is read.
    """

    def __init__(
        self, path: str, chunk_bytes: int, position: dict | None, stats, csv_profile: Any = None
    ) -> None:
        from gbe_filters.drivers.candump import CandumpReader, ReaderState
        from gbe_filters.drivers.pycan_log import PycanReader, PycanState, is_candump
        from gbe_filters.files.fileio import check_regular

        check_regular(path, "log", LogError)
        self.candump = csv_profile is None and is_candump(path)
        self.csv = csv_profile is not None
        if self.csv:
            from gbe_filters.drivers.csv_log import CsvLog

            self.reader: Any = CsvLog(path, csv_profile, chunk_bytes=chunk_bytes, state=position)
            if position is None and stats is not None:
                self.reader.stats = stats  # count into the caller's object
        elif self.candump:
            state = ReaderState.from_dict(position) if position else None
            self.reader = CandumpReader(path, chunk_bytes=chunk_bytes, state=state, stats=stats)
        else:
            pstate = PycanState.from_dict(position) if position else None  # not ``state``: another type
            self.reader = PycanReader(path, chunk_frames=max(chunk_bytes // 40, 1), state=pstate, stats=stats)

    @property
    def stats(self) -> LineStats:
        return self.reader.stats

    def __iter__(self):
        yield from self.reader

    def position(self) -> dict:
        return self.reader.state_dict() if self.csv else self.reader.state.to_dict()

    def progress(self) -> int:
        if self.csv:
            return self.reader.offset
        return self.reader.state.offset if self.candump else self.reader.state.messages


@dataclass
class ReplayResult:
    """Outcome of :func:`replay_logs`.

    Attributes
    ----------
    summary : the ``gbe replay --json`` summary over all logs (``bad_lines`` merged).
    online : the final :class:`~gbe_filters.filters.online.OnlineModel` (its ``state_dict()``
        continues the estimator exactly).
    logs : per log: ``path``, ``frames`` (decoded from it), ``bad_lines``.
    rows : per-segment CSV rows (only with ``keep_rows``).
    """

    summary: dict[str, Any]
    online: Any
    logs: list[dict[str, Any]] = field(default_factory=list)
    rows: list[dict[str, Any]] = field(default_factory=list)


def log_labels(paths: Sequence[str | os.PathLike[str]]) -> list[str]:
    """What each log is called in a replay's trips, rows and summaries: its file name, or, where other logs in
    other folders have the same one, the fewest trailing path parts that tell it apart (``day1/TripA01.csv``)."""
    full = [os.path.normpath(os.path.abspath(os.fspath(p))) for p in paths]
    parts = {f: f.split(os.sep) for f in full}
    labels = []
    for f in full:
        q = parts[f]
        others = [parts[g] for g in set(full) if g != f and parts[g][-1] == q[-1]]
        k = 1
        while others and k < len(q) and any(o[-k:] == q[-k:] for o in others):
            k += 1
        labels.append("/".join(q[-k:]))
    return labels


def replay_logs(
    paths: Sequence[str | os.PathLike[str]],
    config: ReplayConfig | None = None,
    *,
    estimator: EstimatorSpec | None = None,
    keep_rows: bool = False,
) -> ReplayResult:
    """Replay logs in the given order through one pipeline (see the module docstring).

    ``config`` defaults to :class:`~gbe_filters.replay.config.ReplayConfig()` (the bundled gbe-sim
    profile and model); ``estimator``: estimator objects or a factory instead
    of ``config.online.estimator``.  Raises
    :class:`~gbe_filters.errors.GbeError` subclasses for a missing or
    unreadable log, profile, DBC or model; bad lines inside a log are counted.
    """
    config = ReplayConfig() if config is None else config
    pipe = build_pipeline(config, estimator=estimator)
    pipe.tracker.keep_rows = keep_rows
    total = LineStats()
    logs: list[dict[str, Any]] = []
    rows: list[dict[str, Any]] = []
    names = log_labels(paths)
    for path, name in zip(map(os.fspath, paths), names):  # type: ignore[arg-type]  # mypy cannot resolve the overload over a union
        before = pipe.decoder.stats.frames if pipe.decoder is not None else 0
        frames = LogFrames(path, config.chunk_bytes, None, LineStats(), pipe.csv_profile)
        pipe.start_trip(name)
        for chunk in frames:
            out = pipe.feed(chunk)
            if keep_rows:  # the tracker built every row
                rows.extend(cast("list[dict[str, Any]]", out))
        total.merge(frames.stats)
        n = (pipe.decoder.stats.frames - before) if pipe.decoder is not None else frames.reader.rows
        logger.info(
            "replayed %s: %d %s, %d bad lines",
            path,
            n,
            "frames" if pipe.decoder else "rows",
            frames.stats.total,
        )
        logs.append(
            {
                "path": path,
                "frames" if pipe.decoder is not None else "rows": n,
                "bad_lines": frames.stats.to_dict(),
            }
        )
    return ReplayResult(pipe.summary(total), pipe.tracker.online, logs, rows)
