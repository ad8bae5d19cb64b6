"""Playback of a log onto a python-can bus (``gbe play``, the stream self-test): messages, paced sending.

Any python-can interface works (``socketcan`` on ``vcan0``/``can0`` on Linux,
``virtual`` in-process, vendor interfaces ...); buses are opened with
:func:`gbe_filters.drivers.bus.open_bus`.

Linux set-up for a virtual SocketCAN bus (root)::

    modprobe vcan
    ip link add dev vcan0 type vcan
    ip link set up vcan0

and can-utils interoperate directly: ``candump -l vcan0`` records what
``gbe play LOG --interface socketcan --channel vcan0`` sends, and
``canplayer -I LOG`` feeds ``gbe stream --interface socketcan --channel vcan0``.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

logger = logging.getLogger(__name__)


def iter_messages(path: str | os.PathLike, stats=None) -> Iterator:
    """``can.Message`` objects of a log, lazily (in chunks of frames, bounded memory), any format.

    ``stats``: a :class:`~gbe_filters.drivers.frames.LineStats` that counts the lines skipped (else a private one).
    """
    import can

    from .logreplay import LogFrames

    def from_frames(fr):
        for i in range(len(fr)):
            n = int(fr.dlc[i])
            yield can.Message(
                timestamp=float(fr.t[i]),
                arbitration_id=int(fr.can_id[i]),
                is_extended_id=bool(fr.extended[i]),
                is_fd=bool(fr.fd[i]),
                data=bytes(fr.data[i, :n]),
                dlc=n,
            )

    from gbe_filters.drivers.frames import LineStats

    for chunk in LogFrames(os.fspath(path), 1 << 20, None, LineStats() if stats is None else stats):
        yield from from_frames(chunk)


SEQUENCE_ID = 0x1FFFF1D5
"""Extended id of the sequence frames ``gbe play --sequence N`` adds (8 bytes: frames sent before it, little-endian)."""


def sequence_message(sent: int, timestamp: float):
    """The sequence frame that says ``sent`` log frames were sent before it."""
    import can

    return can.Message(
        timestamp=timestamp,
        arbitration_id=SEQUENCE_ID,
        is_extended_id=True,
        data=int(sent).to_bytes(8, "little"),
    )


@dataclass
class SendCounts:
    """What a player did: ``attempted == sent + dropped``."""

    attempted: int = 0
    sent: int = 0
    dropped: int = 0  # the bus refused the frame (queue full, error): counted, not retried
    elapsed_s: float = 0.0


def play(
    bus,
    messages,
    speed: float = 1.0,
    stop: threading.Event | None = None,
    send_timeout: float | None = None,
    counts: SendCounts | None = None,
    sequence_every: int = 0,
) -> SendCounts:
    """Send messages onto ``bus``, paced by their timestamps like can-utils' canplayer.

    ``speed`` > 0 plays that many times faster than recorded (python-can's
    :class:`can.MessageSync` does the pacing); ``speed == 0`` sends as fast as
    possible.  A frame the bus refuses is counted in ``dropped``.
    ``sequence_every`` > 0 adds a sequence frame (:data:`SEQUENCE_ID`) after
    every that many frames and three at the end, so a receiver counts exactly
    how many frames the bus lost (``gbe stream`` does); they are not counted in
    ``attempted``/``sent``.
    """
    import can

    counts = counts or SendCounts()
    t0 = time.perf_counter()
    recorded: deque[float] = deque()  # the log's own timestamps, in order, of the messages being paced
    if speed > 0:

        def scaled():
            # paced on a clock that never steps back: a log whose clock resets (a second recording appended)
            # continues from where it was, keeping its spacing, instead of sending the rest as one burst
            shift, last = 0.0, -math.inf
            for m in messages:
                recorded.append(m.timestamp)
                t = m.timestamp / speed + shift
                if t < last:
                    shift += last - t
                    t = last
                m.timestamp = last = t
                yield m

        source = can.MessageSync(scaled(), timestamps=True, skip=60.0 / speed)
    else:
        source = messages
    for msg in source:
        if stop is not None and stop.is_set():
            break
        counts.attempted += 1
        try:
            if speed > 0:
                msg.timestamp = recorded.popleft()  # back to log time (kept by preserve_timestamps buses)
            bus.send(msg, timeout=send_timeout)
            counts.sent += 1
        except can.CanError:
            counts.dropped += 1
        if sequence_every and counts.attempted % sequence_every == 0:
            _send_sequence(bus, counts, msg.timestamp, send_timeout)
    if sequence_every:
        last_t = msg.timestamp if counts.attempted else 0.0
        for _ in range(3):  # the last one may be lost too: send it thrice, a little apart
            _send_sequence(bus, counts, last_t, send_timeout)
            time.sleep(0.01)
    counts.elapsed_s = time.perf_counter() - t0
    logger.info(
        "played %d frames (%d refused by the bus) in %.2f s", counts.sent, counts.dropped, counts.elapsed_s
    )
    return counts


def _send_sequence(bus, counts: SendCounts, timestamp: float, send_timeout: float | None) -> None:
    import can

    try:
        bus.send(sequence_message(counts.sent, timestamp), timeout=send_timeout)
    except can.CanError:
        pass  # a lost sequence frame only delays the count to the next one
