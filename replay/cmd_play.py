"""``gbe play LOG --interface NAME --channel CH``: paced playback of a CAN log onto any python-can bus.

Like can-utils' ``canplayer``: frames are sent with their recorded spacing
(python-can ``MessageSync``), ``--speed X`` plays X times faster, ``--speed 0``
as fast as possible.  Frames the bus refuses are counted, not retried.
"""

from __future__ import annotations

import argparse
import json
import sys

from .argtypes import nonneg_float


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("play", help="play a CAN log onto a python-can bus (like canplayer)", description=__doc__)
    p.add_argument("log", metavar="LOG", help="CAN log (candump -l, .gz, or a python-can format)")
    p.add_argument("--interface", required=True, help="python-can interface (socketcan, virtual, ...)")
    p.add_argument("--channel", required=True, help="channel (vcan0, can0, a virtual channel name ...)")
    p.add_argument("--speed", type=nonneg_float, default=1.0, help="playback speed factor (default 1; 0 = unpaced)")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import os

    from gbe_filters.drivers.bus import open_bus
    from gbe_filters.errors import BusError, LogError

    from .playback import iter_messages, play

    if not os.path.isfile(args.log):
        raise LogError(f"{args.log}: no such file")
    bus = open_bus(args.interface, args.channel)
    try:
        counts = play(bus, iter_messages(args.log), speed=args.speed)
    except KeyboardInterrupt:
        print("gbe play: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        raise BusError(f"CAN bus {args.interface}:{args.channel} failed ({exc.strerror or exc})") from None
    finally:
        bus.shutdown()
    out = {"frames_sent": counts.sent, "frames_dropped": counts.dropped, "elapsed_s": counts.elapsed_s,
           "speed": args.speed}  # fmt: skip
    if args.json:
        print(json.dumps(out))
    elif not args.quiet:
        print(f"sent {counts.sent} frames in {counts.elapsed_s:.2f} s ({counts.dropped} refused by the bus)")
    return 0
