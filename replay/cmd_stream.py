"""``gbe stream``: estimate online from a live CAN bus (any python-can interface).

Frames are received in batches, decoded with the profile, cut into segments
and fed to the estimator; each completed segment prints one line (``--json``:
one summary object at the end instead).  ``--checkpoint FILE`` saves the
estimator state atomically every N segments and at exit (``--resume`` starts
from it).  Ctrl-C stops cleanly with the state saved.  A bus that errors or
disappears is reopened with exponential back-off (``--retries``); if it stays
down the state is saved and the command exits non-zero with a one-line reason.

``--self-test`` runs a producer thread playing a log (default: the bundled
sample log) onto python-can's in-process ``virtual`` bus and this consumer on
the same channel, then checks the counts: frames attempted = received +
refused by the bus (counted drops).  The producer keeps the log timestamps
(``preserve_timestamps``), so the estimates are those of a replay.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time

from .can_setup import add_pipeline_args, positive_float, positive_int

BATCH_FRAMES = 4096
BATCH_SECONDS = 0.2


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("stream", help="estimate online from a live CAN bus", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--interface", default="virtual", help="python-can interface (socketcan, virtual, ...; default virtual)")
    p.add_argument("--channel", default=None, help="bus channel (vcan0, can0, ...; self-test: a private virtual channel)")
    add_pipeline_args(p)
    p.add_argument("--self-test", action="store_true", help="play a log onto a virtual bus in a producer thread and consume it")
    p.add_argument("--log", default=None, help="self-test: log to play (default: the bundled sample log)")
    p.add_argument("--speed", type=float, default=0.0, help="self-test: playback speed (0 = as fast as possible, default)")
    p.add_argument("--rx-queue", type=int, default=0, help="self-test: consumer queue size (0 = unbounded)")
    p.add_argument("--idle-timeout", type=positive_float, default=None, metavar="S",
                   help="stop after S seconds without frames (default: run until Ctrl-C)")  # fmt: skip
    p.add_argument("--max-frames", type=positive_int, default=None, help="stop after this many frames")
    p.add_argument("--retries", type=int, default=5, help="bus reopen attempts with exponential back-off (default 5)")
    p.set_defaults(func=run)


class _Consumer:
    """Batches received messages into the CAN pipeline; counts everything."""

    def __init__(self, pipe, args) -> None:
        from gbe_filters.drivers.frames import LineStats

        self.pipe = pipe
        self.args = args
        self.stats = LineStats()
        self.prev_t = -math.inf
        self.batch: list = []
        self.received = 0
        self.since_ck = 0
        self.rows = 0
        self.last_flush = time.monotonic()

    def add(self, msg) -> None:
        self.batch.append(msg)
        self.received += 1
        if len(self.batch) >= BATCH_FRAMES or time.monotonic() - self.last_flush > BATCH_SECONDS:
            self.flush()

    def flush(self) -> None:
        from gbe_filters.drivers.pycan_log import frames_from_messages

        self.last_flush = time.monotonic()
        if not self.batch:
            return
        frames, _, self.prev_t = frames_from_messages(self.batch, self.received - len(self.batch), self.stats, self.prev_t)
        self.batch = []
        rows = self.pipe.feed(frames)
        self.rows += len(rows)
        if not (self.args.json or self.args.quiet):
            for r in rows:
                err = abs(r["innovation_j"] / r["measured_j"]) if r["measured_j"] else math.nan
                print(f"segment {r['segment']}: t={r['t_start']:.1f} {r['distance_m']:.0f} m {r['speed_ms']:.1f} m/s "
                      f"E={r['measured_j'] / 1e3:.1f} kJ predicted={r['predicted_j'] / 1e3:.1f} kJ "
                      f"(|err| {100 * err:.1f}%) {r['status']}", flush=True)  # fmt: skip
        self.since_ck += len(rows)
        if self.args.checkpoint and self.since_ck >= self.args.checkpoint_every:
            self.save()

    def save(self) -> None:
        from .can_setup import settings_of
        from .checkpoint import save_checkpoint

        if not self.args.checkpoint:
            return
        self.since_ck = 0
        save_checkpoint(self.args.checkpoint, {"kind": "stream", "settings": settings_of(self.args),
                                               "state": self.pipe.state_dict(), "line_stats": self.stats.to_dict(),
                                               "finished": False})  # fmt: skip


def _self_test_source(args):
    from importlib import resources

    from gbe_filters.errors import LogError

    path = args.log
    if path is None:
        path = str(resources.files("gbe_filters.data").joinpath("sample_drive.log.gz"))
        if not os.path.exists(path):
            raise LogError("no bundled sample log (gbe_filters/data/sample_drive.log.gz); pass --log LOG")
    if not os.path.isfile(path):
        raise LogError(f"{path}: no such file")
    return path


def run(args: argparse.Namespace) -> int:
    import can

    from gbe_filters.errors import BusError, CheckpointError

    from .bus import SendCounts, iter_messages, open_bus, play
    from .can_setup import build_pipeline, settings_of
    from .checkpoint import load_checkpoint

    if args.channel is None and not args.self_test:
        from gbe_filters.errors import CommandError

        raise CommandError("--channel is required (or use --self-test)")
    pipe = build_pipeline(args)
    if args.resume:
        ck = load_checkpoint(args.checkpoint)
        if ck.get("settings") != settings_of(args):
            raise CheckpointError(f"checkpoint {args.checkpoint} was made with other options")
        pipe.tracker.load_state_dict(ck["state"]["tracker"])  # a live bus: only the estimator carries over
    consumer = _Consumer(pipe, args)
    producer = None
    counts = SendCounts()
    stop = threading.Event()
    producer_error: list[BaseException] = []
    if args.self_test:
        log = _self_test_source(args)
        interface, channel = "virtual", args.channel or f"gbe-self-test-{os.getpid()}"
        bus = open_bus(interface, channel, rx_queue_size=max(args.rx_queue, 0))
        tx = open_bus(interface, channel, preserve_timestamps=True)

        def produce() -> None:
            try:
                play(tx, iter_messages(log), speed=max(args.speed, 0.0), stop=stop, send_timeout=0.0, counts=counts)
            except BaseException as exc:  # reported by the main thread in one line
                producer_error.append(exc)
            finally:
                tx.shutdown()

        producer = threading.Thread(target=produce, name="gbe-self-test-producer", daemon=True)
    else:
        interface, channel = args.interface, args.channel
        bus = open_bus(interface, channel)
    failures = 0
    reason = None
    idle_since = time.monotonic()
    try:  # from here on Ctrl-C saves the state (announce only inside: a signal right after it is handled)
        if not args.quiet:
            print(f"gbe stream: listening on {interface}:{channel}", file=sys.stderr, flush=True)
        if producer is not None:
            producer.start()
        while True:
            try:
                msg = bus.recv(timeout=0.05)
                failures = 0
            except (can.CanError, OSError) as exc:
                failures += 1
                if failures > args.retries:
                    reason = f"CAN bus {interface}:{channel} failed {failures} times ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
                    break
                time.sleep(min(0.05 * 2**failures, 5.0))
                try:
                    bus.shutdown()
                except Exception:  # a dead bus may fail to shut down too
                    pass
                try:
                    bus = open_bus(interface, channel)
                except BusError:
                    pass
                continue
            now = time.monotonic()
            if msg is not None:
                consumer.add(msg)
                idle_since = now
                if args.max_frames and consumer.received >= args.max_frames:
                    break
                continue
            consumer.flush()
            if producer is not None and not producer.is_alive():
                break  # the producer is done and the queue is empty
            if args.idle_timeout and now - idle_since > args.idle_timeout:
                break
    except KeyboardInterrupt:
        if not args.quiet:
            print("gbe stream: interrupted, saving state", file=sys.stderr)
    finally:
        stop.set()
        if producer is not None and producer.ident is not None:  # started
            producer.join(timeout=10)
        consumer.flush()
        consumer.save()
        try:
            bus.shutdown()
        except Exception:  # noqa: S110 - the bus may already be gone
            pass
    if producer_error:
        from gbe_filters.errors import GbeError

        exc = producer_error[0]
        if isinstance(exc, GbeError):
            raise exc
        raise BusError(f"self-test producer failed ({type(exc).__name__}: {exc})")
    summary = pipe.summary(consumer.stats)
    summary["frames_received"] = consumer.received
    if args.self_test:
        lost = counts.attempted - counts.dropped - consumer.received
        summary["self_test"] = {"frames_attempted": counts.attempted, "frames_sent": counts.sent,
                                "frames_dropped_counted": counts.dropped, "frames_received": consumer.received,
                                "frames_lost": lost}  # fmt: skip
    if args.json:
        print(json.dumps(summary))
    if reason is not None:
        where = f"; state saved to {args.checkpoint}" if args.checkpoint else ""
        raise BusError(reason + where)
    if args.self_test and summary["self_test"]["frames_lost"] != 0:
        print(f"gbe stream: self-test lost {summary['self_test']['frames_lost']} frames", file=sys.stderr)
        return 1
    return 0
