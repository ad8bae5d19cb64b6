"""SUMO telemetry -> CAN frames -> (candump log, python-can bus) -> decoded telemetry.

:class:`CanLoop` is the CAN side of ``gbe sumo --can-log/--can-interface/--via-can``
and of the demo's producer: the telemetry of each simulation chunk is encoded
with the project's DBC (:class:`~gbe_filters.drivers.can_encode.TelemetryEncoder`),
written to a log and/or sent onto a bus, and -- with ``decode`` -- decoded
again with the ``gbe-sim`` profile, so the estimator sees what a car's CAN
bus would carry.
"""

from __future__ import annotations

import time
from typing import Any

from gbe_filters.drivers.can_decode import DecoderConfig
from gbe_filters.drivers.can_encode import TelemetryEncoder, send_frames
from gbe_filters.drivers.telemetry import Telemetry


class CanLoop:
    """Encode telemetry chunks as CAN frames, write/send them, optionally decode them again.

    Parameters
    ----------
    writer : a :class:`~gbe_filters.drivers.candump.CandumpWriter` or None.
    decode : return the decoded frames (gbe-sim profile) instead of the telemetry.
    bus : a python-can bus to send the frames onto, or None.
    realtime : pace bus frames at this many times real time (0: as fast as possible).
    """

    def __init__(
        self, writer: Any = None, decode: bool = False, bus: Any = None, realtime: float = 0.0
    ) -> None:
        self.encoder = TelemetryEncoder()
        self.writer = writer
        self.bus = bus
        self.realtime = realtime
        self.t0_wall = time.monotonic()
        self.frames = 0
        self.decoder = DecoderConfig(profile="gbe-sim").build() if decode else None

    def feed(self, tel: Telemetry, trace: Any) -> Telemetry:
        """One chunk of telemetry and the simulator's trace of it -> what the estimator gets."""
        n = len(tel)
        frames = self.encoder.encode(tel, trace.accel_ms2[-n:], trace.heading_deg[-n:], trace.odometer_m[-n:])
        self.frames += len(frames)
        if self.writer is not None:
            self.writer.write_frames(frames)
        if self.bus is not None:
            send_frames(frames, self.bus, self.realtime, self.t0_wall)
        return tel if self.decoder is None else self.decoder.decode(frames)
