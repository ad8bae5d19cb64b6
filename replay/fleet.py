"""Fleet replay on Dask: group logs by vehicle, replay each vehicle on a worker, fuse the posteriors.

* :func:`group_logs` -- logs (files or directories, searched recursively) ->
  vehicles: a regular expression on the log's name (its path relative to the
  directory given) picks the vehicle key (group ``vehicle`` if named, else
  group 1, else the whole match); by default every file is its own vehicle.
  A vehicle's logs are ordered by their first timestamp (then by name).
* :func:`replay_vehicle` -- the Dask task: :func:`gbe_filters.replay.logreplay.replay_logs`
  (exactly the ``gbe replay`` pipeline) over one vehicle's logs with its own
  estimator.  It is *pure*: it reads its logs, writes nothing and returns a
  plain dict (summary, per-log bad lines, posterior theta and covariance per
  regime, or the error), so Dask may run it again after a failure (``retries``)
  or after its worker died (the scheduler reschedules tasks of a lost worker).
  A user error in one vehicle's input (unreadable log ...) is returned as that
  vehicle's ``error`` instead of failing the fleet.
* :func:`run_dask` / :func:`run_sequential` -- all vehicles on a Dask cluster,
  or one after another in this process (the reference the fleet must equal).
* :func:`summarise` -- fleet prior (:func:`gbe_filters.filters.fleet.fleet_prior`) and
  outlier report (:func:`gbe_filters.filters.fleet.outlier_report`) from the results;
  :func:`write_outputs` writes them.

Workers need gbe-filters installed and the logs at the same paths (a shared
file system on a cluster); a ``LocalCluster`` on this machine has both.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import math
import os
import re
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from gbe_filters.drivers.pycan_log import PYTHON_CAN_SUFFIXES
from gbe_filters.errors import FleetInputError, GbeError
from gbe_filters.files.fileio import check_regular

from .config import ReplayConfig

logger = logging.getLogger(__name__)

LOG_SUFFIXES = (".log", ".candump") + PYTHON_CAN_SUFFIXES
"""File names taken from a directory (each also with ``.gz``)."""
DEFAULT_RETRIES = 3
CHUNK_BYTES = 1 << 20
"""Bytes of log per chunk in a fleet task.  Results do not depend on it (the reader, decoder and
segmenter are chunk-invariant, bit for bit); 1 MiB keeps a chunk's arrays closer to a core's
cache than ``gbe replay``'s 8 MiB: about 10% less CPU time measured here."""
TASK_PREFIX = "gbe-fleet-replay"


# -- grouping ---------------------------------------------------------------------------
def _is_log_name(name: str) -> bool:
    n = name.lower()
    if n.endswith(".gz"):
        n = n[:-3]
    return not name.startswith(".") and n.endswith(LOG_SUFFIXES)


def find_logs(inputs: Sequence[str | os.PathLike[str]]) -> list[tuple[str, str]]:
    """(absolute path, name the vehicle key is matched on) of every log; raises :class:`~gbe_filters.errors.FleetInputError`."""
    out: list[tuple[str, str]] = []
    seen: set[str] = set()
    for item in map(os.fspath, inputs):  # type: ignore[arg-type]  # mypy cannot resolve the overload over a union
        if os.path.isdir(item):
            found = sorted(
                os.path.join(d, f) for d, _, files in os.walk(item) for f in files if _is_log_name(f)
            )
            if not found:
                raise FleetInputError(
                    f"{item}: no logs in this directory (looked for {', '.join(LOG_SUFFIXES)}[.gz])"
                )
            pairs = [(p, os.path.relpath(p, item)) for p in found]
        elif os.path.isfile(item):
            pairs = [(item, os.path.basename(item))]
        else:
            raise FleetInputError(f"{item}: no such file or directory")
        for p, rel in pairs:
            check_regular(p, "log", FleetInputError)  # a FIFO or a link to a device is refused, never read
            real = os.path.realpath(p)
            if real in seen:
                logger.warning("%s: the same log as one given before: replayed once", p)
                continue
            seen.add(real)
            out.append((os.path.abspath(p), rel.replace(os.sep, "/")))
    if not out:
        raise FleetInputError("no logs given")
    return out


def _strip_suffix(name: str) -> str:
    n = name[:-3] if name.lower().endswith(".gz") else name
    stem, ext = os.path.splitext(n)
    return stem if ext else n


def vehicle_of(name: str, pattern: re.Pattern | None) -> str:
    """Vehicle key of a log name (see the module docstring); raises :class:`~gbe_filters.errors.FleetInputError`."""
    if pattern is None:
        return _strip_suffix(name)
    m = pattern.search(name)
    if m is None:
        raise FleetInputError(f"{name}: does not match the vehicle key {pattern.pattern!r}")
    if "vehicle" in pattern.groupindex:
        key = m.group("vehicle")
    elif pattern.groups:
        key = m.group(1)
    else:
        key = m.group(0)
    if not key:
        raise FleetInputError(f"{name}: the vehicle key {pattern.pattern!r} matches an empty string")
    return key


def compile_key(regex: str | None) -> re.Pattern | None:
    """The ``--vehicle-key`` pattern; raises :class:`~gbe_filters.errors.FleetInputError` on a bad regex."""
    if regex is None:
        return None
    try:
        return re.compile(regex)
    except re.error as exc:
        raise FleetInputError(f"vehicle key {regex!r} is not a valid regular expression ({exc})") from None


def log_start(path: str) -> float:
    """Timestamp of a log's first frame; inf if it has none or cannot be read.

    An unreadable log sorts last here; its vehicle's task then reports the error.
    """
    from gbe_filters.drivers.candump import CandumpReader
    from gbe_filters.drivers.pycan_log import is_candump

    try:
        if is_candump(path):
            for frames in CandumpReader(path, chunk_bytes=1 << 16):
                if len(frames):
                    return float(frames.t[0])
            return math.inf
        import can

        with can.LogReader(path) as reader:
            for msg in reader:
                return float(msg.timestamp)
    except Exception:  # python-can readers raise many types on bad files; the replay task reports it
        return math.inf
    return math.inf


def group_logs(inputs: list[str | os.PathLike], vehicle_key: str | None = None) -> dict[str, list[str]]:
    """Vehicle key -> its logs in time order (vehicles sorted by key).

    Without ``vehicle_key`` every file is a vehicle, keyed by its name without
    the log suffix (by its path where two names collide).
    """
    pattern = compile_key(vehicle_key)
    logs = find_logs(inputs)
    keys = [vehicle_of(rel, pattern) for _, rel in logs]
    if pattern is None:
        counts = Counter(keys)
        keys = [_strip_suffix(p) if counts[k] > 1 else k for k, (p, _) in zip(keys, logs)]
    groups: dict[str, list[str]] = {}
    for k, (p, _) in zip(keys, logs):
        groups.setdefault(k, []).append(p)
    out = {}
    for k in sorted(groups):  # a vehicle of one log is not opened here (3,000 logs: 6 s less)
        g = groups[k]
        out[k] = sorted(g, key=lambda p: (log_start(p), p)) if len(g) > 1 else g
    return out


# -- the task -----------------------------------------------------------------------------
def _rows_csv(rows: list[dict]) -> str:
    from .tracker import format_rows

    return format_rows(rows, header=True)


def replay_vehicle(
    vehicle: str, logs: list[str], config: ReplayConfig, keep_rows: bool = False
) -> dict[str, Any]:
    """Replay one vehicle's logs (in the order given) with its own estimator; pure and retry-safe.

    Returns ``{"vehicle", "logs", "summary", "posterior", "rows_csv", "error"}``;
    ``error`` is None or a one-line message (then the others are empty).
    """
    from gbe_filters.filters.fleet import VehiclePosterior

    from .logreplay import replay_logs

    try:
        res = replay_logs(logs, config, keep_rows=keep_rows)
    except GbeError as exc:
        return _error_record(vehicle, logs, str(exc))
    return {
        "vehicle": vehicle,
        "logs": res.logs,
        "summary": res.summary,
        "posterior": VehiclePosterior.from_online(vehicle, res.online).to_dict(),
        "rows_csv": _rows_csv(res.rows) if keep_rows else None,
        "error": None,
    }


def fleet_config(config: ReplayConfig) -> ReplayConfig:
    """``config`` for workers: file paths made absolute (workers may run elsewhere), 1 MiB chunks.

    A bundled profile name stays a name.  The ``imm`` estimator runs without
    its link groups (unless ``config.online.imm`` is given): the fleet fuses and
    compares the vehicles' sub-parameters (theta, P), so each vehicle must
    learn all of its deviation there -- a dragging brake learnt partly as less
    regeneration and a higher base power would hide from the outlier report.
    """
    prof = config.decoder.profile
    profile = os.path.abspath(prof) if os.path.exists(prof) else prof
    decoder = replace(
        config.decoder, profile=profile, dbc=tuple(os.path.abspath(x) for x in config.decoder.dbc)
    )
    model = None if config.model is None else os.path.abspath(config.model)
    online = config.online
    if online.estimator == "imm" and online.imm is None:
        online = replace(online, imm={"link_groups": []})
    return replace(config, decoder=decoder, model=model, chunk_bytes=CHUNK_BYTES, online=online)


def check_config(config: ReplayConfig) -> None:
    """Build the pipeline once here, so a bad profile, DBC or model is a one-line error before any task runs."""
    from .pipeline import build_pipeline

    build_pipeline(config)


def task_key(vehicle: str, logs: list[str], config: ReplayConfig, keep_rows: bool) -> str:
    """Deterministic Dask key of a vehicle task (changes when a log file or a setting changes)."""
    from dask.base import tokenize

    ident: list[tuple[str, int | None, int | None]] = []
    for p in logs:
        try:
            st = os.stat(p)
            ident.append((p, st.st_size, st.st_mtime_ns))
        except (OSError, ValueError):  # missing, or a path no file can have (a NUL byte)
            ident.append((p, None, None))
    return (
        f"{TASK_PREFIX}-{tokenize(vehicle, ident, json.dumps(config.settings(), sort_keys=True), keep_rows)}"
    )


def run_sequential(groups: dict[str, list[str]], config: ReplayConfig, keep_rows: bool = False) -> list[dict]:
    """Every vehicle in turn in this process (the reference for :func:`run_dask`)."""
    return [replay_vehicle(v, logs, config, keep_rows) for v, logs in groups.items()]


def _error_record(vehicle: str, logs: list[str], error: str) -> dict[str, Any]:
    """A vehicle's result that failed: its logs, no summary or posterior, the error in one line."""
    return {
        "vehicle": vehicle,
        "logs": [{"path": p} for p in logs],
        "summary": None,
        "posterior": None,
        "rows_csv": None,
        "error": error,
    }


def _task_failure(exc: BaseException | None) -> str:
    msg = str(exc).splitlines()[0] if str(exc) else ""
    return f"task failed ({type(exc).__name__}: {msg})"


def run_dask(
    groups: dict[str, list[str]],
    config: ReplayConfig,
    client,
    retries: int = DEFAULT_RETRIES,
    keep_rows: bool = False,
    on_submitted: Callable[[list], None] | None = None,
) -> list[dict]:
    """Every vehicle as one Dask task on ``client``'s cluster; results in vehicle order.

    A task that raises is retried ``retries`` times; a task whose worker dies is
    rescheduled by the scheduler (up to ``distributed.scheduler.allowed-failures``
    times).  A task that still fails becomes that vehicle's ``error``.
    ``on_submitted(futures)`` is called once the tasks are submitted (e.g. to show progress).
    """
    from dask.distributed import wait

    vehicles = list(groups)
    logs = [groups[v] for v in vehicles]
    keys = [task_key(v, lg, config, keep_rows) for v, lg in zip(vehicles, logs)]
    futures = client.map(
        replay_vehicle,
        vehicles,
        logs,
        [config] * len(vehicles),
        [keep_rows] * len(vehicles),
        key=keys,
        pure=True,
        retries=int(retries),
    )
    try:
        if on_submitted is not None:
            on_submitted(futures)
        wait(futures)
        out = []
        for v, lg, fut in zip(vehicles, logs, futures):
            if fut.status == "finished":
                out.append(fut.result())
            else:
                out.append(_error_record(v, lg, _task_failure(fut.exception())))
                logger.warning("fleet task of vehicle %s failed: %s", v, out[-1]["error"])
        return out
    finally:
        client.cancel(futures)


def worker_environ() -> dict[str, Any]:
    """Dask's environment for new worker processes, without ``MALLOC_TRIM_THRESHOLD_``.

    Dask's nanny sets ``MALLOC_TRIM_THRESHOLD_=65536`` by default, which also
    freezes glibc's mmap threshold at 128 KiB: every numpy temporary above it is
    mapped and unmapped again.  The replay makes many such temporaries and ran
    ~45% slower with it (2.15 s -> 3.1 s CPU on 6 logs here), so our
    ``LocalCluster`` leaves it out.  On your own cluster, set
    ``distributed.nanny.pre-spawn-environ`` the same way.
    """
    import dask

    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}) or {})
    env.pop("MALLOC_TRIM_THRESHOLD_", None)
    return env


@contextlib.contextmanager
def dask_client(
    scheduler: str | None = None, workers: int = 2, processes: bool = True, timeout_s: float = 30.0
):
    """A Dask client: of a new ``LocalCluster`` (``workers`` single-threaded worker processes,
    environment :func:`worker_environ`) or of ``scheduler``."""
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=timeout_s)
        except (OSError, TimeoutError, ValueError) as exc:
            raise FleetInputError(
                f"cannot connect to Dask scheduler {scheduler} ({type(exc).__name__}: {exc})"
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    if workers < 1:
        raise FleetInputError(f"workers must be >= 1, got {workers}")
    with dask.config.set(
        {"distributed.nanny.pre-spawn-environ": worker_environ()}
    ):  # also for restarted workers
        cluster = LocalCluster(
            n_workers=int(workers),
            threads_per_worker=1,
            processes=processes,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        try:
            client = Client(cluster)
            try:
                yield client
            finally:
                client.close()
        finally:
            cluster.close()


# -- fleet summary ------------------------------------------------------------------------
@dataclass
class FleetResult:
    """Per-vehicle results, the fleet prior and the outlier report."""

    vehicles: list[dict[str, Any]]
    prior: Any = None  # gbe_filters.filters.fleet.FleetPrior or None
    outliers: list[Any] = field(default_factory=list)  # OutlierRow
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> list[dict[str, Any]]:
        return [v for v in self.vehicles if v["error"] is None]

    @property
    def errors(self) -> list[dict[str, str]]:
        return [
            {"vehicle": v["vehicle"], "error": v["error"]} for v in self.vehicles if v["error"] is not None
        ]

    def posteriors(self):
        from gbe_filters.filters.fleet import VehiclePosterior

        return [VehiclePosterior.from_dict(v["posterior"]) for v in self.ok]


def summarise(
    results: list[dict[str, Any]],
    base_model=None,
    spread: str = "dl",
    alpha: float = 0.01,
    min_updates: int = 1,
    keep_outliers: bool = False,
    settings: dict[str, Any] | None = None,
) -> FleetResult:
    """Outlier report and fleet prior from :func:`run_dask` / :func:`run_sequential` results.

    Vehicles flagged as outliers in a regime are left out of that regime's
    prior unless ``keep_outliers`` (a dragging brake should not shape the prior
    of new vehicles).
    """
    from gbe_filters.filters.fleet import fleet_prior, outlier_report

    res = FleetResult(list(results), settings=dict(settings or {}))
    posts = res.posteriors()
    if not posts:
        raise FleetInputError(
            "no vehicle was replayed successfully: "
            + "; ".join(f"{e['vehicle']}: {e['error']}" for e in res.errors[:3])
        )
    res.outliers = outlier_report(posts, spread=spread, alpha=alpha, min_updates=min_updates)
    exclude: dict[str, set[str]] = {}
    if not keep_outliers:
        for o in res.outliers:
            if o.flagged:
                exclude.setdefault(o.regime, set()).add(o.vehicle)
    res.prior = fleet_prior(posts, base_model, spread=spread, min_updates=min_updates, exclude=exclude)
    return res


_SUMMARY_COLUMNS = (
    "frames",
    "segments",
    "segments_updated",
    "distance_m",
    "energy_out_j",
    "mean_abs_rel_error",
    "mean_abs_rel_error_after_warmup",
)
"""The columns of ``vehicles.csv`` copied from each vehicle's replay summary."""

VEHICLE_CSV_COLUMNS = (
    "vehicle",
    "logs",
    *_SUMMARY_COLUMNS,
    "bad_lines",
    "d2_main",
    "df_main",
    "p_main",
    "outlier_main",
    "d2_tail",
    "p_tail",
    "outlier_tail",
    "error",
)


def vehicle_rows(res: FleetResult) -> list[dict[str, Any]]:
    """One flat row per vehicle (the ``vehicles.csv`` columns plus main-regime theta by name)."""
    from gbe_filters.model.greybox import PARAM_NAMES

    out_by = {(o.vehicle, o.regime): o for o in res.outliers}
    rows = []
    for v in res.vehicles:
        s = v["summary"] or {}
        row: dict[str, Any] = {"vehicle": v["vehicle"], "logs": len(v["logs"]), "error": v["error"] or ""}
        for k in _SUMMARY_COLUMNS:
            row[k] = s.get(k)
        row["bad_lines"] = (s.get("bad_lines") or {}).get("total")
        for r in ("main", "tail"):
            o = out_by.get((v["vehicle"], r))
            row[f"d2_{r}"] = None if o is None else o.d2
            row[f"p_{r}"] = None if o is None else o.p_value
            row[f"outlier_{r}"] = None if o is None else int(o.flagged)
            if r == "main":
                row["df_main"] = None if o is None else o.df
        th = (v["posterior"] or {}).get("theta", {}).get("main", {})
        row.update({f"theta_{n}": th.get(n) for n in PARAM_NAMES})
        rows.append(row)
    return rows


def summary_dict(res: FleetResult, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``gbe fleet --json`` object."""
    prior = res.prior
    out: dict[str, Any] = {
        "vehicles": len(res.vehicles),
        "vehicles_ok": len(res.ok),
        "logs": sum(len(v["logs"]) for v in res.vehicles),
        "frames": sum((v["summary"] or {}).get("frames", 0) for v in res.vehicles),
        "segments": sum((v["summary"] or {}).get("segments", 0) for v in res.vehicles),
        "errors": res.errors,
        "fleet_prior": None
        if prior is None
        else {
            "theta": prior.model.theta_dict("main"),
            "theta_tail": prior.model.theta_dict("tail"),
            "vehicles_used": prior.vehicles_used,
            "metadata": prior.model.metadata.get("fleet_prior"),
        },
        "outliers": [o.to_dict() for o in res.outliers if o.flagged],
        "per_vehicle": vehicle_rows(res),
    }
    out.update(extra or {})
    return out


def _json_default(x):
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_outputs(res: FleetResult, out_dir: str | os.PathLike, summary: dict[str, Any]) -> dict[str, str]:
    """Write ``fleet_prior.json`` (a model file), ``vehicles.csv``, ``vehicles.json``, ``fleet.json``
    (the summary, with ``summary["outputs"]`` set to the paths) and, where rows were kept,
    ``segments/<vehicle>.csv``; every file atomically."""
    from gbe_filters.files.atomic import write_atomic
    from gbe_filters.model.greybox import PARAM_NAMES

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FleetInputError(f"cannot create output directory {out} ({exc.strerror or exc})") from None
    paths: dict[str, str] = {}

    def write(name: str, text: str) -> None:
        p = out / name
        p.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(p, text)
        paths[name] = str(p)

    if res.prior is not None:
        res.prior.save(out / "fleet_prior.json")
        paths["fleet_prior.json"] = str(out / "fleet_prior.json")
    rows = vehicle_rows(res)
    buf = io.StringIO()
    cols = VEHICLE_CSV_COLUMNS + tuple(f"theta_{n}" for n in PARAM_NAMES)
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(
            {
                k: ("" if r.get(k) is None else repr(r[k]) if isinstance(r.get(k), float) else r[k])
                for k in cols
            }
        )
    write("vehicles.csv", buf.getvalue())
    out_by: dict[str, list] = {}
    for o in res.outliers:
        out_by.setdefault(o.vehicle, []).append(o.to_dict())
    per = [
        {**{k: v for k, v in rec.items() if k != "rows_csv"}, "outliers": out_by.get(rec["vehicle"], [])}
        for rec in res.vehicles
    ]
    write("vehicles.json", json.dumps(per, default=_json_default))
    names = file_names([rec["vehicle"] for rec in res.vehicles])
    for rec in res.vehicles:
        if rec.get("rows_csv"):
            write(f"segments/{names[rec['vehicle']]}.csv", rec["rows_csv"])
    paths["fleet.json"] = str(out / "fleet.json")
    summary["outputs"] = dict(paths)
    write("fleet.json", json.dumps(summary, default=_json_default))
    return paths


def _safe(key: str) -> str:
    """A vehicle key as a file name."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", key).strip("._")
    return s or "vehicle"


def file_names(keys: Sequence[str]) -> dict[str, str]:
    """A file name per vehicle key, unique: keys that make the same :func:`_safe` name (``car 1``, ``car+1``,
    ``car_1``) each get a short hash of the key appended, case-insensitively (for case-folding disks)."""
    import hashlib

    by: dict[str, list[str]] = {}
    for k in dict.fromkeys(keys):
        by.setdefault(_safe(k).lower(), []).append(k)
    out = {}
    for group in by.values():
        for k in group:
            out[k] = (
                _safe(k) if len(group) == 1 else f"{_safe(k)}-{hashlib.sha256(k.encode()).hexdigest()[:8]}"
            )
    return out
