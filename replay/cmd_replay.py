"""``gbe replay LOG [LOG ...]``: replay a car's logs, cut them into segments and update the model online.

CAN logs with a CAN profile: candump ``-l`` logs (plain or ``.gz``) go
through the fast vectorised reader; ASC, BLF, TRC, CSV ... through python-can
(streamed, bounded memory).  Time-series logs (LeafSpy, the TUM BMW i3 set,
any logger's CSV) with a CSV profile (``--profile leafspy``, ``tum-i3``, or
a .toml).  ``--vehicle`` says which car (its model is fitted first unless
``--model`` is given); ``--save-model OUT.json`` writes the updated model (its
theta and covariance) with the complete online state beside it: ``--model
OUT.json`` with the same estimator options continues that state exactly (day
by day gives what one replay over all days gives; ``continued_model_state``
in the JSON says so), with other options it is the next run's prior; ``--plot FILE.png`` draws
measured against predicted energy, per segment and cumulative, beside the
frozen prior.  The JSON summary has one entry per input file under
``trips``.
Several logs are replayed in the given order through one pipeline (the
estimator carries on; the time gap between logs ends the segment in
progress).  Per-segment rows (time, distance, measured and predicted energy,
innovation, theta) go to ``--out`` (written as ``OUT.partial`` and renamed
when the replay completes); ``--json`` prints one summary object.

With ``--checkpoint FILE`` the whole state (file and position in it, decoder,
segmenter, estimator, CSV length and CRC) is saved atomically every N
segments and at exit; ``--resume`` continues bit-identically.  The checkpoint
records every input by absolute path, size and SHA-256 of its whole content
(logs, profile, DBCs, model): a resume with any of them changed, moved or
another ``--out`` is refused.  Ctrl-C (SIGINT) and SIGTERM finish the chunk
in progress, save the state at that boundary and exit 130 / 143.

An output (``--out``, ``--checkpoint``) may not be one of the inputs, a
device, a FIFO or a directory; a second run on the same ``--out`` or
``--checkpoint`` fails at once (lock file ``FILE.lock``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import zlib
from contextlib import ExitStack
from typing import TYPE_CHECKING, Any, BinaryIO, cast

from .argtypes import positive_int
from .jsonout import dumps
from .pipeline_args import add_pipeline_args

if TYPE_CHECKING:  # pragma: no cover
    from .logreplay import LogFrames


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="replay CAN logs through decode, segments and the online estimator",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "logs",
        nargs="+",
        metavar="LOG",
        help="log(s) of one car, replayed in the given order: CAN (candump -l, .gz, python-can formats) "
        "or time-series CSV (with a CSV profile)",
    )
    add_pipeline_args(p)
    p.add_argument("--out", default=None, metavar="CSV", help="per-segment estimates CSV")
    p.add_argument(
        "--save-model",
        default=None,
        metavar="OUT.json",
        help="write the updated model (theta and covariance) as a model file with the online state beside it: "
        "--model OUT.json with the same estimator options continues it exactly, with others it is the prior",
    )
    p.add_argument(
        "--plot",
        default=None,
        metavar="FILE.png",
        help="measured vs predicted energy per segment and cumulative, beside the baselines",
    )
    p.add_argument(
        "--skip-unusable",
        action="store_true",
        help="a log from which nothing usable is read is a warning, not an error (exit 0)",
    )
    p.add_argument("--chunk-bytes", type=positive_int, default=1 << 20, help=argparse.SUPPRESS)
    p.set_defaults(func=run)


def input_paths(config: Any) -> dict[str, Any]:
    """The files a replay reads besides its logs: ``profile``, ``dbc`` (list) and ``model`` (None: bundled)."""
    from gbe_filters.drivers.can_profile import load_profile, profile_path, resolve_dbc_paths
    from gbe_filters.drivers.csv_profile import BUNDLED_CSV_PROFILES, profile_kind
    from gbe_filters.drivers.profile_file import find_profile

    dec = config.decoder
    veh = config.vehicle
    vehicle = (
        os.fspath(veh) if veh is not None and os.path.isfile(os.fspath(veh)) else None
    )  # a file, not a preset
    if profile_kind(dec.profile) == "csv":
        return {
            "profile": os.fspath(find_profile(os.fspath(dec.profile), BUNDLED_CSV_PROFILES)),
            "dbc": [],
            "model": None if config.model is None else os.fspath(config.model),
            "vehicle": vehicle,
        }
    profile = load_profile(dec.profile)
    return {
        "profile": os.fspath(profile_path(dec.profile)),
        "dbc": resolve_dbc_paths(profile, list(dec.dbc)),
        "model": None if config.model is None else os.fspath(config.model),
        "vehicle": vehicle,
    }


def input_identities(logs: list[str], others: dict[str, Any]) -> dict[str, Any]:
    """What a checkpoint records of its inputs: absolute path, size and whole-content SHA-256 of each."""
    from gbe_filters.errors import DbcError, InputError, LogError, ModelFileError, ProfileError
    from gbe_filters.files.fileio import file_identity

    return {
        "logs": [file_identity(p, "log", LogError) for p in logs],
        "profile": file_identity(others["profile"], "profile", ProfileError),
        "dbc": [file_identity(p, "DBC", DbcError) for p in others["dbc"]],
        "model": None
        if others["model"] is None
        else file_identity(others["model"], "model file", ModelFileError),
        "vehicle": None
        if others.get("vehicle") is None
        else file_identity(others["vehicle"], "vehicle file", InputError),
    }


def compare_identities(old: Any, new: dict[str, Any], where: str) -> None:
    """Raise :class:`~gbe_filters.errors.CheckpointError` naming the first input that differs from the checkpoint's."""
    from gbe_filters.errors import CheckpointError

    if not isinstance(old, dict):
        raise CheckpointError(f"checkpoint {where} records no inputs")
    old_logs, new_logs = old.get("logs") or [], new["logs"]
    if len(old_logs) != len(new_logs):
        raise CheckpointError(f"checkpoint {where} is for {len(old_logs)} log(s), not {len(new_logs)}")
    pairs = [("log", a, b) for a, b in zip(old_logs, new_logs)] + [
        ("profile", old.get("profile"), new["profile"])
    ]
    old_dbc = old.get("dbc") or []
    if len(old_dbc) != len(new["dbc"]):
        raise CheckpointError(f"checkpoint {where} was made with other DBCs")
    pairs += [("DBC", a, b) for a, b in zip(old_dbc, new["dbc"])] + [
        ("model", old.get("model"), new["model"]),
        ("vehicle file", old.get("vehicle"), new.get("vehicle")),  # a checkpoint without one: a preset
    ]
    for what, a, b in pairs:
        if a == b:
            continue
        if a is None or b is None or not isinstance(a, dict):
            raise CheckpointError(f"checkpoint {where} was made with another {what}")
        if a.get("path") != b["path"]:
            article = "another log" if what == "log" else f"another {what}"
            raise CheckpointError(f"checkpoint {where} is for {article} ({a.get('path')}, not {b['path']})")
        raise CheckpointError(
            f"{what} {b['path']} changed since checkpoint {where} was saved "
            f"(size {a.get('size')} -> {b['size']}, content hash differs); refused"
        )


class _Csv:
    """``OUT.partial``: rows appended, length and CRC-32 kept for the checkpoint; renamed to ``OUT`` at the end."""

    def __init__(self, out: str) -> None:
        self.out = out
        self.partial = out + ".partial"
        self.fh: BinaryIO | None = None
        self.bytes = 0
        self.crc = 0

    def create(self) -> None:
        from .tracker import format_rows

        self.fh = open(self.partial, "wb")  # noqa: SIM115 - kept open for the run
        self.write(format_rows([], header=True))

    def write(self, text: str) -> None:
        data = text.encode("utf-8")
        assert self.fh is not None  # create() or reopen() has opened it
        self.fh.write(data)
        self.bytes += len(data)
        self.crc = zlib.crc32(data, self.crc)

    def sync(self) -> dict[str, Any]:
        if self.fh is not None:
            self.fh.flush()
            os.fsync(self.fh.fileno())
        return {"path": os.path.abspath(self.out), "bytes": self.bytes, "crc32": self.crc}

    def reopen(self, rec: dict[str, Any], where: str, finished: bool) -> None:
        """Continue the checkpoint's CSV: ``OUT.partial`` must hold its first ``bytes`` unchanged (else refused)."""
        from gbe_filters.errors import CheckpointError

        if not isinstance(rec, dict) or rec.get("path") != os.path.abspath(self.out):
            old = rec.get("path") if isinstance(rec, dict) else None
            raise CheckpointError(
                f"checkpoint {where} wrote its CSV to {old}, not {os.path.abspath(self.out)}"
            )
        n, crc = int(rec["bytes"]), int(rec["crc32"])
        target = self.partial
        if finished and not os.path.exists(self.partial):
            target = self.out  # the run had completed and renamed it
        if not os.path.isfile(target):
            raise CheckpointError(
                f"{self.partial} is missing: the rows before checkpoint {where} are lost; "
                "refused (replay again without --resume)"
            )
        have, got = 0, 0
        with open(target, "rb") as fh:
            while have < n and (block := fh.read(min(1 << 20, n - have))):
                got = zlib.crc32(block, got)
                have += len(block)
        if have < n or got != crc:
            why = f"has {have} of {n} bytes" if have < n else "differs from what was written"
            raise CheckpointError(
                f"{target} {why} at checkpoint {where}; refused (replay again without --resume)"
            )
        self.bytes, self.crc = n, crc
        if target == self.out:
            return
        self.fh = open(self.partial, "r+b")  # noqa: SIM115
        self.fh.truncate(n)  # rows written after the checkpoint are written again
        self.fh.seek(n)

    def close(self, commit: bool) -> None:
        if self.fh is not None:
            self.fh.close()
            self.fh = None
        if commit and os.path.exists(self.partial):
            os.replace(self.partial, self.out)

    def discard(self) -> None:
        self.close(commit=False)
        if os.path.exists(self.partial):
            os.unlink(self.partial)


class _Run:
    """One ``gbe replay`` run: pipeline, logs in order, CSV, locks and checkpoints."""

    def __init__(self, args: argparse.Namespace, stack: ExitStack) -> None:
        from gbe_filters.drivers.frames import LineStats
        from gbe_filters.errors import LogError
        from gbe_filters.files.fileio import check_distinct, check_regular

        from .checkpoint import RunLock
        from .pipeline import build_pipeline
        from .pipeline_args import check_resume, checkpoint_settings, replay_config_from_args

        check_resume(args)
        self.args = args
        self.logs = [os.fspath(p) for p in args.logs]
        for p in self.logs:
            check_regular(p, "log", LogError)
        check_distinct(self.logs)  # the same log twice (or through a link) would be learnt from twice
        self.profile_auto = args.profile == "auto"
        config = replay_config_from_args(args)
        others = input_paths(config)
        check_outputs(
            args, self.logs + [others["profile"], *others["dbc"], others["model"], others["vehicle"]]
        )
        if args.out:
            stack.enter_context(RunLock(args.out, "output"))
        if args.checkpoint:
            stack.enter_context(RunLock(args.checkpoint, "checkpoint"))
        self.pipe = build_pipeline(config)
        if self.pipe.idle_link_groups:
            warn(self.pipe.idle_link_groups)
        self.chunk_bytes = config.chunk_bytes
        self.pipe.tracker.keep_rows = args.out is not None  # rows are only needed for the CSV
        if args.plot:
            self.pipe.tracker.enable_plot()
        self.settings = checkpoint_settings(config, args)
        self.inputs = input_identities(self.logs, others) if args.checkpoint else None
        self.file, self.position, self.finished = 0, None, False
        self.stats = [LineStats() for _ in self.logs]
        self.file_rows: list[int | None] = [None for _ in self.logs]  # rows (frames decoded) read per file
        self.sample_flags: list[dict | None] = [
            None for _ in self.logs
        ]  # CSV rows kept with a corrected speed
        self.unusable: list[str] = []  # files from which nothing usable was read (this run)
        self._decoded = 0
        # frames read from the logs so far (the decoder's count at the last file's end); None: not known for
        # the file in progress (a checkpoint written before the count was kept)
        self._read: int | None = 0
        self.csv = None if args.out is None else _Csv(args.out)
        self.frames: LogFrames | None = None
        if args.resume:
            self._resume()
        elif self.csv is not None:
            self.csv.create()

    def _resume(self) -> None:
        from gbe_filters.drivers.frames import LineStats
        from gbe_filters.errors import CheckpointError

        from .checkpoint import load_checkpoint, restoring

        a = self.args
        ck = load_checkpoint(a.checkpoint)
        if ck.get("kind") != "replay":
            raise CheckpointError(f"checkpoint {a.checkpoint} is not from gbe replay")
        compare_identities(
            ck.get("inputs"), cast(dict[str, Any], self.inputs), a.checkpoint
        )  # set with --checkpoint
        if ck.get("settings") != self.settings:
            from .checkpoint import settings_diff

            diff = settings_diff(self.settings, ck.get("settings"))
            raise CheckpointError(
                f"checkpoint {a.checkpoint} was made with other options ({', '.join(diff)})"
            )
        with restoring(a.checkpoint):
            pos = ck["position"]
            if not (
                isinstance(pos, dict)
                and isinstance(pos.get("file"), int)
                and isinstance(ck["finished"], bool)
                and isinstance(pos.get("reader"), dict | None)
            ):
                raise CheckpointError(
                    f"checkpoint {a.checkpoint}: position or finished flag of the wrong type"
                )
            self.pipe.load_state_dict(ck["state"])
            self.file, self.position = int(pos["file"]), pos["reader"]
            if not 0 <= self.file <= len(self.logs):
                raise CheckpointError(f"checkpoint {a.checkpoint}: file index {self.file} out of range")
            self.stats = [LineStats.from_dict(d) for d in ck["line_stats"]]
            if len(self.stats) != len(self.logs):
                raise CheckpointError(f"checkpoint {a.checkpoint}: line counts for {len(self.stats)} logs")
            self.finished = bool(ck["finished"])
            files = ck.get("files")  # absent in checkpoints written before the per-file reports
            if isinstance(files, dict):
                rows, flags = list(files["rows"]), list(files["sample_flags"])
                if len(rows) != len(self.logs) or len(flags) != len(self.logs):
                    raise CheckpointError(
                        f"checkpoint {a.checkpoint}: per-file results for another number of logs"
                    )
                self.file_rows, self.sample_flags = rows, flags
                self.unusable = [str(u) for u in files["unusable"]]
                self._decoded = int(files["decoded"])
                if self.pipe.decoder is not None:  # absent before the count of frames read was kept
                    self._read = int(files["read"]) if files.get("read") is not None else None
            elif (
                self.pipe.decoder is not None
            ):  # an older checkpoint: the frames of this log are not split off
                self._decoded = self.pipe.decoder.stats.frames_decoded
                self._read = None
            if self.csv is not None:
                self.csv.reopen(ck["csv"], a.checkpoint, self.finished)

    def checkpoint(self, done: bool) -> None:
        from .checkpoint import save_checkpoint

        if not self.args.checkpoint:
            return
        position = {"file": self.file, "reader": None if self.frames is None else self.frames.position()}
        save_checkpoint(
            self.args.checkpoint,
            {
                "kind": "replay",
                "inputs": self.inputs,
                "settings": self.settings,
                "position": position,
                "line_stats": [s.to_dict() for s in self.stats],
                "state": self.pipe.state_dict(),
                "csv": None if self.csv is None else self.csv.sync(),
                "files": {  # per-file results of the logs replayed so far (a resume reports them too)
                    "rows": self.file_rows,
                    "sample_flags": self.sample_flags,
                    "unusable": self.unusable,
                    "decoded": self._decoded,
                    "read": self._read,
                },
                "finished": done,
            },
        )

    def loop(self, bar, signals) -> None:
        from .logreplay import LogFrames, log_labels
        from .tracker import format_rows

        since = 0
        while self.file < len(self.logs):
            if self.position is None:  # a new file: a new trip in the summary
                self.pipe.start_trip(log_labels(self.logs)[self.file])
            self.frames = LogFrames(
                self.logs[self.file],
                self.chunk_bytes,
                self.position,
                self.stats[self.file],
                self.pipe.csv_profile,
            )
            self.stats[self.file] = (
                self.frames.stats
            )  # a CSV reader restores its own counts from its position
            last = self.frames.progress()
            for chunk in self.frames:
                rows = self.pipe.feed(chunk)
                if self.csv is not None and rows:  # with a CSV the tracker keeps rows: none is None
                    self.csv.write(format_rows(cast("list[dict[str, Any]]", rows)))
                since += len(rows)
                if self.args.checkpoint and since >= self.args.checkpoint_every:
                    self.checkpoint(False)
                    since = 0
                if bar is not None:
                    bar.update(self.frames.progress() - last)
                    last = self.frames.progress()
                signals.check()  # a consistent boundary: the chunk is fully processed
            self._file_done(self.file)
            self.file, self.position, self.frames = self.file + 1, None, None
        self.checkpoint(True)

    def _file_done(self, i: int) -> None:
        """Loss is loud: a file that lost more than 1 % of its rows says so; one with nothing usable is kept
        for the end (an error unless ``--skip-unusable``)."""
        from gbe_filters.drivers.csv_detect import closest_csv_profile

        assert self.frames is not None
        can = not self.frames.csv
        read = self._read_since() if can else None
        kept = self.frames.reader.rows if self.frames.csv else self._decoded_since(i)
        self.file_rows[i] = kept
        if self.frames.csv:
            flags = self.frames.reader.checks.flags
            self.sample_flags[i] = flags.to_dict()
            if flags.total > 0.01 * max(kept, 1):
                what = ", ".join(
                    f"{k} {n} (first at line {flags.first[k][0]})" for k, n in flags.counts.items()
                )
                warn(f"{self.logs[i]}: {flags.total} rows with a speed corrected: {what}")
        st = self.stats[i]
        lost = st.total
        name = self.logs[i]
        kinds = st.describe()
        what = "rows" if self.frames.csv else "frames decoded"
        if kept == 0:
            hint = ""
            if self.frames.csv:
                other = closest_csv_profile(name, other_than=self.pipe.csv_profile.name)
                hint = f"; it looks like profile {other}" if other else ""
            self.unusable.append(
                f"{name}: nothing usable read with profile {self.args.profile} (0 {what}"
                + (f"; skipped: {kinds}" if lost else "")
                + f"){hint}"
            )
            if self.args.skip_unusable:  # else it is the run's error, at its end
                warn(self.unusable[-1])
        elif "corrupt_file" in st.counts:  # a damaged file (a truncated gzip): whatever followed is lost
            warn(f"{name}: the file is damaged (at line {st.first.get('corrupt_file', ['?'])[0]}): "
                 f"replayed up to there, the rest is lost; {lost} lines skipped: {kinds}")  # fmt: skip
        elif can:  # a CAN log: of its lines, the frames read and those skipped
            if read is None:  # resumed from an older checkpoint: its lines before the resume are not known
                if lost:
                    warn(f"{name}: {lost} lines skipped: {kinds}")
            elif lost > 0.01 * (read + lost):
                warn(
                    f"{name}: {lost} of {read + lost} lines skipped ({100 * lost / (read + lost):.1f}%): {kinds}"
                )
        elif lost > 0.01 * (kept + lost):
            warn(f"{name}: {lost} of {kept + lost} rows skipped ({100 * lost / (kept + lost):.1f}%): {kinds}")

    def _read_since(self) -> int | None:
        """Frames the decoder was given since the last call (this log's); None where that is not known."""
        dec = self.pipe.decoder
        n = dec.stats.frames if dec is not None else 0
        before, self._read = self._read, n
        return None if before is None else n - before

    def _decoded_since(self, i: int) -> int:
        dec = self.pipe.decoder
        n = dec.stats.frames_decoded if dec is not None else 0
        before, self._decoded = self._decoded, n
        return n - before

    def line_stats(self):
        from gbe_filters.drivers.frames import LineStats

        total = LineStats()
        for s in self.stats:
            total.merge(s)
        return total


def check_outputs(args: argparse.Namespace, inputs: list[str | None]) -> None:
    """Every output path of a run (and its side files): not an input, not a device/FIFO/directory, and not
    another output (:func:`gbe_filters.files.atomic.check_outputs`, naming the two options)."""
    from gbe_filters.files.atomic import check_outputs as check

    outs: dict[str, str | None] = {
        "--save-model": getattr(args, "save_model", None),
        "--plot": getattr(args, "plot", None),
    }
    if getattr(args, "out", None):
        outs.update(
            {
                "--out": args.out,
                "--out (.partial)": args.out + ".partial",
                "--out (.lock)": args.out + ".lock",
            }
        )
    if getattr(args, "checkpoint", None):
        ck = args.checkpoint
        outs.update(
            {
                "--checkpoint": ck,
                "--checkpoint (.prev)": ck + ".prev",
                "--checkpoint (.prev.tmp)": ck + ".prev.tmp",
                "--checkpoint (.lock)": ck + ".lock",
            }
        )
    check(outs, inputs)


def _progress_bar(r: _Run):
    a = r.args
    if a.quiet or r.finished or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    from gbe_filters.drivers.pycan_log import is_candump

    sized = all(is_candump(p) and not p.endswith(".gz") for p in r.logs)
    total = sum(os.path.getsize(p) for p in r.logs) if sized else None
    return tqdm(total=total, unit="B" if sized else "it", unit_scale=True, desc="replay", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from .interrupts import Interrupted, deferred
    from .pipeline import text_summary

    with ExitStack() as stack:
        r = _Run(args, stack)
        bar = _progress_bar(r)
        t0 = time.perf_counter()
        done = False
        try:
            with deferred() as signals:
                if not r.finished:
                    r.loop(bar, signals)
            done = True
        except Interrupted as exc:
            if exc.at_boundary:  # raised between chunks: the state is consistent, save it
                r.checkpoint(False)
            where = f"; state saved to {args.checkpoint}" if args.checkpoint else ""
            print(f"gbe replay: interrupted ({exc}){where}", file=sys.stderr)
            return exc.exit_code
        finally:
            if bar is not None:
                bar.close()
            if r.csv is not None and not done:  # keep the partial CSV only for a resume
                r.csv.close(commit=False) if args.checkpoint else r.csv.discard()
        elapsed = time.perf_counter() - t0
        # a log with nothing usable makes the run an error (unless --skip-unusable): its results are not
        # written, so that an earlier good --out / --save-model / --plot at the same paths stays as it was
        failed = bool(r.unusable) and not args.skip_unusable
        if r.csv is not None:
            if not failed:
                r.csv.close(commit=True)
            else:  # kept beside a checkpoint (a resume ends in the same error), else removed
                r.csv.close(commit=False) if args.checkpoint else r.csv.discard()
    if signals.signum is not None:  # arrived during the last chunk: the run is complete and saved
        print(
            f"gbe replay: interrupted ({signals.describe()}) after the last chunk; the replay is complete",
            file=sys.stderr,
        )
        return signals.exit_code
    stats = r.line_stats()
    summary = r.pipe.summary(stats)
    summary["elapsed_s"] = elapsed
    if "frames" in summary:
        summary["frames_per_s"] = summary["frames"] / elapsed if elapsed > 0 and not r.finished else None
    summary["log"] = r.logs[0] if len(r.logs) == 1 else r.logs
    summary["logs"] = [
        {"path": p, "bad_lines": s.to_dict(), **({"sample_flags": f} if f is not None else {})}
        for p, s, f in zip(r.logs, r.stats, r.sample_flags)
    ]
    summary["continued_model_state"] = r.pipe.continued
    summary["profile"] = args.profile
    summary["profile_auto"] = r.profile_auto
    if args.save_model and not failed:
        save_model_file(r.pipe.current_model(), args.save_model, r.logs, r.pipe.online.state_dict())
        summary["saved_model"] = args.save_model
    if args.plot and not failed:
        from .replay_plot import replay_figure

        summary["plot"] = os.fspath(
            save_plot(replay_figure(r.pipe.tracker.rows_for_plot(), summary), args.plot, r.logs)
        )
    summary["unusable_logs"] = list(r.unusable)
    if args.json:
        print(dumps(summary))
    else:
        print(text_summary(summary))
    hint = range_hint(summary)
    if hint:
        warn(hint)
    if failed:
        from .cli import one_line

        wanted = [
            o for o, v in (("--out", args.out), ("--save-model", args.save_model), ("--plot", args.plot)) if v
        ]
        kept = (
            f"; {', '.join(wanted)} not written (--skip-unusable writes the other logs' results)"
            if wanted
            else ""
        )
        for i, u in enumerate(r.unusable):
            print(
                f"gbe replay: error: {one_line(u)}{kept if i == len(r.unusable) - 1 else ''}", file=sys.stderr
            )
        return 2
    return 0


def warn(message: str) -> None:
    """One warning line on stderr (``gbe replay: warning: ...``)."""
    from .cli import one_line

    print(f"gbe replay: warning: {one_line(message)}", file=sys.stderr)


def range_hint(summary: dict[str, Any]) -> str | None:
    """Most segments outside the model's ranges: which ranges, and what to pass."""
    o = summary.get("outside_ranges") or {}
    n, total = int(o.get("segments", 0)), int(summary.get("segments", 0))
    if not total or n <= 0.5 * total:
        return None
    fields = ", ".join(
        f"{k} {v['range'][0]:g}..{v['range'][1]:g} ({v['segments']} segments)"
        for k, v in o.get("by_field", {}).items()
    )
    return (
        f"{n} of {total} segments lie outside the model's ranges ({fields}): the model is of vehicle "
        f"{summary.get('vehicle')!r}; is that the car? pass --vehicle NAME (gbe vehicles) or its --model"
    )


def save_model_file(model: Any, path: str, inputs: list[str], online_state: dict | None = None) -> None:
    """Write the updated model atomically; the path may not be one of the inputs (or a device, a FIFO).

    ``online_state``: the replay's online state, kept in the file so that ``--model`` continues it.
    """
    from gbe_filters.files.atomic import check_output

    check_output(path, inputs)
    model.save(path, online_state)


def save_plot(fig: Any, path: str, inputs: list[str]) -> str:
    """Write a figure atomically (PNG), refusing an input as the target."""
    from gbe_filters.files.atomic import save_figure

    save_figure(fig, path, inputs=inputs)
    return path
