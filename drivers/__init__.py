"""Telemetry drivers (``gbe_filters.drivers``): CAN logs and buses, CSV logs, SUMO, synthetic drives.

Every driver turns its source into :class:`~gbe_filters.drivers.telemetry.Telemetry`
samples; nothing downstream knows the source.  Frame types and the candump
reader/writer (:mod:`.frames`, :mod:`.candump`, :mod:`.pycan_log`), the
decoder (:class:`~gbe_filters.drivers.can_decode.DecoderConfig`), the CSV
reader and its profiles (:class:`~gbe_filters.drivers.csv_log.CsvLog`,
:func:`~gbe_filters.drivers.csv_profile.load_csv_profile`,
:func:`~gbe_filters.drivers.csv_profile.profile_kind`), the segmenter
(:class:`~gbe_filters.drivers.segmenter.SegmenterConfig`) and
:func:`~gbe_filters.drivers.bus.open_bus` are the public entry points.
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
    "CsvLog": ".csv_log",
    "read_csv_log": ".csv_log",
    "CsvProfile": ".csv_profile",
    "load_csv_profile": ".csv_profile",
    "profile_kind": ".csv_profile",
    "GradeConfig": ".elevation",
    "Segmenter": ".segmenter",
    "SegmenterConfig": ".segmenter",
    "open_bus": ".bus",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
