"""Estimator comparisons on real logs: every estimator on the same segments, one table, one plot.

:func:`compare_logs` (``gbe compare --logs``; ``compare_estimators(logs=...)`` reaches it) replays a
car's logs, in the given order, through several online estimators at once.  Each log is read and
segmented **once** (:class:`~gbe_filters.drivers.segmenter.Segmenter`: the segments do not depend on
the estimator), and every estimator's :class:`~gbe_filters.replay.tracker.OnlineTracker` sees the same
segments, predicts each before its update and each trip before it starts -- exactly what a separate
``gbe replay`` of that estimator computes (``tests/test_compare_logs.py`` checks it to 1e-12).

Metrics per estimator (:data:`METRICS`; the names of the JSON, the CSV and the table):

``segment_wape``
    ``sum |P - M| / sum |M|`` over every segment with a prediction (P predicted before the segment's
    update, M measured).
``trip_ahead_error``, ``trip_ahead_bias``
    Over the trips after the first, each trip predicted before it starts (nothing learnt inside it):
    ``sum |P - M| / sum |M|`` and ``sum (P - M) / sum |M|``.
``trip_ahead_median_1kwh``
    The median of ``|P / M - 1|`` over those trips of at least 1 kWh (``trips_1kwh``).
``trip_coverage_90``
    The fraction of those trips inside their 90 % interval (``P +- 1.645 predicted_ahead_std_j``).
``segment_coverage_90``, ``nis_mean``
    The same for the segments after the first trip, and their mean normalised innovation squared
    (nominal 0.90 and 1).
``updates_accepted``, ``updates_rejected``
    Segments the estimator learnt from, and segments it refused (its outlier gate; a frozen
    estimator's ``none`` refuses nothing, it never learns).
``update_us``
    Microseconds per segment (prepare, predict, update) measured apart from the replay: all
    estimators in this process, warmed up on the same segments, then timed in turns over
    :data:`TIMING_REPEATS` repetitions (the median), so that run order and a cold start do not
    decide it.

Estimators named by kind (``imm``, ``rls``, ``kf``, ``kf-rw``, ``none``, a plug-in's name) run in
``workers`` processes, each reading the logs itself; results are identical to a sequential run.
Estimator objects and factories (the Python API) run in this process.
"""

from __future__ import annotations

import copy
import csv
import io
import logging
import math
import os
import tempfile
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gbe_filters.compare.run import own_copy
from gbe_filters.drivers.frames import LineStats
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import InputError
from gbe_filters.filters.online import EstimatorSpec
from gbe_filters.filters.protocol import is_estimator
from gbe_filters.filters.registry import estimator_kinds
from gbe_filters.model.curve import REFERENCE_SPEEDS_KMH, consumption_change

from .config import ReplayConfig
from .logreplay import LogFrames, log_labels
from .pipeline import build_pipeline, summarize

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

logger = logging.getLogger(__name__)

DEFAULT_LOG_ESTIMATORS = ("imm", "rls", "kf", "kf-rw", "none")
"""What ``gbe compare --logs`` compares by default."""

METRICS = (
    "segments",
    "segment_wape",
    "trip_ahead_error",
    "trip_ahead_bias",
    "trip_ahead_median_1kwh",
    "trips_1kwh",
    "trip_coverage_90",
    "segment_coverage_90",
    "nis_mean",
    "updates_accepted",
    "updates_rejected",
    "update_us",
)
"""The table's columns (module docstring)."""

TIMING_SEGMENTS = 300
"""Segments (the first of the logs) each estimator is timed on."""
TIMING_REPEATS = 5
"""Timed repetitions per estimator, in turns; the median is reported."""
SAME_REL = 1e-9
"""Two estimators whose every trip-ahead and segment figure agree to this are reported as the same."""


@dataclass
class LogRun:
    """One estimator's replay of the logs.

    ``summary`` is what ``gbe replay --json`` reports for it (``trips`` inside); ``corrections`` per
    trip the change of the model's consumption at :data:`REFERENCE_SPEEDS_KMH` against the prior, as
    the model stood before the trip (the model that predicted it ahead).
    """

    name: str
    summary: dict[str, Any]
    corrections: list[dict[str, float]]
    update_us: float | None = None
    same_as: str | None = None
    frozen: int = 0

    def metrics(self) -> dict[str, Any]:
        s = self.summary
        ta = s.get("trip_ahead") or {}
        c = s.get("consistency") or {}
        return {
            "segments": s.get("segments_with_prediction"),
            "segment_wape": s.get("wape"),
            "trip_ahead_error": ta.get("energy_weighted_error"),
            "trip_ahead_bias": ta.get("bias"),
            "trip_ahead_median_1kwh": ta.get("median_error_1kwh"),
            "trips_1kwh": ta.get("trips_1kwh"),
            "trip_coverage_90": ta.get("coverage_90"),
            "segment_coverage_90": c.get("coverage_90"),
            "nis_mean": c.get("nis_mean"),
            "updates_accepted": s.get("segments_updated"),
            "updates_rejected": (s.get("segments_rejected_by") or {}).get("estimator_rejected", 0)
            - self.frozen,
            "update_us": self.update_us,
        }


@dataclass
class LogComparison:
    """Result of :func:`compare_logs`: one :class:`LogRun` per estimator, the table as text, JSON, CSV, a plot."""

    logs: list[str]
    runs: dict[str, LogRun] = field(default_factory=dict)
    vehicle: str = ""
    profile: str = ""
    workers: int = 1
    elapsed_s: float = 0.0

    def to_dict(self, summaries: bool = False) -> dict[str, Any]:
        """JSON-ready: the metrics per estimator (``same_as`` where two coincide), and the per-trip figures."""
        first = next(iter(self.runs.values()), None)
        return {
            "logs": list(self.logs),
            "vehicle": self.vehicle,
            "profile": self.profile,
            "workers": self.workers,
            "elapsed_s": self.elapsed_s,
            "distance_m": first.summary.get("distance_m") if first else None,
            "metrics": list(METRICS),
            "estimators": {
                n: {
                    **r.metrics(),
                    "same_as": r.same_as,
                    "trips": [_trip_row(t) for t in r.summary.get("trips", [])],
                    "corrections": r.corrections,
                    **({"summary": r.summary} if summaries else {}),
                }
                for n, r in self.runs.items()
            },
        }

    def to_csv(self) -> str:
        """The table as CSV: one row per estimator, the columns ``estimator``, :data:`METRICS`, ``same_as``."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["estimator", *METRICS, "same_as"])
        for n, r in self.runs.items():
            m = r.metrics()
            w.writerow([n, *("" if m[k] is None else repr(m[k]) for k in METRICS), r.same_as or ""])
        return buf.getvalue()

    def table(self) -> str:
        """The table as text (percentages, one estimator a row)."""

        def pct(x: Any, sign: bool = False) -> str:
            return "-" if x is None else (f"{100 * x:+.2f}%" if sign else f"{100 * x:.2f}%")

        first = next(iter(self.runs.values()), None)
        km = (first.summary.get("distance_m") or 0.0) / 1000.0 if first else 0.0
        trips = len(first.summary.get("trips", [])) if first else 0
        head = (
            f"{len(self.logs)} logs, {trips} trips, {km:.1f} km ({self.vehicle or 'model vehicle'}, "
            f"profile {self.profile}); "
            + (
                "trips after the first predicted ahead\n"
                if trips > 1
                else "one trip: none is predicted ahead (each log is a trip; give several)\n"
            )
        )
        cols = ("estimator", "seg WAPE", "trip-ahead", "bias", "median>=1kWh", "trips in 90%",
                "segs in 90%", "NIS", "updated", "rejected", "us/update")  # fmt: skip
        rows: list[tuple[str, ...]] = []
        for n, run in self.runs.items():
            m = run.metrics()
            rows.append(
                (
                    n + (f" (= {run.same_as})" if run.same_as else ""),
                    pct(m["segment_wape"]),
                    pct(m["trip_ahead_error"]),
                    pct(m["trip_ahead_bias"], sign=True),
                    pct(m["trip_ahead_median_1kwh"]),
                    pct(m["trip_coverage_90"]),
                    pct(m["segment_coverage_90"]),
                    "-" if m["nis_mean"] is None else f"{m['nis_mean']:.2f}",
                    str(m["updates_accepted"]),
                    str(m["updates_rejected"]),
                    "-" if m["update_us"] is None else f"{m['update_us']:.0f}",
                )
            )
        widths = [max(len(c), *(len(row[i]) for row in rows)) for i, c in enumerate(cols)]
        lines = [
            "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cols, widths)))
        ]
        for row in rows:
            lines.append(
                "  ".join(x.ljust(w) if i == 0 else x.rjust(w) for i, (x, w) in enumerate(zip(row, widths)))
            )
        return head + "\n".join(lines)

    def figure(self) -> Figure:
        """Measured vs predicted-ahead energy per trip, the trip-ahead error over the trips, the learnt consumption.

        Estimators whose results coincide are drawn with their own markers, sizes and a small offset,
        and named together in the legend (``rls = kf``).
        """
        from matplotlib.figure import Figure

        fig = Figure(figsize=(9.0, 11.0), layout="constrained")
        ax1, ax2, ax3 = fig.subplots(3, 1)
        markers = ("o", "s", "^", "D", "v", "P", "X", "*")
        names = list(self.runs)
        for i, (n, r) in enumerate(self.runs.items()):
            twins = [m for m in names if self.runs[m].same_as == n]
            label = " = ".join([n, *twins])
            if r.same_as:
                label = f"{n} (= {r.same_as})"
            mk, size = markers[i % len(markers)], 9.0 - 1.2 * (i % 5)
            style = {
                "marker": mk,
                "markersize": size,
                "markerfacecolor": "none",
                "label": label,
                "color": f"C{i}",
            }
            trips = r.summary.get("trips", [])
            later = [t for t in trips[1:] if t.get("predicted_ahead_j") is not None]
            m = np.array([t["measured_j"] for t in later]) / 3.6e6
            p = np.array([t["predicted_ahead_j"] for t in later]) / 3.6e6
            ax1.plot(m, p, linestyle="none", **style)
            k = np.arange(2, len(later) + 2) + 0.08 * (i - (len(names) - 1) / 2)  # offsets keep twins visible
            cum = np.cumsum(np.abs(p - m)) / np.maximum(np.cumsum(np.abs(m)), 1e-12)
            ax2.plot(k, 100 * cum, linewidth=1.0, **style)
            if r.corrections:
                kk = np.arange(1, len(r.corrections) + 1) + 0.08 * (i - (len(names) - 1) / 2)
                for j, v in enumerate(REFERENCE_SPEEDS_KMH):
                    key = f"{v:g}_kmh"
                    ax3.plot(
                        kk,
                        [100 * c[key] for c in r.corrections],
                        linewidth=1.0,
                        linestyle="-" if j == 0 else "--",
                        **{**style, "label": f"{label}, {v:g} km/h"},
                    )
        lo = min([*ax1.get_xlim(), *ax1.get_ylim()])
        hi = max([*ax1.get_xlim(), *ax1.get_ylim()])
        ax1.plot([lo, hi], [lo, hi], color="0.5", linewidth=0.8, label="predicted = measured")
        ax1.set_xlabel("measured trip energy (kWh)")
        ax1.set_ylabel("trip energy predicted ahead (kWh)")
        ax1.set_title("each trip predicted before it starts (trips after the first)")
        ax2.set_xlabel("trip (in the order replayed)")
        ax2.set_ylabel("energy-weighted trip-ahead error so far (%)")
        ax3.set_xlabel("trip (the model as it stood before it)")
        ax3.set_ylabel("learnt consumption change vs prior (%)")
        ax3.set_title("flat road, no wind, 15 C, the vehicle's driving mass")
        for ax in (ax1, ax2, ax3):
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
        return fig

    def plot(self, path: str | os.PathLike) -> Path:
        """Write :meth:`figure` to ``path`` (PNG, SVG, PDF by extension) atomically."""
        from gbe_filters.files.atomic import save_figure

        save_figure(self.figure(), path, inputs=self.logs)
        return Path(path)


def _trip_row(t: dict[str, Any]) -> dict[str, Any]:
    return {
        k: t.get(k)
        for k in (
            "log",
            "distance_m",
            "measured_j",
            "predicted_j",
            "predicted_ahead_j",
            "predicted_ahead_std_j",
        )
    }


def _config(config: ReplayConfig, kind: str, imm: Mapping[str, Any] | None) -> ReplayConfig:
    """``config`` for the estimator ``kind`` (``imm``: with the ``imm`` settings, when given)."""
    online = replace(config.online, estimator=kind)
    if kind == "imm" and imm is not None:
        online = replace(online, imm={**(config.online.imm or {}), **imm})
    return replace(config, online=online)


def _replay_group(
    paths: Sequence[str],
    configs: Mapping[str, ReplayConfig],
    specs: Mapping[str, EstimatorSpec | None],
    keep_segments: int = 0,
) -> tuple[dict[str, dict[str, Any]], list[Any], list[str]]:
    """Several estimators over the logs, each log read and segmented once (per group of equal segmenters).

    Returns per estimator ``{"summary", "corrections"}``, the first ``keep_segments`` segments, and the logs
    from which nothing usable was read (no row, no decoded frame).
    """
    pipes = {n: build_pipeline(configs[n], estimator=specs.get(n)) for n in configs}
    groups: list[list[str]] = []
    for n, p in pipes.items():  # estimators whose segmenters agree share one (a continued state may not)
        for g in groups:
            lead = pipes[g[0]]
            if (lead.segmenter.trace, lead.segmenter.config) == (p.segmenter.trace, p.segmenter.config):
                g.append(n)
                break
        else:
            groups.append([n])
    out: dict[str, dict[str, Any]] = {}
    kept: list[Any] = []
    unusable: list[str] = []
    for g in groups:
        lead = pipes[g[0]]
        corr: dict[str, list[dict[str, float]]] = {n: [] for n in g}
        total = LineStats()
        for path, name in zip(map(os.fspath, paths), log_labels(paths)):
            frames = LogFrames(path, configs[g[0]].chunk_bytes, None, LineStats(), lead.csv_profile)
            decoded = lead.decoder.stats.frames_decoded if lead.decoder is not None else 0
            for n in g:  # CanPipeline.start_trip, for every tracker on the one segmenter
                pipes[n].tracker.start_trip(name, lead.segmenter.totals)
                corr[n].append(consumption_change(pipes[n].online.current_model(), pipes[n].online.model))
            lead.segmenter.rebase()
            if lead.decoder is not None:
                lead.decoder.new_log()
            for chunk in frames:
                tel = chunk if isinstance(chunk, Telemetry) else lead.decoder.decode(chunk)  # type: ignore[union-attr]
                segs = lead.segmenter.push(tel)
                if len(kept) < keep_segments:
                    kept.extend(segs[: keep_segments - len(kept)])
                for n in g:
                    pipes[n].tracker.process_many(segs)
            total.merge(frames.stats)
            n_read = frames.reader.rows if frames.csv else lead.decoder.stats.frames_decoded - decoded  # type: ignore[union-attr]
            if not n_read and g is groups[0]:
                unusable.append(path)
        for n in g:
            est = pipes[n].online.stats()["estimators"]
            out[n] = {
                "summary": summarize(lead.segmenter, pipes[n].tracker, lead.decoder, total),
                "corrections": corr[n],
                "frozen": sum(int((c.get("rejected_by") or {}).get("frozen", 0)) for c in est.values()),
            }
        keep_segments = 0  # the first group's segments are the timing sample
    return out, kept, unusable


def _worker(paths: list[str], configs: dict[str, ReplayConfig]) -> dict[str, dict[str, Any]]:
    return _replay_group(paths, configs, {})[0]


def _refuse_unusable(unusable: list[str], n_logs: int, profile: str) -> None:
    if unusable:
        raise InputError(
            f"{unusable[0]}: nothing usable read with profile {profile}"
            + (f" ({len(unusable)} of {n_logs} logs)" if len(unusable) > 1 else "")
            + "; a comparison needs every log's data: check --profile (gbe replay names the closest one)"
        )


def time_updates(
    configs: Mapping[str, ReplayConfig],
    specs: Mapping[str, EstimatorSpec | None],
    segments: Sequence[Any],
    repeats: int = TIMING_REPEATS,
) -> dict[str, float | None]:
    """Microseconds per segment of each estimator on the same ``segments`` (module docstring: ``update_us``)."""
    if not segments:
        return {n: None for n in configs}
    warm = {}
    for n in configs:
        online = build_pipeline(configs[n], estimator=specs.get(n)).online
        for s in segments:  # warm: caches, first calls, the estimator's own state well past its prior
            online.step(s, update=True)
        warm[n] = online
    times: dict[str, list[float]] = {n: [] for n in configs}
    names = list(configs)
    for r in range(repeats):
        for n in names[r % len(names) :] + names[: r % len(names)]:  # in turns, a new first each repetition
            om = copy.deepcopy(warm[n])
            t0 = time.perf_counter()
            prepared = om.prepare(segments)
            for s, p in zip(segments, prepared):
                om.step(s, update=True, prepared=p)
            times[n].append((time.perf_counter() - t0) / len(segments) * 1e6)
    return {n: float(np.median(v)) for n, v in times.items()}


def _same(a: LogRun, b: LogRun) -> bool:
    ma, mb = a.metrics(), b.metrics()
    for k in METRICS:
        if k == "update_us":
            continue
        x, y = ma[k], mb[k]
        if (x is None) != (y is None) or (
            x is not None and not math.isclose(x, y, rel_tol=SAME_REL, abs_tol=1e-15)
        ):
            return False
    pa = [t.get("predicted_ahead_j") for t in a.summary.get("trips", [])]
    pb = [t.get("predicted_ahead_j") for t in b.summary.get("trips", [])]
    return len(pa) == len(pb) and all(
        (x is None and y is None)
        or (x is not None and y is not None and math.isclose(x, y, rel_tol=SAME_REL))
        for x, y in zip(pa, pb)
    )


def compare_logs(
    logs: Sequence[str | os.PathLike],
    estimators: Sequence[EstimatorSpec] | Mapping[str, EstimatorSpec] = DEFAULT_LOG_ESTIMATORS,
    *,
    config: ReplayConfig | None = None,
    workers: int = 1,
    timing: bool = True,
    imm: Mapping[str, Any] | None = None,
) -> LogComparison:
    """Compare online estimators on the same logs (module docstring).

    Parameters
    ----------
    logs : paths
        One car's logs, replayed in this order (candump, python-can formats or CSV with a CSV profile).
    estimators : names, or a mapping display name -> estimator
        Kind names (``estimator_kinds()``: ``imm``, ``rls``, ``kf``, ``kf-rw``, ``none``, plug-ins), or,
        in a mapping, estimator objects or factories as :class:`~gbe_filters.filters.online.OnlineModel` takes.
    config : ReplayConfig
        Profile, vehicle, model, segmenter and estimator settings, as ``gbe replay`` takes them; its
        ``online.estimator`` is replaced by each estimator's.
    workers : int
        Processes for the estimators given by name (1: all in this process).
    timing : bool
        Measure ``update_us`` (module docstring).
    imm : mapping, optional
        :class:`~gbe_filters.filters.imm.ImmSettings` fields for the estimator ``imm`` (``gbe compare
        --link-groups``), over ``config.online.imm``.

    Returns
    -------
    LogComparison

    Raises
    ------
    InputError
        No logs, no estimators, an unknown name, ``workers < 1``, a log given twice, or a log from which
        nothing usable is read.
    """
    t0 = time.perf_counter()
    config = ReplayConfig() if config is None else config
    paths = [os.fspath(p) for p in logs]
    if not paths:
        raise InputError("no logs to compare on")
    from gbe_filters.files.fileio import check_distinct

    check_distinct(paths)
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise InputError(f"workers must be an integer >= 1, got {workers!r}")
    if isinstance(estimators, str):  # one kind name, not its letters
        estimators = (estimators,)
    items: list[tuple[str, EstimatorSpec]] = (
        list(estimators.items()) if isinstance(estimators, Mapping) else [(s, s) for s in estimators]  # type: ignore[misc]
    )
    if not items:
        raise InputError("no estimators to compare")
    kinds = estimator_kinds()
    named: list[str] = []
    specs: dict[str, EstimatorSpec | None] = {}
    configs: dict[str, ReplayConfig] = {}
    for name, spec in items:
        if not isinstance(name, str) or not name:
            raise InputError(f"estimator names must be non-empty strings (got {name!r}); give a mapping")
        if name in configs:
            raise InputError(f"estimator {name!r} given twice")
        if isinstance(spec, str):
            if spec not in kinds:
                raise InputError(f"unknown estimator {spec!r} (use {', '.join(kinds)})")
            configs[name] = _config(config, spec, imm)
            specs[name] = None
            named.append(name)
        else:  # an object or a factory: this process only, under the config's settings
            configs[name] = config
            # an estimator object (or a mapping regime -> estimator) is copied: the caller's is left as it was
            # (a factory builds anew each time)
            specs[name] = own_copy(spec) if is_estimator(spec) or isinstance(spec, Mapping) else spec
    config.load_model()  # a missing model or vehicle fails here, once; a vehicle's fit is cached for the workers
    tmp: tempfile.TemporaryDirectory | None = None
    try:
        if workers > 1 and named and config.model is None and config.vehicle is not None:
            tmp = tempfile.TemporaryDirectory(
                prefix="gbe-compare-"
            )  # the fitted prior, once, for every worker
            mpath = os.path.join(tmp.name, "prior.json")
            config.load_model().save(mpath)
            configs = {n: replace(c, model=mpath) if specs[n] is None else c for n, c in configs.items()}
        n_proc = min(workers, len(named)) - 1 if named else 0
        remote = [named[i :: n_proc + 1] for i in range(1, n_proc + 1)] if n_proc else []
        far = {n for g in remote for n in g}
        local = {n: c for n, c in configs.items() if n not in far}
        results: dict[str, dict[str, Any]] = {}
        sample: list[Any] = []
        if remote:
            with ProcessPoolExecutor(max_workers=n_proc) as pool:
                futs = [pool.submit(_worker, paths, {n: configs[n] for n in g}) for g in remote]
                res, sample, unusable = _replay_group(paths, local, specs, TIMING_SEGMENTS if timing else 0)
                _refuse_unusable(unusable, len(paths), str(config.decoder.profile))
                results.update(res)
                for f in futs:
                    results.update(f.result())
        else:
            res, sample, unusable = _replay_group(paths, local, specs, TIMING_SEGMENTS if timing else 0)
            _refuse_unusable(unusable, len(paths), str(config.decoder.profile))
            results.update(res)
        us = time_updates(configs, specs, sample) if timing else {}
    finally:
        if tmp is not None:
            tmp.cleanup()
    out = LogComparison(
        logs=paths,
        vehicle=str(config.vehicle or ""),
        profile=str(config.decoder.profile),
        workers=workers,
    )
    for name, _ in items:
        r = results[name]
        out.runs[name] = LogRun(name, r["summary"], r["corrections"], us.get(name), frozen=r["frozen"])
    seen: list[str] = []
    for name, run in out.runs.items():
        run.same_as = next((s for s in seen if _same(out.runs[s], run)), None)
        if run.same_as is None:
            seen.append(name)
    out.elapsed_s = time.perf_counter() - t0
    return out


def compare_estimators_on_logs(
    logs: Sequence[str | os.PathLike],
    estimators: Sequence[EstimatorSpec] | Mapping[str, EstimatorSpec] | None = None,
    *,
    profile: str | None = None,
    vehicle: str | os.PathLike | None = None,
    model: Any = None,
    config: ReplayConfig | None = None,
    workers: int = 1,
    timing: bool = True,
    **online_kwargs: Any,
) -> LogComparison:
    """What :func:`gbe_filters.compare.compare_estimators` runs with ``logs=`` (its entry point).

    ``profile``, ``vehicle`` and ``model`` (a model file or a
    :class:`~gbe_filters.model.greybox.GreyBoxModel`) make the :class:`ReplayConfig` when ``config`` is
    not given (``online_kwargs``: :class:`~gbe_filters.filters.online.OnlineConfig` fields).
    """
    from gbe_filters.drivers.can_decode import DecoderConfig
    from gbe_filters.filters.online import OnlineConfig
    from gbe_filters.model.greybox import GreyBoxModel

    est = DEFAULT_LOG_ESTIMATORS if estimators is None else estimators
    if config is not None:
        if profile is not None or vehicle is not None or model is not None or online_kwargs:
            raise InputError("give either config= or profile/vehicle/model/estimator settings, not both")
        return compare_logs(logs, est, config=config, workers=workers, timing=timing)
    if profile is None:
        raise InputError(
            "comparisons on logs need profile= (the logs' signal profile, as gbe replay takes it)"
        )
    with tempfile.TemporaryDirectory(prefix="gbe-compare-") as tmp:
        if isinstance(model, GreyBoxModel):  # a model in memory: through a file, as gbe replay reads one
            path = os.path.join(tmp, "model.json")
            model.save(path)
            model = path
        cfg = ReplayConfig(
            decoder=DecoderConfig(profile=profile),
            online=OnlineConfig.from_dict(online_kwargs),  # a misspelt setting: one InputError naming it
            model=model,
            vehicle=vehicle,
        )
        return compare_logs(logs, est, config=cfg, workers=workers, timing=timing)
