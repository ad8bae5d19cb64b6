"""Log replay, paced playback, live streaming and the ``gbe`` command-line glue (``gbe_filters.replay``).

The library side -- usable from Python without the command line:
:class:`~gbe_filters.replay.config.ReplayConfig` and
:func:`~gbe_filters.replay.logreplay.replay_logs` (logs through the pipeline),
:class:`~gbe_filters.replay.stream.StreamConfig` and
:func:`~gbe_filters.replay.stream.stream` (a live python-can bus),
:func:`~gbe_filters.replay.pipeline.build_pipeline` /
:func:`~gbe_filters.replay.pipeline.summarize` (the one pipeline and summary),
:func:`~gbe_filters.replay.closedloop.drive_routes` (closed loop in SUMO).  ``cli`` and ``cmd_*`` turn
command-line options into these.
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS: dict[str, str] = {
    "ReplayConfig": ".config",
    "ReplayResult": ".logreplay",
    "replay_logs": ".logreplay",
    "StreamConfig": ".stream",
    "StreamResult": ".stream",
    "stream": ".stream",
    "CanPipeline": ".pipeline",
    "build_pipeline": ".pipeline",
    "summarize": ".pipeline",
    "OnlineTracker": ".tracker",
    "drive_routes": ".closedloop",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
