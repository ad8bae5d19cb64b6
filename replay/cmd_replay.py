"""``gbe replay LOG``: decode a CAN log, cut it into segments and update the model online.

candump ``-l`` logs (plain or ``.gz``) go through the fast vectorised reader;
ASC, BLF, TRC, CSV ... through python-can.  Per-segment rows (time, distance,
measured and predicted energy, innovation, theta) go to ``--out`` (written as
``OUT.partial`` and renamed when the replay completes); ``--json`` prints one
summary object.  With ``--checkpoint FILE`` the whole state (reader position,
decoder, segmenter, estimator, CSV length) is saved atomically every N
segments and at exit; ``--resume`` continues bit-identically.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time

from .can_setup import add_pipeline_args, positive_int
from .logreplay import LogFrames as _Frames  # shared with replay_logs (gbe fleet)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="replay a CAN log through decode, segments and the online estimator",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("log", metavar="LOG", help="CAN log: candump -l (.log, .log.gz) or a python-can format")
    add_pipeline_args(p)
    p.add_argument("--out", default=None, metavar="CSV", help="per-segment estimates CSV")
    p.add_argument("--chunk-bytes", type=positive_int, default=1 << 20, help=argparse.SUPPRESS)
    p.set_defaults(func=run)


def log_identity(path: str) -> dict:
    """Size and SHA-256 of the first MiB: enough to tell a checkpoint's log from another."""
    with open(path, "rb") as fh:
        head = fh.read(1 << 20)
    return {"path": os.path.abspath(path), "size": os.path.getsize(path), "head_sha256": hashlib.sha256(head).hexdigest()}


def run(args: argparse.Namespace) -> int:
    from gbe_filters.drivers.frames import LineStats

    from gbe_filters.errors import CheckpointError, LogError

    from .can_setup import build_pipeline, settings_of, text_summary
    from .checkpoint import load_checkpoint, save_checkpoint
    from .pipeline import format_rows

    if not os.path.exists(args.log):
        raise LogError(f"{args.log}: no such file")
    if os.path.isdir(args.log):
        raise LogError(f"{args.log}: is a directory, not a log file")
    pipe = build_pipeline(args)
    pipe.tracker.keep_rows = args.out is not None  # rows are only needed for the CSV
    ident = log_identity(args.log)
    settings = settings_of(args)
    position = None
    stats = LineStats()
    out_bytes = 0
    finished = False
    if args.resume:
        ck = load_checkpoint(args.checkpoint)
        if ck.get("kind") != "replay":
            raise CheckpointError(f"checkpoint {args.checkpoint} is not from gbe replay")
        if ck.get("log") != ident:
            raise CheckpointError(f"checkpoint {args.checkpoint} is for another log ({ck.get('log', {}).get('path')})")
        if ck.get("settings") != settings:
            diff = sorted(k for k in settings if settings[k] != (ck.get("settings") or {}).get(k))
            raise CheckpointError(f"checkpoint {args.checkpoint} was made with other options ({', '.join(diff)})")
        pipe.load_state_dict(ck["state"])
        position = ck["position"]
        stats = LineStats.from_dict(ck["line_stats"])
        out_bytes = int(ck.get("out_bytes", 0))
        finished = bool(ck.get("finished"))
    frames = _Frames(args.log, args.chunk_bytes, position, stats)
    partial = None if args.out is None else args.out + ".partial"
    out_fh = None
    if partial is not None and not finished:
        if args.resume and os.path.exists(partial):
            out_fh = open(partial, "r+", encoding="utf-8", newline="")
            out_fh.truncate(out_bytes)
            out_fh.seek(out_bytes)
        else:
            out_fh = open(partial, "w", encoding="utf-8", newline="")
            out_fh.write(format_rows([], header=True))
            out_fh.flush()

    def checkpoint(done: bool) -> None:
        if not args.checkpoint:
            return
        size = 0
        if out_fh is not None:
            out_fh.flush()
            os.fsync(out_fh.fileno())
            size = out_fh.tell()
        save_checkpoint(args.checkpoint, {
            "kind": "replay", "log": ident, "settings": settings, "position": frames.position(),
            "line_stats": frames.stats.to_dict(), "state": pipe.state_dict(), "out_bytes": size,
            "finished": done,
        })  # fmt: skip

    bar = None
    if not args.quiet and not finished and sys.stderr.isatty():
        from tqdm import tqdm

        total = ident["size"] if frames.candump and not args.log.endswith(".gz") else None
        bar = tqdm(total=total, unit="B", unit_scale=True, desc="replay", file=sys.stderr)
    t0 = time.perf_counter()
    since = 0
    try:
        if not finished:
            last = frames.progress()
            for chunk in frames:
                rows = pipe.feed(chunk)
                if out_fh is not None and rows:
                    out_fh.write(format_rows(rows))
                since += len(rows)
                if args.checkpoint and since >= args.checkpoint_every:
                    checkpoint(False)
                    since = 0
                if bar is not None:
                    bar.update(frames.progress() - last)
                    last = frames.progress()
            checkpoint(True)
    except KeyboardInterrupt:
        checkpoint(False)
        if out_fh is not None:
            out_fh.close()
        print(f"gbe replay: interrupted; state saved to {args.checkpoint}" if args.checkpoint
              else "gbe replay: interrupted", file=sys.stderr)  # fmt: skip
        return 130
    finally:
        if bar is not None:
            bar.close()
    elapsed = time.perf_counter() - t0
    if out_fh is not None:
        out_fh.close()
        os.replace(partial, args.out)
    summary = pipe.summary(frames.stats)
    summary["elapsed_s"] = elapsed
    summary["frames_per_s"] = summary["frames"] / elapsed if elapsed > 0 and not finished else None
    summary["log"] = args.log
    if args.json:
        print(json.dumps(summary))
    elif not args.quiet:
        print(text_summary(summary))
    return 0
