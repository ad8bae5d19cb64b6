"""Synthetic CAN logs for the CAN tests (see :mod:`gbe_filters.drivers.synthetic`): telemetry -> gbe_sim.dbc frames -> log."""

from __future__ import annotations

import gzip
from pathlib import Path

from gbe_filters.drivers.candump import CandumpWriter, candump_lines
from gbe_filters.drivers.synthetic import encode_frames as encode
from gbe_filters.drivers.synthetic import synthetic_telemetry
from gbe_filters.drivers.telemetry import Telemetry

__all__ = ["encode", "log_text", "synthetic_telemetry", "write_log", "write_text"]


def write_log(path: str | Path, tel: Telemetry | None = None, **kw) -> Path:
    """Write a candump log (``.gz`` compresses) of ``tel`` (default :func:`synthetic_telemetry`)."""
    tel = synthetic_telemetry(**kw) if tel is None else tel
    with CandumpWriter(path) as w:
        w.write_frames(encode(tel))
    return Path(path)


def log_text(tel: Telemetry | None = None, **kw) -> str:
    """candump text of a telemetry record."""
    tel = synthetic_telemetry(**kw) if tel is None else tel
    return candump_lines(encode(tel))


def write_text(path: str | Path, text: str | bytes) -> Path:
    """Write log text (gzip if the name ends in .gz)."""
    data = text.encode() if isinstance(text, str) else text
    path = Path(path)
    path.write_bytes(gzip.compress(data) if path.suffix == ".gz" else data)
    return path
