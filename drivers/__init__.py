"""Telemetry drivers (``gbe_filters.drivers``): CAN logs and buses, SUMO, synthetic drives.

Every driver turns its source into :class:`~gbe_filters.drivers.telemetry.Telemetry`
samples; nothing downstream knows the source.  Frame types and the candump
reader/writer (:mod:`.frames`, :mod:`.candump`, :mod:`.pycan_log`), the
decoder (:class:`DecoderConfig`), the segmenter (:class:`SegmenterConfig`)
and :func:`open_bus` are the public entry points.
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS: dict[str, str] = {
    "Telemetry": ".telemetry",
    "CanFrames": ".frames",
    "LineStats": ".frames",
    "CandumpReader": ".candump",
    "CandumpWriter": ".candump",
    "read_log": ".pycan_log",
    "DecoderConfig": ".can_decode",
    "CanDecoder": ".can_decode",
    "Segmenter": ".segmenter",
    "SegmenterConfig": ".segmenter",
    "open_bus": ".bus",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
