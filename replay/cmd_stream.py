"""``gbe stream``: estimate online from a live CAN bus (any python-can interface).

Frames are received in batches, decoded with the profile, cut into segments
and fed to the estimator; each completed segment prints one line (``--json``:
one summary object at the end instead).  ``--checkpoint FILE`` saves the
estimator state atomically every N segments and at exit (``--resume`` starts
from it).  Ctrl-C (SIGINT) or SIGTERM stops after the batch in progress, saves
the state and exits 130 / 143.  A bus that errors or disappears is reopened
with exponential back-off (``--retries``); if it stays down the state is saved
and the command exits non-zero with a one-line reason.

Time base: ``--time-source frame`` (default) integrates over the timestamps
the frames carry (``udp_multicast``: the sender's, so ``gbe play --speed X``
at any X gives the log's distance and energy; ``socketcan``: the kernel's
time on the bus); ``--time-source arrival`` over receive times (also the
fallback, stated in the summary, when an interface gives no timestamps).
Frames lost on the way (UDP, overflowing queues) are counted per periodic
frame id against its own period (``frames_lost``, ``loss_fraction`` in the
summary; one line on stderr above ``--loss-warn``); a malformed datagram is
counted and skipped (``datagrams_malformed``).

``--self-test`` runs a producer thread playing a log (default: the bundled
sample log) onto python-can's in-process ``virtual`` bus and this consumer on
the same channel, then checks the counts: frames attempted = received +
refused by the bus (counted drops); these exact counts are the summary's loss.  The producer keeps the log timestamps
(``preserve_timestamps``), so the estimates are those of a replay.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import threading
from typing import Any

from .argtypes import fraction, nonneg_int, playback_speed, positive_float, positive_int
from .jsonout import dumps
from .pipeline_args import add_pipeline_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "stream",
        help="estimate online from a live CAN bus",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--interface",
        default="virtual",
        help="python-can interface (socketcan, virtual, ...; default virtual)",
    )
    p.add_argument(
        "--channel", default=None, help="bus channel (vcan0, can0, ...; self-test: a private virtual channel)"
    )
    add_pipeline_args(p, live=True)
    p.add_argument(
        "--self-test",
        action="store_true",
        help="play a log onto a virtual bus in a producer thread and consume it",
    )
    p.add_argument("--log", default=None, help="self-test: log to play (default: the bundled sample log)")
    p.add_argument(
        "--speed",
        type=playback_speed,
        default=0.0,
        help="self-test: playback speed (0 = as fast as possible, default)",
    )
    p.add_argument(
        "--rx-queue", type=nonneg_int, default=0, help="self-test: consumer queue size (0 = unbounded)"
    )
    p.add_argument(
        "--time-source",
        choices=("frame", "arrival"),
        default="frame",
        help="integrate over the frames' timestamps (default) or their arrival times",
    )
    p.add_argument(
        "--loss-warn",
        type=fraction,
        default=0.01,
        metavar="F",
        help="one line on stderr when more than this fraction of frames was lost (default 0.01)",
    )
    p.add_argument(
        "--idle-timeout",
        type=positive_float,
        default=None,
        metavar="S",
        help="stop after S seconds without frames (default: run until Ctrl-C)",
    )
    p.add_argument("--max-frames", type=positive_int, default=None, help="stop after this many frames")
    p.add_argument(
        "--retries",
        type=nonneg_int,
        default=5,
        help="bus reopen attempts with exponential back-off (default 5)",
    )
    p.set_defaults(func=run)


def _self_test_source(args: argparse.Namespace) -> str:
    from importlib import resources

    from gbe_filters.errors import LogError

    path = args.log
    if path is None:
        path = str(resources.files("gbe_filters.data").joinpath("sample_drive.log.gz"))
        if not os.path.exists(path):
            raise LogError("no bundled sample log (gbe_filters/data/sample_drive.log.gz); pass --log LOG")
    from gbe_filters.files.fileio import check_regular

    check_regular(path, "log", LogError)
    return path


class _Producer:
    """Self-test: plays a log onto the virtual bus in a thread."""

    def __init__(self, args: argparse.Namespace, channel: str) -> None:
        from gbe_filters.drivers.bus import open_bus

        from .playback import SendCounts

        self.log = _self_test_source(args)
        self.speed = args.speed
        self.tx = open_bus("virtual", channel, preserve_timestamps=True)
        self.counts = SendCounts()
        self.stop = threading.Event()
        self.error: list[BaseException] = []
        self.thread = threading.Thread(target=self._produce, name="gbe-self-test-producer", daemon=True)

    def _produce(self) -> None:
        from .playback import iter_messages, play

        try:
            play(
                self.tx,
                iter_messages(self.log),
                speed=self.speed,
                stop=self.stop,
                send_timeout=0.0,
                counts=self.counts,
            )
        except BaseException as exc:  # reported by the main thread in one line
            self.error.append(exc)
        finally:
            self.tx.shutdown()

    def finish(self) -> None:
        self.stop.set()
        if self.thread.ident is not None:  # started
            self.thread.join(timeout=10)

    def raise_error(self) -> None:
        from gbe_filters.errors import BusError, GbeError

        if self.error:
            exc = self.error[0]
            if isinstance(exc, GbeError):
                raise exc
            raise BusError(f"self-test producer failed ({type(exc).__name__}: {exc})")


def _print_rows(rows: list[dict[str, Any]]) -> None:
    for r in rows:
        err = abs(r["innovation_j"] / r["measured_j"]) if r["measured_j"] else math.nan
        print(
            f"segment {r['segment']}: t={r['t_start']:.1f} {r['distance_m']:.0f} m {r['speed_ms']:.1f} m/s "
            f"E={r['measured_j'] / 1e3:.1f} kJ predicted={r['predicted_j'] / 1e3:.1f} kJ "
            f"(|err| {100 * err:.1f}%) {r['status']}",
            flush=True,
        )


def _pipeline(args: argparse.Namespace):
    """(ReplayConfig, checkpoint settings, pipeline), the estimator restored with ``--resume``."""
    from gbe_filters.errors import CheckpointError, CommandError

    from .checkpoint import load_checkpoint
    from .pipeline import build_pipeline
    from .pipeline_args import check_resume, checkpoint_settings, replay_config_from_args

    if args.channel is None and not args.self_test:
        raise CommandError("--channel is required (or use --self-test)")
    check_resume(args)
    rcfg = replay_config_from_args(args)
    settings = checkpoint_settings(rcfg, args)
    pipe = build_pipeline(rcfg)
    if pipe.csv_profile is not None:  # a bus carries CAN frames; a CSV profile would read nothing (0 km)
        raise CommandError(
            f"--profile {args.profile} is for time-series CSV logs; a bus carries CAN frames: give a CAN "
            "profile (bundled gbe-sim, leaf-ze1, or a .toml with its DBC)"
        )
    if args.resume:
        from .checkpoint import restoring

        ck = load_checkpoint(args.checkpoint)
        if ck.get("kind") != "stream":
            raise CheckpointError(f"checkpoint {args.checkpoint} is not from gbe stream")
        if ck.get("settings") != settings:
            from .checkpoint import settings_diff

            diff = settings_diff(settings, ck.get("settings"))
            raise CheckpointError(
                f"checkpoint {args.checkpoint} was made with other options ({', '.join(diff)})"
            )
        with restoring(args.checkpoint):
            pipe.tracker.load_state_dict(
                ck["state"]["tracker"]
            )  # a live bus: only the estimator carries over
    return rcfg, settings, pipe


def _summary(
    pipe: Any, result: Any, producer: _Producer | None, max_frames: int | None = None
) -> dict[str, Any]:
    summary = result.summary if result is not None else {**pipe.summary(), "frames_received": None}
    if producer is not None and result is not None:
        c = producer.counts
        expected = c.attempted - c.dropped  # what reached the bus
        # a consumer that stopped at --max-frames left the rest unread: its loss cannot be counted then
        cut = max_frames is not None and result.frames_received >= max_frames
        lost = None if cut else expected - result.frames_received  # < 0: more received than sent, an error
        summary["self_test"] = {
            "frames_attempted": c.attempted,
            "frames_sent": c.sent,
            "frames_dropped_counted": c.dropped,
            "frames_received": result.frames_received,
            "frames_lost": lost,
        }
        # the producer's own counts are exact: they, not an estimate from the frames' periods, are the loss
        summary["frames_lost"] = lost
        summary["loss_fraction"] = None if lost is None else lost / max(expected, 1)
        summary["loss_method"] = "not counted (stopped at --max-frames)" if cut else "self-test counts"
    return summary


def run(args: argparse.Namespace) -> int:
    from contextlib import ExitStack

    from gbe_filters.drivers.bus import open_bus
    from gbe_filters.errors import BusError

    from .checkpoint import RunLock, save_checkpoint
    from .cmd_replay import check_outputs, input_paths
    from .interrupts import deferred
    from .stream import StreamConfig, stream

    rcfg, settings, pipe = _pipeline(args)
    others = input_paths(rcfg)
    check_outputs(args, [others["profile"], *others["dbc"], others["model"], others["vehicle"], args.log])
    interface, channel = (
        ("virtual", args.channel or f"gbe-self-test-{os.getpid()}")
        if args.self_test
        else (args.interface, args.channel)
    )
    cfg = StreamConfig(
        replay=rcfg,
        interface=interface,
        channel=channel,
        retries=args.retries,
        idle_timeout_s=args.idle_timeout,
        max_frames=args.max_frames,
        time_source=args.time_source,
    )
    stack = ExitStack()
    if args.checkpoint:
        stack.enter_context(RunLock(args.checkpoint, "checkpoint"))
    producer: _Producer | None = None
    try:  # a bus that does not open (no vcan0) releases the checkpoint's lock: no stray .lock file
        producer = _Producer(args, channel) if args.self_test else None
        bus = open_bus(interface, channel, **({"rx_queue_size": args.rx_queue} if args.self_test else {}))
    except BaseException:
        if producer is not None:  # its bus is open, its thread not started
            producer.tx.shutdown()
        stack.close()
        raise
    since = [0]

    def save() -> None:
        if args.checkpoint:
            save_checkpoint(
                args.checkpoint,
                {"kind": "stream", "settings": settings, "state": pipe.state_dict(), "finished": False},
            )

    def on_rows(rows: list[dict[str, Any]]) -> None:
        if not (args.json or args.quiet):
            _print_rows(rows)
        since[0] += len(rows)
        if args.checkpoint and since[0] >= args.checkpoint_every:
            since[0] = 0
            save()

    result = None
    stop = threading.Event()
    with (
        stack,
        deferred(on_signal=stop.set) as signals,
    ):  # a signal stops the loop after the batch in progress
        try:
            if not args.quiet:
                print(f"gbe stream: listening on {interface}:{channel}", file=sys.stderr, flush=True)
            if producer is not None:
                producer.thread.start()
            until = (lambda: not producer.thread.is_alive()) if producer is not None else None
            result = stream(cfg, pipeline=pipe, bus=bus, stop=stop, until=until, on_rows=on_rows)
        finally:
            if producer is not None:
                producer.finish()
            save()  # the pipeline has taken every batch whole: a consistent state
            try:
                bus.shutdown()
            except Exception:  # noqa: BLE001 - the bus may already be gone
                pass
    if producer is not None:
        producer.raise_error()
    summary = _summary(pipe, result, producer, args.max_frames)
    if args.json:
        print(dumps(summary))
    lost, frac = summary.get("frames_lost"), summary.get("loss_fraction")
    if lost and frac is not None and frac > args.loss_warn:
        how = {
            "sequence": "from the sender's sequence frames",
            "self-test counts": "from the self-test's own counts",
        }.get(summary.get("loss_method") or "", "per frame id against its period")
        print(
            f"gbe stream: {lost} frames lost on the way ({100 * frac:.1f}% of those sent, counted {how})",
            file=sys.stderr,
        )
    if signals.signum is not None:
        if not args.quiet:
            where = f"; state saved to {args.checkpoint}" if args.checkpoint else ""
            print(f"gbe stream: interrupted{where}", file=sys.stderr)
        return signals.exit_code
    if result is not None and result.failure is not None:
        where = f"; state saved to {args.checkpoint}" if args.checkpoint else ""
        raise BusError(result.failure + where)
    lost_st = summary["self_test"]["frames_lost"] if "self_test" in summary else None
    if lost_st is not None and lost_st != 0:
        what = f"lost {lost_st}" if lost_st > 0 else f"received {-lost_st} more than were sent"
        print(f"gbe stream: self-test {what} frames", file=sys.stderr)
        return 1
    return 0
