"""Learning from real driving (issue 13): one estimator over all of a car's logs, trip by trip.

For each real set -- the BMW i3 (``drives/bmw-i3-tum``, ``--vehicle bmw-i3-60ah
--profile tum-i3``) and the 2013 Leaf (``drives/leaf-leafspy-cr``,
``--vehicle leaf-2013-24 --profile leafspy``) -- the files are replayed in
chronological order (the Leaf's by the epoch time of their first row; the i3
logs count time from 0 in each file, so by name: ``TripA*`` summer 2019,
``TripB*`` winter 2019/20, numbered in driving order) through **one**
estimator, exactly as ``gbe replay FILE... --vehicle V --profile P`` does
(:func:`gbe_filters.replay.logreplay.replay_logs`).  Every segment is predicted
*before* its update.

Methods, on the same complete segments:

* the estimators ``imm`` (the default), ``rls``, ``kf-rw``;
* the three baselines of the issue (:mod:`gbe_filters.filters.baselines`): the frozen
  prior (``--estimator none``), a running mean of the energy per metre, one
  RLS scale factor on the prior (lambda 0.999).

Figures over the trips after the first: mean |trip error| (trip error =
sum of predicted / sum of measured - 1 over the trip's segments), the same
energy-weighted (sum |P_t - M_t| / sum |M_t|: a short downhill trip whose net
energy is near zero cannot dominate it), the total bias, the segment WAPE
(sum |pred - meas| / sum |meas|) and the default estimator's relative
improvement on each baseline (goal >= 20 % in mean |trip error| and WAPE).
Goals: mean |trip error| <= 6 % (i3) / 12 % (Leaf), bias within +-3 %, WAPE
<= 20 % / 35 %.

Data limits: the same i3 drives subsampled to LeafSpy's one row per 5 s
(rows 0, 50, 100, ...), once with the accelerometer's grade and once with the
logged elevation's -- what the Leaf's 5 s rows and GPS elevation cost, on a
car where both can be compared with the full data.

Not a test: the data live outside the repository (``../shared/realdata``
next to the repository, or ``$GBE_REALDATA``); without them the benchmark
reports one row saying so.

Usage: python benchmarks/bench_realdrives.py [--quick] [--json]
"""

from __future__ import annotations

import gzip
import math
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.realdata import bench_main, drives_dir, skipped  # noqa: E402

SETS = {
    "bmw-i3-tum": {
        "vehicle": "bmw-i3-60ah",
        "profile": "tum-i3",
        "glob": "Trip*.csv*",
        "goal_trip": 0.06,
        "goal_wape": 0.20,
        "goal_trip_ahead": 0.05,
    },
    "leaf-leafspy-cr": {
        "vehicle": "leaf-2013-24",
        "profile": "leafspy",
        "glob": "*.csv*",
        "goal_trip": 0.12,
        "goal_wape": 0.35,
        "goal_trip_ahead": 0.10,
    },
}
ESTIMATORS = ("imm", "rls", "kf-rw")
GOAL_BIAS = 0.03
GOAL_IMPROVEMENT = 0.20


def chronological(files: list[Path], profile: str) -> list[Path]:
    """Files by the time of their first row, then by name (stable: equal starts keep the name order)."""
    from gbe_filters.drivers.csv_log import CsvLog

    def first_t(f: Path) -> float:
        for tel in CsvLog(f, profile, chunk_bytes=1 << 16):
            return float(tel.t[0])
        return math.inf

    return sorted(sorted(files), key=first_t)


def replay(files: list[Path], vehicle: str, profile: str, estimator: str) -> tuple[list[dict], dict]:
    """Per complete segment (log, measured, predicted before the update, distance) and the summary."""
    from gbe_filters.drivers.can_decode import DecoderConfig
    from gbe_filters.filters.online import OnlineConfig
    from gbe_filters.replay.config import ReplayConfig
    from gbe_filters.replay.logreplay import replay_logs

    cfg = ReplayConfig(
        decoder=DecoderConfig(profile=profile), online=OnlineConfig(estimator=estimator), vehicle=vehicle
    )
    res = replay_logs([str(f) for f in files], cfg, keep_rows=True)
    rows = [
        r
        for r in res.rows
        if r is not None and math.isfinite(r["predicted_j"]) and math.isfinite(r["measured_j"])
    ]
    return rows, res.summary


def trip_ahead_baselines(trip: list[str], measured: np.ndarray, prior: np.ndarray, dist: np.ndarray) -> dict:
    """Trip-ahead baselines over the trips after the first (each trip predicted from the trips before it only).

    The frozen prior; one scale factor on the prior fitted to the previous trips (sum M / sum P_prior);
    the previous trips' energy per metre times the trip's distance.  Energy-weighted error and bias.
    """
    names = list(dict.fromkeys(trip))
    m_t = np.array([measured[[t == n for t in trip]].sum() for n in names])
    p_t = np.array([prior[[t == n for t in trip]].sum() for n in names])
    d_t = np.array([dist[[t == n for t in trip]].sum() for n in names])
    cm, cp, cd = np.cumsum(m_t)[:-1], np.cumsum(p_t)[:-1], np.cumsum(d_t)[:-1]  # the trips before trip k >= 1
    preds = {
        "frozen prior": p_t[1:],
        "one scale factor on the previous trips": p_t[1:] * cm / cp,
        "previous trips' energy per km": d_t[1:] * cm / cd,
    }
    den = np.abs(m_t[1:]).sum()
    return {
        k: {
            "energy_weighted": float(np.abs(p - m_t[1:]).sum() / den),
            "bias": float((p - m_t[1:]).sum() / den),
        }
        for k, p in preds.items()
    }


def figures(trip: list[str], measured: np.ndarray, predicted: np.ndarray) -> dict:
    """The issue's figures over the trips after the first (and the WAPE over all segments)."""
    from gbe_filters.filters.baselines import trip_errors

    first = trip[0] if trip else None
    later = np.array([t != first for t in trip])
    f = trip_errors([t for t, k in zip(trip, later) if k], measured[later], predicted[later])
    per_m = {t: 0.0 for t in f["trips"]}
    per_p = dict(per_m)
    for t, m, p in zip(trip, measured, predicted):
        if t in per_m:
            per_m[t] += m
            per_p[t] += p
    ew = sum(abs(per_p[t] - per_m[t]) for t in per_m) / sum(abs(v) for v in per_m.values())
    wape_all = float(np.abs(predicted - measured).sum() / np.abs(measured).sum())
    return {
        "mean_abs_trip_error": f["mean_abs_trip_error"],
        "energy_weighted_trip_error": ew,
        "total_bias": f["total_bias"],
        "wape": f["wape"],
        "wape_all": wape_all,
        "trips": len(f["trips"]) + 1,
        "trip_errors": dict(zip(f["trips"], f["trip_errors"])),
    }


def evaluate(files: list[Path], vehicle: str, profile: str, estimators=ESTIMATORS) -> dict:
    """Every method's figures on one set (see the module docstring)."""
    from gbe_filters.filters.baselines import running_mean, scale_factor

    out: dict = {"methods": {}, "summaries": {}}
    prior_rows, s = replay(files, vehicle, profile, "none")
    key = [(r["log"], r["segment"]) for r in prior_rows]
    trip = [r["log"] for r in prior_rows]
    m = np.array([r["measured_j"] for r in prior_rows])
    prior = np.array([r["predicted_j"] for r in prior_rows])
    dist = np.array([r["distance_m"] for r in prior_rows])
    out["segments"] = len(m)
    out["distance_km"] = float(s["distance_m"]) / 1000.0
    out["methods"]["frozen prior"] = figures(trip, m, prior)
    out["methods"]["running mean"] = figures(trip, m, running_mean(m, dist, prior))
    out["methods"]["one scale factor x prior"] = figures(trip, m, scale_factor(m, prior))
    out["trip_ahead_baselines"] = trip_ahead_baselines(trip, m, prior, dist)
    for est in estimators:
        rows, summ = replay(files, vehicle, profile, est)
        if [(r["log"], r["segment"]) for r in rows] != key:
            raise RuntimeError(f"{est}: not the same complete segments as the frozen prior")
        out["methods"][est] = figures(trip, m, np.array([r["predicted_j"] for r in rows]))
        out["summaries"][est] = {
            k: summ.get(k)
            for k in ("noise", "correction_groups", "unobservable_groups", "trip_ahead", "consistency")
        }
    return out


def subsampled_i3(files: list[Path], every: int, grade: str, tmp: Path) -> tuple[list[Path], str]:
    """The i3 logs with one row in ``every`` (a temporary copy) and a profile for them (gap, windows, grade)."""
    from gbe_filters.drivers.csv_profile import find_profile

    text = Path(find_profile("tum-i3", ("tum-i3",))).read_text(encoding="utf-8")
    step = 0.1 * every
    text, n1 = re.subn(r"(?m)^max_gap_s = 1\.0\b", f"max_gap_s = {2 * step:g}", text)
    text, n2 = re.subn(r"(?m)^window_s = 2\.0\b", f"window_s = {2 * step:g}", text)
    text, n3 = re.subn(r'(?m)^source = "acceleration"', f'source = "{grade}"', text)
    text, n4 = re.subn(r'(?m)^name = "tum-i3"', f'name = "tum-i3-every{every}-{grade}"', text)
    if (n1, n2, n3, n4) != (1, 1, 1, 1):
        raise RuntimeError("the bundled tum-i3 profile changed: update subsampled_i3")
    prof = tmp / f"tum-i3-every{every}-{grade}.toml"
    prof.write_text(text, encoding="utf-8")
    out = []
    for f in files:
        with gzip.open(f, "rt", encoding="latin-1", newline="") as fh:
            lines = fh.readlines()
        dst = tmp / f"every{every}" / f.name
        dst.parent.mkdir(exist_ok=True)
        with gzip.open(dst, "wt", encoding="latin-1", newline="") as fh:
            fh.writelines([lines[0]] + lines[1::every])
        out.append(dst)
    return out, str(prof)


def _pct(x: float) -> float:
    return 100.0 * x


def run(quick: bool = False) -> dict:
    drives = drives_dir()
    if not drives.is_dir():
        return skipped("realdrives", drives)
    t0 = time.perf_counter()
    rows, sets = [], {}
    for name, spec in SETS.items():
        files = chronological(list((drives / name).glob(spec["glob"])), spec["profile"])
        if quick:
            files = files[:4]
        if len(files) < 2:
            rows.append({"name": f"{name}: fewer than two files"})
            continue
        ev = evaluate(files, spec["vehicle"], spec["profile"], ("imm",) if quick else ESTIMATORS)
        ev["order"] = [f.name for f in files]
        sets[name] = ev
        meth = ev["methods"]
        imm = meth["imm"]
        rows.append(
            {
                "name": f"{name}: {len(files)} files, {ev['distance_km']:.0f} km, {ev['segments']} complete segments, "
                f"one estimator ({spec['vehicle']}, {spec['profile']})"
            }
        )
        for k, f in meth.items():
            rows.append(
                {
                    "name": f"{name}: {k}: trips after the first",
                    "mean_abs_trip_error_pct": _pct(f["mean_abs_trip_error"]),
                    "energy_weighted_pct": _pct(f["energy_weighted_trip_error"]),
                    "bias_pct": _pct(f["total_bias"]),
                    "wape_pct": _pct(f["wape"]),
                }
            )
        rows += [
            {
                "name": f"{name}: imm mean |trip error| (goal <= {_pct(spec['goal_trip']):.0f}%)",
                "pct": _pct(imm["mean_abs_trip_error"]),
                "ok": imm["mean_abs_trip_error"] <= spec["goal_trip"],
            },
            {
                "name": f"{name}: imm total bias (goal within +-3%)",
                "pct": _pct(imm["total_bias"]),
                "ok": abs(imm["total_bias"]) <= GOAL_BIAS,
            },
            {
                "name": f"{name}: imm segment WAPE (goal <= {_pct(spec['goal_wape']):.0f}%)",
                "pct": _pct(imm["wape"]),
                "ok": imm["wape"] <= spec["goal_wape"],
            },
        ]
        ta, cons = ev["summaries"]["imm"]["trip_ahead"], ev["summaries"]["imm"]["consistency"]
        rows.append(
            {
                "name": f"{name}: imm, each trip predicted before it starts (trip-ahead), trips after the first",
                "energy_weighted_pct": _pct(ta["energy_weighted_error"]),
                "bias_pct": _pct(ta["bias"]),
                "coverage_90_pct": _pct(ta["coverage_90"]),
                "goal": f"<= {_pct(spec['goal_trip_ahead']):.0f}%, bias within +-3%, coverage 80-97%",
                "ok": ta["energy_weighted_error"] <= spec["goal_trip_ahead"]
                and abs(ta["bias"]) <= GOAL_BIAS
                and 0.80 <= ta["coverage_90"] <= 0.97,
            }
        )
        for b, f in ev["trip_ahead_baselines"].items():
            gain = 1.0 - ta["energy_weighted_error"] / f["energy_weighted"]
            rows.append(
                {
                    "name": f"{name}: trip-ahead baseline, {b}: energy-weighted, bias; imm's improvement",
                    "energy_weighted_pct": _pct(f["energy_weighted"]),
                    "bias_pct": _pct(f["bias"]),
                    "improvement_pct": _pct(gain),
                    "goal": "improvement >= 30%",
                    "ok": gain >= 0.30,
                }
            )
        rows.append(
            {
                "name": f"{name}: imm segments after the first trip: 90% interval coverage, mean NIS",
                "coverage_90_pct": _pct(cons["coverage_90"]),
                "nis_mean": cons["nis_mean"],
                "goal": "coverage 85-95%",
                "ok": 0.85 <= cons["coverage_90"] <= 0.95,
            }
        )
        for b in ("frozen prior", "running mean", "one scale factor x prior"):
            gt = 1.0 - imm["mean_abs_trip_error"] / meth[b]["mean_abs_trip_error"]
            gw = 1.0 - imm["wape"] / meth[b]["wape"]
            rows.append(
                {
                    "name": f"{name}: imm vs {b}: relative improvement (goal >= 20% in both)",
                    "trip_pct": _pct(gt),
                    "wape_pct": _pct(gw),
                    "ok": gt >= GOAL_IMPROVEMENT and gw >= GOAL_IMPROVEMENT,
                }
            )
    if "bmw-i3-tum" in sets and not quick:
        i3 = [drives / "bmw-i3-tum" / n for n in sets["bmw-i3-tum"]["order"]]
        limits = {}
        with tempfile.TemporaryDirectory(prefix="gbe-realdrives-") as tmp:
            for grade in ("acceleration", "elevation"):
                sub, prof = subsampled_i3(i3, 50, grade, Path(tmp))
                rws, _ = replay(sub, "bmw-i3-60ah", prof, "imm")
                f = figures(
                    [r["log"] for r in rws],
                    np.array([r["measured_j"] for r in rws]),
                    np.array([r["predicted_j"] for r in rws]),
                )
                limits[grade] = f
                rows.append(
                    {
                        "name": f"bmw-i3-tum subsampled to 5 s rows, grade from {grade}: imm (data limits)",
                        "mean_abs_trip_error_pct": _pct(f["mean_abs_trip_error"]),
                        "bias_pct": _pct(f["total_bias"]),
                        "wape_pct": _pct(f["wape"]),
                    }
                )
        sets["bmw-i3-tum"]["subsampled_5s"] = limits
    return {"benchmark": "realdrives", "rows": rows, "sets": sets, "seconds": time.perf_counter() - t0}


def main() -> None:
    bench_main(run, __doc__, "four files per set, the default estimator only")


if __name__ == "__main__":
    main()
