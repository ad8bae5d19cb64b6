"""Estimator comparisons on the shared real drives: one ``compare_logs`` against one replay per estimator.

For the BMW i3 and the Leaf drives (files in chronological order, as ``bench_realdrives``): the five
estimators imm, rls, kf, kf-rw and none

* through :func:`gbe_filters.replay.compare_logs.compare_logs` (``gbe compare --logs``; 2 processes,
  each log read and segmented once per process), and
* through five separate :func:`~gbe_filters.replay.logreplay.replay_logs` (what five ``gbe replay``
  runs compute), one after the other in this process;

the largest relative difference of any trip-ahead or segment figure between the two (goal <= 1e-12),
and the wall time of the comparison over that of the five replays (goal <= 0.6 on 2 cores).  The
vehicle's prior is fitted before either is timed (both then take it from the in-process cache).
Skipped without ``../shared/realdata``.

Usage: python benchmarks/bench_compare_logs.py [--quick] [--json]
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_realdrives import SETS, chronological
from benchmarks.realdata import bench_main, drives_dir, skipped

ESTIMATORS = ("imm", "rls", "kf", "kf-rw", "none")
FIELDS = ("measured_j", "predicted_j", "predicted_ahead_j", "predicted_ahead_std_j")


def figures(summary: dict) -> dict:
    """The trip-ahead and segment figures a comparison reports, flat (per trip too)."""
    out = {"wape": summary["wape"], "segments_updated": summary["segments_updated"]}
    out.update({f"ahead_{k}": v for k, v in summary["trip_ahead"].items()})
    for k, v in summary["consistency"].items():
        if isinstance(v, list):  # the innovations' autocorrelation at lags 1..3
            out.update({f"consistency_{k}{i + 1}": x for i, x in enumerate(v)})
        elif not isinstance(v, str):
            out[f"consistency_{k}"] = v
    for i, t in enumerate(summary["trips"]):
        out.update({f"trip{i}_{k}": t[k] for k in FIELDS})
    return out


def max_rel_diff(a: dict, b: dict) -> float:
    if a.keys() != b.keys():
        return math.inf
    worst = 0.0
    for k, x in a.items():
        y = b[k]
        if x is None or y is None or isinstance(x, bool):
            if x != y:
                return math.inf
            continue
        den = max(abs(x), abs(y))
        worst = max(worst, abs(x - y) / den if den else 0.0)
    return worst


def run(quick: bool = False) -> dict:
    drives = drives_dir()
    if not drives.is_dir():
        return skipped("compare_logs", drives)
    from gbe_filters.drivers.can_decode import DecoderConfig
    from gbe_filters.filters.online import OnlineConfig
    from gbe_filters.replay.compare_logs import compare_logs
    from gbe_filters.replay.config import ReplayConfig
    from gbe_filters.replay.logreplay import replay_logs

    rows, sets = [], {}
    for name, spec in SETS.items():
        files = chronological(list((drives / name).glob(spec["glob"])), spec["profile"])
        if quick:
            files = files[:4]
        cfg = ReplayConfig(decoder=DecoderConfig(profile=spec["profile"]), vehicle=spec["vehicle"])
        cfg.load_model()  # the fit, cached, out of both timings
        t0 = time.perf_counter()
        res = compare_logs(files, ESTIMATORS, config=cfg, workers=2)
        t_cmp = time.perf_counter() - t0
        t0 = time.perf_counter()
        alone = {
            e: replay_logs(
                files,
                ReplayConfig(decoder=cfg.decoder, online=OnlineConfig(estimator=e), vehicle=cfg.vehicle),
            ).summary
            for e in ESTIMATORS
        }
        t_seq = time.perf_counter() - t0
        diff = max(max_rel_diff(figures(alone[e]), figures(res.runs[e].summary)) for e in ESTIMATORS)
        sets[name] = {"table": res.to_dict()["estimators"], "text": res.table()}
        for k in sets[name]["table"].values():
            k.pop("trips", None)
        rows.append(
            {
                "name": f"{name}: {len(files)} files, five estimators, compare_logs (2 processes) vs five replays",
                "compare_s": round(t_cmp, 2),
                "five_replays_s": round(t_seq, 2),
                "ratio": round(t_cmp / t_seq, 3),
                "goal": "<= 0.6",
                "max_rel_diff": diff,
                "diff_goal": "<= 1e-12",
            }
        )
        for e, r in res.runs.items():
            m = r.metrics()
            row = {"name": f"{name}: {e}" + (f" (= {r.same_as})" if r.same_as else "")}
            for key, k, scale, nd in (
                ("trip_ahead_pct", "trip_ahead_error", 100, 2),
                ("bias_pct", "trip_ahead_bias", 100, 2),
                ("median_1kwh_pct", "trip_ahead_median_1kwh", 100, 2),
                ("trip_cov_pct", "trip_coverage_90", 100, 1),
                ("seg_wape_pct", "segment_wape", 100, 2),
                ("seg_cov_pct", "segment_coverage_90", 100, 1),
                ("nis", "nis_mean", 1, 2),
                ("us_per_update", "update_us", 1, 1),
            ):
                row[key] = None if m[k] is None else round(scale * m[k], nd)
            rows.append(row)
    return {"benchmark": "compare_logs", "rows": rows, "sets": sets}


def main() -> None:
    bench_main(run, __doc__, "four files per set")


if __name__ == "__main__":
    main()
