"""``gbe play LOG --interface NAME --channel CH``: paced playback of a CAN log onto any python-can bus.

Like can-utils' ``canplayer``: frames are sent with their recorded spacing
(python-can ``MessageSync``), ``--speed X`` plays X times faster, ``--speed 0``
as fast as possible.  Frames the bus refuses are counted, not retried.
On ``udp_multicast`` a sequence frame follows every 1000 frames
(``--sequence N``), from which ``gbe stream`` counts exactly how many frames
the network lost.
"""

from __future__ import annotations

import argparse
import sys

from .argtypes import nonneg_int, playback_speed
from .jsonout import dumps


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "play", help="play a CAN log onto a python-can bus (like canplayer)", description=__doc__
    )
    p.add_argument("log", metavar="LOG", help="CAN log (candump -l, .gz, or a python-can format)")
    p.add_argument("--interface", required=True, help="python-can interface (socketcan, virtual, ...)")
    p.add_argument("--channel", required=True, help="channel (vcan0, can0, a virtual channel name ...)")
    p.add_argument(
        "--speed",
        type=playback_speed,
        default=1.0,
        help="playback speed factor, 1e-3 .. 1e4 (default 1; 0 = unpaced)",
    )
    p.add_argument(
        "--sequence",
        type=nonneg_int,
        default=None,
        metavar="N",
        help="add a sequence frame (id 0x1FFFF1D5) after every N frames so gbe stream counts lost frames "
        "exactly (default: 1000 on udp_multicast, 0 = none elsewhere: never on a vehicle bus)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gbe_filters.drivers.bus import open_bus, why
    from gbe_filters.drivers.frames import LineStats
    from gbe_filters.errors import BusError, LogError
    from gbe_filters.files.fileio import check_regular

    from .cli import one_line
    from .playback import iter_messages, play

    check_regular(args.log, "log", LogError)
    stats = LineStats()
    bus = open_bus(args.interface, args.channel)
    try:
        every = (
            args.sequence if args.sequence is not None else (1000 if args.interface == "udp_multicast" else 0)
        )
        counts = play(bus, iter_messages(args.log, stats), speed=args.speed, sequence_every=every)
    except OSError as exc:
        raise BusError(f"CAN bus {args.interface}:{args.channel} failed ({exc.strerror or exc})") from None
    finally:
        try:
            bus.shutdown()
        except Exception as exc:  # noqa: BLE001 - a failed bus may fail to shut down too
            raise BusError(f"CAN bus {args.interface}:{args.channel}: shutdown failed ({why(exc)})") from None
    kinds = stats.describe()
    if counts.attempted == 0:  # nothing read: not a CAN log, or a damaged one
        raise LogError(
            f"{args.log}: nothing to play: no CAN frame read"
            + (f" ({stats.total} lines skipped: {kinds})" if stats.total else "")
        )
    out = {
        "frames_sent": counts.sent,
        "frames_dropped": counts.dropped,
        "elapsed_s": counts.elapsed_s,
        "speed": args.speed,
        "bad_lines": stats.to_dict(),
    }
    if args.json:
        print(dumps(out))
    elif not args.quiet:
        print(f"sent {counts.sent} frames in {counts.elapsed_s:.2f} s ({counts.dropped} refused by the bus)")
    if stats.total:  # loss is said out loud, as gbe replay does
        print(
            f"gbe play: warning: {one_line(f'{args.log}: {stats.total} lines skipped: {kinds}')}",
            file=sys.stderr,
        )
    return 0
