"""Real drives through the CSV driver (issue 13): an independent integration, data facts, grade smoothing.

1. **Reference integration.**  Every file of ``drives/bmw-i3-tum`` (profile
   ``tum-i3``) and ``drives/leaf-leafspy-cr`` (profile ``leafspy``) is
   integrated twice: by the driver (:class:`gbe_filters.drivers.csv_log.CsvLog`
   -> :class:`gbe_filters.drivers.segmenter.Segmenter` with the profile's gap
   limit, ``totals``) and by code written here independently of it (the
   ``csv`` module and numpy: its own column lookup, row checks and trapezoid
   rule, cut where the time step exceeds the gap limit).  Goal: distance and
   net battery energy of every file within 1 %.  Both follow the data set
   README: i3 ``P = -V*I`` (current negative = discharge), 0.1 s rows, no
   gaps; LeafSpy ``P = V*I``, ``epoch time``, rows with an implausible value
   or the wrong field count dropped, steps over 30 s not integrated; and the
   reader's documented row rules (``drivers/csv_log.py``,
   ``drivers/plausibility.py``): a negative speed (LeafSpy's "no reading") drops
   the row, as does speed 0 while the battery takes back > 3 kW and the GPS
   height falls >= 2 m; an ambient without a reading keeps the row if a
   reading came at most 15 min before.
2. **Throughput**: rows/s of ``CsvLog`` alone against the reference (which
   reads with ``csv.reader`` and converts per row, as one would by hand).
3. **Data facts** per set from the driver: distance, kWh/100 km, rows
   skipped and why, HVAC and aux energy share, temperature range, gap
   statistics and what the default 5 s gap limit would lose.
4. **Grade from elevation**, centred vs trailing (causal) window, several
   widths, and (i3) **from the accelerometer** (:mod:`gbe_filters.drivers.accel_grade`):
   per complete 500 m segment, the segment's grade (as the segmenter
   reports it) against the climb of the logged elevation over the segment,
   atan(dz / d) (RMS error, in % grade), and the R^2 of segment energy on
   segment grade.

Not a test: the data live outside the repository (``../shared/realdata``
next to the repository, or ``$GBE_REALDATA``); without them the benchmark
reports one row saying so.

Usage: python benchmarks/bench_drives.py [--quick] [--json]
"""

from __future__ import annotations

import csv
import gzip
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.realdata import bench_main, drives_dir, skipped  # noqa: E402

# -- the independent reference (csv module + numpy; shares nothing with the driver) --------------
I3_GAP_S = 1.0
LEAF_GAP_S = 30.0
LEAF_FIELDS = (155, 158, 159)  # header versions; rows may have one field more ("some rows 160")
LEAF_PLAUSIBLE = {
    "Speed": (-30, 200),
    "Pack Volts": (250, 420),
    "Pack Amps": (-300, 400),
}
LEAF_AMBIENT = (-40, 140)  # 203 = no reading: the row keeps the last reading of at most 15 min before
LEAF_AMBIENT_HOLD_S = 900.0
LEAF_REGEN_AT_REST_W = 3000.0  # speed 0 while the battery takes back more than this and the GPS height
LEAF_FALLS_M = 2.0  # falls by at least this from the row before: the car moves (the row is dropped)
LEAF_BARE_INDEX = {"Elv": 3, "Speed": 4, "Pack Volts": 8, "Pack Amps": 9, "Ambient": 130, "epoch time": 134}


def _integrate(t, v_ms, p_w, max_gap_s):
    """Trapezoid of speed and of power between consecutive rows, skipping steps longer than the gap limit."""
    dt = np.diff(t)
    ok = (dt > 0) & (dt <= max_gap_s)
    dist = np.sum(np.where(ok, 0.5 * (v_ms[1:] + v_ms[:-1]) * dt, 0.0))
    energy = np.sum(np.where(ok, 0.5 * (p_w[1:] + p_w[:-1]) * dt, 0.0))
    return float(dist), float(energy)


def reference_i3(path: Path) -> dict:
    """A TUM i3 trip: ';'-separated Latin-1, columns by header name (one trip misspells the speed column)."""
    with gzip.open(path, "rt", encoding="latin-1", newline="") as fh:
        rows = list(csv.reader(fh, delimiter=";"))
    head = [h.strip() for h in rows[0]]
    col = {h: i for i, h in reversed(list(enumerate(head)))}
    speed = next(i for i, h in enumerate(head) if h.startswith("Velocity [km/h]"))
    want = [
        col["Time [s]"],
        speed,
        col["Battery Voltage [V]"],
        col["Battery Current [A]"],
        col["Elevation [m]"],
    ]
    data = np.array([[float(r[i]) for i in want] for r in rows[1:] if r], dtype=float)
    t, v, volt, amp, z = data.T
    v_ms = np.maximum(v, 0.0) / 3.6
    p = -volt * amp
    dist, energy = _integrate(t, v_ms, p, I3_GAP_S)
    return {"distance_m": dist, "energy_j": energy, "rows": len(t), "t": t, "z": z}


def reference_leaf(path: Path) -> dict:
    """A LeafSpy log: header (three versions) or none, plausibility filter, epoch time, gaps over 30 s cut."""
    with gzip.open(path, "rt", encoding="latin-1", newline="") as fh:
        rows = [r for r in csv.reader(fh) if r]
    has_header = rows[0][0].strip() == "Date/Time"
    if has_header:
        names = [h.strip() for h in rows[0]]
        idx = {k: names.index(k) for k in LEAF_BARE_INDEX}
        widths = {len(names)}
        body = rows[1:]
    else:
        idx, widths, body = dict(LEAF_BARE_INDEX), set(LEAF_FIELDS), rows
    t, v, p, z = [], [], [], []
    skipped = 0
    last_t = -math.inf
    ambient_t = -math.inf  # time of the last plausible ambient reading
    prev_z = math.nan  # the previous row's GPS height (0 = no fix)
    for r in body:
        n = len(r)
        if not (n in widths or n - 1 in widths):
            skipped += 1
            continue
        try:
            x = {k: float(r[i]) for k, i in idx.items()}
        except ValueError:
            skipped += 1
            continue
        if any(not (lo <= x[k] <= hi) for k, (lo, hi) in LEAF_PLAUSIBLE.items()) or x["epoch time"] <= last_t:
            skipped += 1
            continue
        if LEAF_AMBIENT[0] <= x["Ambient"] <= LEAF_AMBIENT[1]:
            ambient_t = x["epoch time"]
        elif x["epoch time"] - ambient_t > LEAF_AMBIENT_HOLD_S:
            skipped += 1
            continue
        last_t = x["epoch time"]
        height = x["Elv"] if x["Elv"] > 0 else math.nan
        power = x["Pack Volts"] * x["Pack Amps"]
        falls = prev_z - height >= LEAF_FALLS_M  # False with NaN
        prev_z = height
        if x["Speed"] < 0 or (x["Speed"] == 0 and power < -LEAF_REGEN_AT_REST_W and falls):
            skipped += 1  # no forward speed read, or a standstill that regenerates and descends
            continue
        t.append(x["epoch time"])
        v.append(x["Speed"] / 3.6)
        p.append(power)
        z.append(height)
    t, v, p = np.array(t), np.array(v), np.array(p)
    dist, energy = _integrate(t, v, p, LEAF_GAP_S)
    return {
        "distance_m": dist,
        "energy_j": energy,
        "rows": len(t),
        "skipped": skipped,
        "t": t,
        "z": np.array(z),
    }


SETS = {"bmw-i3-tum": ("tum-i3", reference_i3), "leaf-leafspy-cr": ("leafspy", reference_leaf)}


# -- the driver -------------------------------------------------------------------------------
def driver_file(path: Path, profile) -> dict:
    """The driver's view of one file: Segmenter totals and segments, facts for the data summary."""
    from gbe_filters.drivers.csv_log import CsvLog
    from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig
    from gbe_filters.drivers.telemetry import Telemetry

    reader = CsvLog(path, profile)
    seg = Segmenter(profile.segmenter_config())
    default_gap = Segmenter(SegmenterConfig())
    segments = []
    tels = []
    for tel in reader:
        segments += seg.push(tel)
        default_gap.push(tel)
        tels.append(tel)
    tel = Telemetry.concat(tels)  # the logs are small; the driver itself streams
    dt = np.diff(tel.t)
    ok = (dt > 0) & (dt <= profile.max_gap_s)

    def integral(y: np.ndarray, where: np.ndarray | bool = True) -> float:
        return float(np.sum(np.where(ok & where, 0.5 * np.nan_to_num(y[1:] + y[:-1]) * dt, 0.0)))

    still = (tel.speed_ms[1:] == 0) & (tel.speed_ms[:-1] == 0)
    return {
        "totals": seg.totals,
        "segments": segments,
        "counts": seg.counts,
        "stats": reader.stats,
        "rows": reader.rows,
        "distance_default_gap_m": default_gap.totals["distance_m"],
        "hvac_j": integral(tel.hvac_w),
        "aux_j": integral(tel.aux_w),
        "standstill_j": integral(tel.power_w, still),
        "temp": (float(tel.temperature_c.min()), float(tel.temperature_c.max()))
        if len(tel)
        else (math.nan,) * 2,
        "gaps": dt[dt > profile.max_gap_s].tolist(),
        "missing": reader.missing,
    }


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b) if b else (0.0 if a == b else math.inf)


def compare_set(name: str, files: list[Path]) -> tuple[list[dict], dict]:
    """Reference integration per file and the set's data facts."""
    from gbe_filters.drivers.csv_profile import load_csv_profile

    prof_name, reference = SETS[name]
    profile = load_csv_profile(prof_name)
    per_file, drv, refs = [], [], []
    for f in files:
        d, r = driver_file(f, profile), reference(f)
        drv.append(d)
        refs.append(r)
        per_file.append(
            {
                "file": f.name,
                "distance_m": d["totals"]["distance_m"],
                "ref_distance_m": r["distance_m"],
                "energy_j": d["totals"]["energy_out_j"],
                "ref_energy_j": r["energy_j"],
                "rel_distance": _rel(d["totals"]["distance_m"], r["distance_m"]),
                "rel_energy": _rel(d["totals"]["energy_out_j"], r["energy_j"]),
            }
        )
    dist = sum(d["totals"]["distance_m"] for d in drv)
    energy = sum(d["totals"]["energy_out_j"] for d in drv)
    kinds: dict[str, int] = {}
    for d in drv:
        for k, v in d["stats"].counts.items():
            kinds[k] = kinds.get(k, 0) + v
    skipped = sum(kinds.values())
    rows = sum(d["rows"] for d in drv)
    gaps = [g for d in drv for g in d["gaps"]]
    facts = {
        "files": len(files),
        "rows": rows,
        "distance_km": dist / 1e3,
        "net_kwh": energy / 3.6e6,
        "kwh_per_100km": energy / 3.6e6 / (dist / 1e5) if dist else math.nan,
        "rows_skipped": skipped,
        "rows_skipped_frac": skipped / (rows + skipped) if rows + skipped else 0.0,
        "skipped_by_kind": kinds,
        "hvac_share": sum(d["hvac_j"] for d in drv) / energy if energy else math.nan,
        "aux_share": sum(d["aux_j"] for d in drv) / energy if energy else math.nan,
        "temp_c": (min(d["temp"][0] for d in drv), max(d["temp"][1] for d in drv)),
        "standstill_share": sum(d["standstill_j"] for d in drv) / energy if energy else math.nan,
        "time_jumps": sum(d["stats"].jumps for d in drv),
        "gaps_s": sum(d["counts"].gap_s for d in drv),
        "gap_s_median_max": (float(np.median(gaps)), float(np.max(gaps))) if gaps else (0.0, 0.0),
        "distance_lost_default_gap": 1 - sum(d["distance_default_gap_m"] for d in drv) / dist
        if dist
        else math.nan,
        "segments": sum(d["counts"].segments for d in drv),
        "steady": sum(d["counts"].steady for d in drv),
        "files_missing_columns": sum(bool(d["missing"]) for d in drv),
        "reference_rows_skipped": sum(r.get("skipped", 0) for r in refs),
    }
    return per_file, facts


# -- grade smoothing --------------------------------------------------------------------------
def _fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """R^2 and slope of the least-squares line y ~ x (NaN when x or y does not vary)."""
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan, math.nan
    return float(np.corrcoef(x, y)[0, 1] ** 2), float(np.polyfit(x, y, 1)[0])


def grade_study(name: str, files: list[Path], variants: list[tuple[str, float]]) -> list[dict]:
    """Per variant, over complete segments: how well the segment's grade matches the logged climb.

    Truth: atan(dz / d) with dz the change of the logged elevation between the
    segment's start and end time.  Two estimates: the segment's grade as the
    segmenter reports it (its time mean: what the mean-speed model uses) and
    the distance-weighted mean of the sample grades (what a trace-integrated
    gravity term, sum of m g sin(grade) v dt, uses).  Errors are in % grade;
    R^2 is segment energy on the segmenter's grade.
    """
    from gbe_filters.drivers.csv_log import CsvLog
    from gbe_filters.drivers.csv_profile import load_csv_profile
    from gbe_filters.drivers.segmenter import Segmenter
    from gbe_filters.drivers.telemetry import Telemetry

    prof_name, reference = SETS[name]
    base = load_csv_profile(prof_name)
    refs = {f: reference(f) for f in files}
    out = []
    for mode, window in variants:
        if mode == "accelerometer":  # window in s: the grade from the longitudinal accelerometer
            prof = replace(
                base, grade_source="acceleration", accel_grade=replace(base.accel_grade, window_s=window)
            )
        else:
            prof = replace(
                base, grade_source="elevation", grade=replace(base.grade, mode=mode, window_m=window)
            )
        err_t, err_d, g_seg, e_seg = [], [], [], []
        for f in files:
            tel = Telemetry.concat(list(CsvLog(f, prof)))
            segs = Segmenter(prof.segmenter_config()).push(tel)
            dt = np.diff(tel.t)
            ok = (dt > 0) & (dt <= prof.max_gap_s)
            slope_v = np.tan(np.radians(tel.grade_deg)) * tel.speed_ms
            climb = np.concatenate(
                [[0.0], np.cumsum(np.where(ok, 0.5 * (slope_v[1:] + slope_v[:-1]) * dt, 0.0))]
            )
            dist = np.concatenate(
                [[0.0], np.cumsum(np.where(ok, 0.5 * (tel.speed_ms[1:] + tel.speed_ms[:-1]) * dt, 0.0))]
            )
            t, z = refs[f]["t"], refs[f]["z"]
            good = np.isfinite(z)
            for sg in segs:
                t0, t1 = sg.t_start, sg.t_start + sg.duration_s
                if not good.any() or t0 < t[good][0] or t1 > t[good][-1]:
                    continue
                truth = (
                    float(np.interp(t1, t[good], z[good]) - np.interp(t0, t[good], z[good])) / sg.distance_m
                )
                d_climb = np.interp(t1, tel.t, climb) - np.interp(t0, tel.t, climb)
                d_dist = np.interp(t1, tel.t, dist) - np.interp(t0, tel.t, dist)
                err_t.append(100 * (math.tan(math.radians(sg.grade_deg)) - truth))
                err_d.append(100 * (d_climb / d_dist - truth) if d_dist > 0 else math.nan)
                g_seg.append(100 * math.tan(math.radians(sg.grade_deg)))
                e_seg.append(sg.energy_j)
        et, ed = np.array(err_t), np.array(err_d)
        ed = ed[np.isfinite(ed)]
        r2, slope = _fit(np.array(g_seg), np.array(e_seg) / 3600)
        out.append(
            {
                "mode": mode,
                "window_m": window,
                "segments": len(et),
                "rms_err_pct": float(np.sqrt(np.mean(et**2))) if len(et) else math.nan,
                "rms_err_distance_weighted_pct": float(np.sqrt(np.mean(ed**2))) if len(ed) else math.nan,
                "r2_energy_grade": r2,
                "wh_per_pct_grade": slope,
                "profile_default": (mode, window)
                == (
                    ("accelerometer", base.accel_grade.window_s)
                    if base.grade_source == "acceleration"
                    else (base.grade.mode, base.grade.window_m)
                ),
            }
        )
    return out


def throughput(name: str, files: list[Path]) -> dict:
    """Rows per second: CsvLog alone (telemetry with grade) vs the reference's plain csv-module read + integration."""
    from gbe_filters.drivers.csv_log import CsvLog
    from gbe_filters.drivers.csv_profile import load_csv_profile

    prof_name, reference = SETS[name]
    profile = load_csv_profile(prof_name)
    t = time.perf_counter()
    rows = sum(len(tel) for f in files for tel in CsvLog(f, profile))
    ours = time.perf_counter() - t
    t = time.perf_counter()
    for f in files:
        reference(f)
    ref = time.perf_counter() - t
    return {"rows": rows, "ours_rows_per_s": rows / ours, "reference_rows_per_s": rows / ref}


def run(quick: bool = False) -> dict:
    drives = drives_dir()
    if not drives.is_dir():
        return skipped("drives", drives)
    t0 = time.perf_counter()
    rows, sets = [], {}
    for name in SETS:
        files = sorted((drives / name).glob("*.csv*"))
        if quick:
            files = files[:2]
        if not files:
            rows.append({"name": f"{name}: no files"})
            continue
        per_file, facts = compare_set(name, files)
        worst_d = max(per_file, key=lambda r: r["rel_distance"])
        worst_e = max(per_file, key=lambda r: r["rel_energy"])
        prof_name = SETS[name][0]
        windows = {"tum-i3": (50.0, 100.0, 200.0, 400.0), "leafspy": (150.0, 300.0, 600.0)}[prof_name]
        variants = [(m, w) for m in ("centred", "trailing") for w in (windows[1:3] if quick else windows)]
        if "acceleration" in load_csv_profile_cached(prof_name).columns:
            variants.append(("accelerometer", load_csv_profile_cached(prof_name).accel_grade.window_s))
        grade = grade_study(name, files, variants)
        speed = throughput(name, files)
        sets[name] = {"profile": prof_name, "files": per_file, "facts": facts, "grade": grade, "speed": speed}
        rows += [
            {
                "name": f"{name}: distance vs independent trapezoid, worst file ({worst_d['file']}), rel diff",
                "rel_diff": worst_d["rel_distance"],
                "goal": "<= 1% every file",
            },
            {
                "name": f"{name}: net energy vs independent trapezoid, worst file ({worst_e['file']}), rel diff",
                "rel_diff": worst_e["rel_energy"],
                "goal": "<= 1% every file",
            },
            {
                "name": f"{name}: {facts['files']} files, {facts['distance_km']:.1f} km, {facts['net_kwh']:.1f} kWh net",
                "kwh_per_100km": facts["kwh_per_100km"],
                "hvac_share": facts["hvac_share"],
            },
            {
                "name": f"{name}: rows skipped (of {facts['rows'] + facts['rows_skipped']})",
                "rows_skipped": facts["rows_skipped"],
                "fraction": facts["rows_skipped_frac"],
            },
            {
                "name": f"{name}: distance the default 5 s gap limit would drop (profile: {load_gap(prof_name)} s)",
                "fraction": facts["distance_lost_default_gap"],
            },
            {
                "name": f"{name}: CsvLog rows/s (with grade) vs the reference's csv-module read + trapezoid",
                "rows_per_s": speed["ours_rows_per_s"],
                "ratio": speed["ours_rows_per_s"] / speed["reference_rows_per_s"],
            },
        ]
        for g in grade:
            unit = "s" if g["mode"] == "accelerometer" else "m"
            rows.append(
                {
                    "name": f"{name}: grade {g['mode']} {g['window_m']:.0f} {unit}"
                    + (" (profile)" if g["profile_default"] else "")
                    + ": RMS error vs climb/d in % grade (segmenter's, distance-weighted), R^2 energy~grade",
                    "rms_pct": g["rms_err_pct"],
                    "rms_dw_pct": g["rms_err_distance_weighted_pct"],
                    "r2_energy_grade": g["r2_energy_grade"],
                }
            )
    return {"benchmark": "drives", "rows": rows, "sets": sets, "seconds": time.perf_counter() - t0}


def load_csv_profile_cached(profile_name: str):
    from gbe_filters.drivers.csv_profile import load_csv_profile

    return load_csv_profile(profile_name)


def load_gap(profile_name: str) -> float:
    from gbe_filters.drivers.csv_profile import load_csv_profile

    return load_csv_profile(profile_name).max_gap_s


def _facts(res: dict) -> None:
    for name, s in res.get("sets", {}).items():
        print(f"\n{name} facts: " + json.dumps(s["facts"], default=float))


def main() -> None:
    bench_main(run, __doc__, after=_facts)


if __name__ == "__main__":
    main()
