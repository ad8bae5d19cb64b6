"""Live estimation from a python-can bus, as a library function: :func:`stream`.

Frames are received in batches (``batch_frames`` or ``batch_seconds``,
whichever comes first), decoded with the profile, cut into segments and fed to
the estimator -- the pipeline of :func:`~gbe_filters.replay.pipeline.build_pipeline`,
so a stream and a replay of the same frames give the same segments.  A bus
that errors is reopened with exponential back-off (``retries`` times, logged);
if it stays down :func:`stream` returns with ``failure`` set (the state is
intact: checkpoint it).  ``gbe stream`` is this function plus options,
checkpoints and printing.

Time base (``time_source``): ``"frame"`` (default) integrates over the
timestamps the frames carry -- for ``udp_multicast`` the sender's timestamp
packed in each datagram (``gbe play`` sends the log's times, so any playback
speed gives the log's distance and energy), for ``virtual`` the sender's, for
``socketcan`` the kernel's receive time on the bus.  ``"arrival"`` uses the
time each frame is taken off the bus, and is the stated fallback when an
interface delivers frames without a timestamp (``summary["time_source"]``
says which was used).

Loss: buses without delivery guarantees (UDP multicast, an overflowing
receive queue) lose frames silently.  When the sender adds sequence frames
(``gbe play``, id :data:`~gbe_filters.replay.playback.SEQUENCE_ID`: frames sent
so far) the loss is exact: sent - received at the latest sequence frame
(``loss_method = "sequence"``).  Otherwise, with frame time,
:class:`LossCounter` counts losses per frame id against that id's own period
(a gap of k periods is k - 1 lost frames; gaps longer than ``gap_s`` are
pauses, so a burst loss longer than that is missed: ``loss_method =
"periods"``).  ``summary["frames_lost"]`` and ``summary["loss_fraction"]``.
A malformed datagram is counted (``datagrams_malformed``) and costs only
itself: the bus is not reopened for it.

Example::

    from gbe_filters.replay import StreamConfig, stream

    res = stream(StreamConfig(interface="socketcan", channel="vcan0", idle_timeout_s=5.0))
    print(res.summary["segments"], res.online.current_model())
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from gbe_filters.drivers.bus import open_bus, why
from gbe_filters.drivers.frames import LineStats
from gbe_filters.drivers.pycan_log import frames_from_messages
from gbe_filters.errors import BusError, InputError
from gbe_filters.filters.online import EstimatorSpec, OnlineModel

from .config import ReplayConfig
from .pipeline import CanPipeline, build_pipeline
from .playback import SEQUENCE_ID

logger = logging.getLogger(__name__)

RECV_TIMEOUT_S = 0.05
"""How long one ``recv`` waits before the loop checks its stop conditions."""

TIME_SOURCES = ("frame", "arrival")
UDP_RCVBUF = 32 << 20
"""Receive buffer asked for a UDP multicast socket (the kernel caps it at net.core.rmem_max)."""
PERIOD_SAMPLES = 32
"""Intervals per frame id from which its period is estimated."""
REGULAR_FRACTION = 0.75
"""An id counts losses only if at least this share of its first intervals lie within a quarter period of a
whole number of periods (one period, or several with frames lost between): a periodic broadcast.  Event
frames, whose intervals are anything, have no period."""
MAX_PERIODS_LOST = 10
"""For an id whose first intervals already pause (one longer than this many periods: a diagnostic tool's
request/response id, ISO-TP bursts 1 ms apart, then seconds of nothing), a longer interval is a pause, not
lost frames.  Counting those pauses reported half of a loss-free replay of the shared Leaf ZE1 logs lost.
For the other ids every interval up to ``gap_s`` counts, so a burst of loss is counted whole."""


@dataclass(frozen=True, kw_only=True)
class StreamConfig:
    """A live stream: the pipeline's configuration, the bus and when to stop.

    Attributes
    ----------
    replay : the pipeline (decoder, segmenter, online model, model file).
    interface, channel : python-can bus to listen on.
    time_source : ``"frame"`` (the frames' timestamps) or ``"arrival"`` (receive time); see the module docstring.
    gap_s : per-id intervals longer than this are pauses of the source, not lost frames.
    retries : reopen attempts of a failing bus (exponential back-off, at most 5 s apart).
    idle_timeout_s : stop after this long without frames (None: until stopped).
    max_frames : stop after this many frames (None: no limit).
    batch_frames, batch_seconds : a batch is fed when it has this many frames or is this old.
    """

    replay: ReplayConfig = field(default_factory=ReplayConfig)
    interface: str = "virtual"
    channel: str = "vcan0"
    retries: int = 5
    idle_timeout_s: float | None = None
    max_frames: int | None = None
    batch_frames: int = 4096
    batch_seconds: float = 0.2
    time_source: str = "frame"
    gap_s: float = 5.0

    def __post_init__(self) -> None:
        if self.time_source not in TIME_SOURCES:
            raise InputError(
                f"time_source must be one of {', '.join(TIME_SOURCES)}, got {self.time_source!r}"
            )
        if not (math.isfinite(float(self.gap_s)) and float(self.gap_s) > 0):
            raise InputError(f"gap_s must be a finite number of seconds > 0, got {self.gap_s!r}")
        if not isinstance(self.replay, ReplayConfig):
            raise InputError(f"StreamConfig.replay must be a ReplayConfig, got {type(self.replay).__name__}")
        if not (isinstance(self.retries, int) and self.retries >= 0):
            raise InputError(f"retries must be an integer >= 0, got {self.retries!r}")
        for name in ("idle_timeout_s", "batch_seconds"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(float(v)) and float(v) > 0):
                raise InputError(f"{name} must be a finite number of seconds > 0, got {v!r}")
        for name in ("max_frames", "batch_frames"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, int) and v >= 1):
                raise InputError(f"{name} must be an integer >= 1, got {v!r}")


@dataclass
class StreamResult:
    """Outcome of :func:`stream`.

    Attributes
    ----------
    summary : the pipeline summary (:func:`~gbe_filters.replay.pipeline.summarize`) plus ``frames_received``.
    online : the final online model (``online.state_dict()`` continues it exactly).
    pipeline : the pipeline (checkpoint it with ``pipeline.state_dict()``).
    frames_received : frames taken off the bus.
    failure : None, or why the bus was given up (after ``retries`` reopen attempts).
    """

    summary: dict[str, Any]
    online: OnlineModel
    pipeline: CanPipeline
    frames_received: int
    failure: str | None = None


class LossCounter:
    """Frames lost on the way, counted per frame id against that id's own period.

    Each id's period is estimated from its first :data:`PERIOD_SAMPLES`
    intervals (the median of those within 1.5x their 10th percentile, so losses
    among them do not bias it); after that an interval of ``k`` periods (rounded)
    means ``k - 1`` frames of that id were lost.  Intervals up to then are
    kept and judged once the period is known.  Only periodic ids count (at
    least :data:`REGULAR_FRACTION` of those first intervals within a quarter
    period of a whole number of periods); an interval longer than ``gap_s`` is
    a pause (not losses), and so is one of more than :data:`MAX_PERIODS_LOST`
    periods of an id that paused so among its first intervals; non-increasing
    times are ignored.
    Meaningful only on the frames' own timestamps.
    """

    def __init__(self, gap_s: float = 5.0) -> None:
        import numpy as np

        self.gap_s = float(gap_s)
        self.lost = 0
        self.last: dict[int, float] = {}
        self.period: dict[int, float] = {}  # periodic ids (their losses are counted)
        self.pausing: set[int] = set()  # periodic ids that pause (a longer interval is no loss)
        self.aperiodic: set[int] = set()
        self.early: dict[int, list[float]] = {}
        self._np = np

    def _count(self, dt, period: float, pausing: bool) -> int:
        np = self._np
        dt = dt[(dt > 0) & (dt <= self.gap_s)]
        k = np.rint(dt / period)
        if pausing:
            k = k[k <= MAX_PERIODS_LOST]  # longer: the id paused, as it does
        return int(np.sum(np.maximum(k - 1, 0)))

    def add(self, t, key) -> None:
        """Frames of one batch: times ``t`` and one integer ``key`` per frame (id and format)."""
        np = self._np
        if len(t) == 0:
            return
        order = np.argsort(key, kind="stable")
        keys, starts = np.unique(key[order], return_index=True)
        for k, lo, hi in zip(keys.tolist(), starts, list(starts[1:]) + [len(order)]):
            tk = t[order[lo:hi]]
            prev = self.last.get(k)
            dt = np.diff(tk) if prev is None else np.diff(np.concatenate([[prev], tk]))
            self.last[k] = float(tk[-1])
            if k in self.period:
                self.lost += self._count(dt, self.period[k], k in self.pausing)
                continue
            if k in self.aperiodic:
                continue
            early = self.early.setdefault(k, [])
            early.extend(float(x) for x in dt if 0 < x <= self.gap_s)
            if len(early) >= PERIOD_SAMPLES:
                e = np.array(early)
                # the median of the intervals up to 1.5x a short one: a whole period even with most frames lost;
                # the 10th percentile, not the shortest, so that one odd interval (a clock step) does not set it
                period = float(np.median(e[e <= 1.5 * np.percentile(e, 10)]))
                del self.early[k]
                n = e / period
                if np.mean(np.abs(n - np.rint(n)) <= 0.25) < REGULAR_FRACTION:
                    self.aperiodic.add(k)
                    continue
                self.period[k] = period
                if np.any(n > MAX_PERIODS_LOST):
                    self.pausing.add(k)
                self.lost += self._count(e, period, k in self.pausing)


class _Batcher:
    """Received messages -> frame chunks -> pipeline; counts everything."""

    def __init__(self, pipe: CanPipeline, cfg: StreamConfig, on_rows: Callable[[list], None] | None) -> None:
        self.pipe, self.cfg, self.on_rows = pipe, cfg, on_rows
        self.stats = LineStats()
        self.prev_t = -math.inf
        self.batch: list = []
        self.received = 0
        self.last_flush = time.monotonic()
        self.loss = LossCounter(cfg.gap_s) if cfg.time_source == "frame" else None
        self.seq_lost: int | None = None  # from the sender's sequence frames

    def add(self, msg: Any) -> None:
        if msg.arbitration_id == SEQUENCE_ID and msg.is_extended_id and len(msg.data) == 8:
            self.seq_lost = max(int.from_bytes(bytes(msg.data), "little") - self.received, 0)
            return
        self.batch.append(msg)
        self.received += 1
        if (
            len(self.batch) >= self.cfg.batch_frames
            or time.monotonic() - self.last_flush > self.cfg.batch_seconds
        ):
            self.flush()

    def flush(self) -> None:
        self.last_flush = time.monotonic()
        if not self.batch:
            return
        first = self.received - len(self.batch)
        frames, _, self.prev_t = frames_from_messages(self.batch, first, self.stats, self.prev_t)
        self.batch = []
        if self.loss is not None:
            import numpy as np

            self.loss.add(frames.t, frames.can_id.astype(np.int64) | (frames.extended.astype(np.int64) << 32))
        rows = self.pipe.feed(frames)
        if rows and self.on_rows is not None:
            self.on_rows(rows)


class _Malformed(Exception):
    """A datagram that is not a CAN message (counted, the bus stays open)."""


class _Receiver:
    """``recv(timeout)`` with the configured time base; UDP multicast datagrams unpacked here.

    python-can's ``udp_multicast`` bus replaces each message's timestamp by
    the receive time and raises on a malformed datagram; reading its socket
    directly keeps the sender's timestamp and lets one bad datagram cost only
    itself.  Other interfaces go through ``bus.recv``.
    """

    def __init__(self, bus: Any, interface: str, time_source: str) -> None:
        self.bus, self.time_source = bus, time_source
        self.fallback = False  # arrival time used because frames came without a timestamp
        self.zeros = 0
        self.malformed = 0
        self.interface = interface
        self.attach(bus)

    def attach(self, bus: Any) -> None:
        """Read from ``bus`` (after a reopen)."""
        self.bus = bus
        self.udp = getattr(bus, "_multicast", None) if self.interface == "udp_multicast" else None
        sock = getattr(self.udp, "_socket", None)
        if sock is not None:  # a deeper receive queue: fewer datagrams lost while a batch is processed
            import socket

            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF)
            except OSError:
                logger.debug("could not enlarge the UDP receive buffer", exc_info=True)

    def recv(self, timeout: float) -> Any:
        if self.udp is None:
            msg = self.bus.recv(timeout=timeout)
        else:
            got = self.udp.recv(timeout)
            if got is None:
                return None
            data, _, arrival = got
            try:
                from can.interfaces.udp_multicast.utils import unpack_message

                msg = unpack_message(data, check=True)
            except Exception:  # noqa: BLE001 - any undecodable datagram
                self.malformed += 1
                raise _Malformed from None
            if self.time_source == "arrival":
                msg.timestamp = arrival
            return msg
        if msg is None:
            return None
        if not self.fallback and self.time_source == "frame":
            self.zeros = self.zeros + 1 if not msg.timestamp else 0
            self.fallback = (
                self.zeros >= 3
            )  # several frames in a row without a time: the interface gives none
        if self.time_source == "arrival" or self.fallback:
            msg.timestamp = time.time()
        return msg

    def describe(self) -> str:
        if self.time_source == "arrival":
            return "arrival"
        return "arrival (fallback: the interface gave no timestamps)" if self.fallback else "frame"


def stream(
    config: StreamConfig | None = None,
    *,
    estimator: EstimatorSpec | None = None,
    pipeline: CanPipeline | None = None,
    bus: Any = None,
    stop: threading.Event | None = None,
    until: Callable[[], bool] | None = None,
    on_rows: Callable[[list], None] | None = None,
) -> StreamResult:
    """Estimate from a live bus until a stop condition; see the module docstring.

    Parameters
    ----------
    config : StreamConfig (default: ``StreamConfig()``).
    estimator : estimator objects or a factory instead of ``config.replay.online.estimator``.
    pipeline : a ready pipeline (e.g. restored from a checkpoint) instead of a fresh one.
    bus : an open python-can bus to read (default: opened from ``config``; reopened on errors either way).
    stop : set it (from another thread) to stop.
    until : called when no frame is waiting; True stops (e.g. "the producer has finished").
    on_rows : called with the CSV rows of the segments each batch completed.
    """
    import can

    cfg = StreamConfig() if config is None else config
    pipe = pipeline if pipeline is not None else build_pipeline(cfg.replay, estimator=estimator)
    batcher = _Batcher(pipe, cfg, on_rows)
    own_bus = bus is None
    if bus is None:
        bus = open_bus(cfg.interface, cfg.channel)
    failures, failure = 0, None
    idle_since = time.monotonic()
    rx = _Receiver(bus, cfg.interface, cfg.time_source)
    try:
        while stop is None or not stop.is_set():
            try:
                msg = rx.recv(RECV_TIMEOUT_S)
                failures = 0
            except _Malformed:
                continue
            except (can.CanError, OSError) as exc:
                failures += 1
                if failures > cfg.retries:
                    failure = f"CAN bus {cfg.interface}:{cfg.channel} failed {failures} times ({why(exc)})"
                    logger.warning("%s: giving up", failure)
                    break
                logger.warning(
                    "CAN bus %s:%s error (%s); reopening, attempt %d of %d",
                    cfg.interface,
                    cfg.channel,
                    why(exc),
                    failures,
                    cfg.retries,
                )
                time.sleep(min(0.05 * 2**failures, 5.0))
                bus = _reopen(bus, cfg)
                rx.attach(bus)
                own_bus = True
                continue
            now = time.monotonic()
            if msg is not None:
                batcher.add(msg)
                idle_since = now
                if cfg.max_frames and batcher.received >= cfg.max_frames:
                    break
                continue
            batcher.flush()
            if until is not None and until():
                break
            if cfg.idle_timeout_s and now - idle_since > cfg.idle_timeout_s:
                break
    finally:
        batcher.flush()
        if own_bus:
            _shutdown(bus)
    summary = pipe.summary(batcher.stats)
    summary["frames_received"] = batcher.received
    summary["time_source"] = rx.describe()
    summary["datagrams_malformed"] = rx.malformed
    lost = None if batcher.loss is None or rx.fallback else batcher.loss.lost
    summary["loss_method"] = None if lost is None else "periods"
    if batcher.seq_lost is not None:
        lost, summary["loss_method"] = batcher.seq_lost, "sequence"
    summary["frames_lost"] = lost
    summary["loss_fraction"] = None if lost is None else lost / max(lost + batcher.received, 1)
    return StreamResult(summary, pipe.tracker.online, pipe, batcher.received, failure)


def _shutdown(bus: Any) -> None:
    try:
        bus.shutdown()
    except Exception:  # noqa: BLE001 - a dead bus may fail to shut down too
        logger.debug("bus shutdown failed", exc_info=True)


def _reopen(bus: Any, cfg: StreamConfig) -> Any:
    _shutdown(bus)
    try:
        return open_bus(cfg.interface, cfg.channel)
    except BusError as exc:
        logger.warning("%s", exc)
        return bus  # the next recv fails again and counts as the next attempt
