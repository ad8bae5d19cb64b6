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
from typing import Any

from .argtypes import positive_int
from .pipeline_args import add_pipeline_args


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


class _Run:
    """One ``gbe replay`` run: pipeline, frame source, CSV and checkpoints."""

    def __init__(self, args: argparse.Namespace) -> None:
        from gbe_filters.drivers.frames import LineStats
        from gbe_filters.errors import LogError

        from .logreplay import LogFrames
        from .pipeline import build_pipeline
        from .pipeline_args import check_resume, checkpoint_settings, replay_config_from_args

        if not os.path.exists(args.log):
            raise LogError(f"{args.log}: no such file")
        if os.path.isdir(args.log):
            raise LogError(f"{args.log}: is a directory, not a log file")
        check_resume(args)
        self.args = args
        config = replay_config_from_args(args)
        self.pipe = build_pipeline(config)
        self.pipe.tracker.keep_rows = args.out is not None  # rows are only needed for the CSV
        self.ident = log_identity(args.log)
        self.settings = checkpoint_settings(config, args)
        position, stats, self.out_bytes, self.finished = None, LineStats(), 0, False
        if args.resume:
            position, stats = self._resume()
        self.frames = LogFrames(args.log, config.chunk_bytes, position, stats)
        self.partial = None if args.out is None else args.out + ".partial"
        self.out_fh = self._open_csv()

    def _resume(self) -> tuple[dict, Any]:
        from gbe_filters.drivers.frames import LineStats
        from gbe_filters.errors import CheckpointError

        from .checkpoint import load_checkpoint

        a = self.args
        ck = load_checkpoint(a.checkpoint)
        if ck.get("kind") != "replay":
            raise CheckpointError(f"checkpoint {a.checkpoint} is not from gbe replay")
        if ck.get("log") != self.ident:
            raise CheckpointError(f"checkpoint {a.checkpoint} is for another log ({ck.get('log', {}).get('path')})")
        if ck.get("settings") != self.settings:
            old = ck.get("settings") or {}
            diff = sorted(k for k in self.settings if self.settings[k] != old.get(k))
            raise CheckpointError(f"checkpoint {a.checkpoint} was made with other options ({', '.join(diff)})")
        self.pipe.load_state_dict(ck["state"])
        self.out_bytes = int(ck.get("out_bytes", 0))
        self.finished = bool(ck.get("finished"))
        return ck["position"], LineStats.from_dict(ck["line_stats"])

    def _open_csv(self):
        from .tracker import format_rows

        if self.partial is None or self.finished:
            return None
        if self.args.resume and os.path.exists(self.partial):
            fh = open(self.partial, "r+", encoding="utf-8", newline="")
            fh.truncate(self.out_bytes)
            fh.seek(self.out_bytes)
            return fh
        fh = open(self.partial, "w", encoding="utf-8", newline="")
        fh.write(format_rows([], header=True))
        fh.flush()
        return fh

    def checkpoint(self, done: bool) -> None:
        from .checkpoint import save_checkpoint

        if not self.args.checkpoint:
            return
        size = 0
        if self.out_fh is not None:
            self.out_fh.flush()
            os.fsync(self.out_fh.fileno())
            size = self.out_fh.tell()
        save_checkpoint(self.args.checkpoint, {
            "kind": "replay", "log": self.ident, "settings": self.settings, "position": self.frames.position(),
            "line_stats": self.frames.stats.to_dict(), "state": self.pipe.state_dict(), "out_bytes": size,
            "finished": done,
        })  # fmt: skip

    def loop(self, bar) -> None:
        from .tracker import format_rows

        since = 0
        last = self.frames.progress()
        for chunk in self.frames:
            rows = self.pipe.feed(chunk)
            if self.out_fh is not None and rows:
                self.out_fh.write(format_rows(rows))
            since += len(rows)
            if self.args.checkpoint and since >= self.args.checkpoint_every:
                self.checkpoint(False)
                since = 0
            if bar is not None:
                bar.update(self.frames.progress() - last)
                last = self.frames.progress()
        self.checkpoint(True)

    def close_csv(self, commit: bool) -> None:
        if self.out_fh is not None:
            self.out_fh.close()
            if commit:
                os.replace(self.partial, self.args.out)


def _progress_bar(r: _Run):
    a = r.args
    if a.quiet or r.finished or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    total = r.ident["size"] if r.frames.candump and not a.log.endswith(".gz") else None
    return tqdm(total=total, unit="B", unit_scale=True, desc="replay", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from .pipeline import text_summary

    r = _Run(args)
    bar = _progress_bar(r)
    t0 = time.perf_counter()
    try:
        if not r.finished:
            r.loop(bar)
    except KeyboardInterrupt:
        r.checkpoint(False)
        r.close_csv(commit=False)
        print(f"gbe replay: interrupted; state saved to {args.checkpoint}" if args.checkpoint
              else "gbe replay: interrupted", file=sys.stderr)  # fmt: skip
        return 130
    finally:
        if bar is not None:
            bar.close()
    elapsed = time.perf_counter() - t0
    r.close_csv(commit=True)
    summary = r.pipe.summary(r.frames.stats)
    summary["elapsed_s"] = elapsed
    summary["frames_per_s"] = summary["frames"] / elapsed if elapsed > 0 and not r.finished else None
    summary["log"] = args.log
    if args.json:
        print(json.dumps(summary))
    elif not args.quiet:
        print(text_summary(summary))
    return 0
