"""CAN replay throughput (issue 4): ``gbe replay`` end to end vs the python-can + cantools pipeline.

1. End to end: ``gbe replay LOG --profile gbe-sim`` (in-process, whole command:
   profile and DBC loading, fast reader, vectorised decode, segmenter,
   estimator) against what a user would otherwise write -- python-can
   ``CanutilsLogReader`` + cantools ``decode_message`` per frame + a
   sample-and-hold loop, then **the same** segmenter and estimator code.
   Goal >= 10x (frames/s).  Both read the same gzip log of the simulated
   vehicle (``gbe_sim.dbc`` frames, about 2.2 frames per power sample).
2. Reader alone: :class:`gbe_filters.drivers.candump.CandumpReader` lines/s on the plain
   and the gzip log (goal >= 1.5 M lines/s) against ``CanutilsLogReader``.

The baseline runs on a prefix of the log (it is slow); rates are per frame,
best of 2 runs each (the machine may be shared with other work).

Usage: python benchmarks/bench_replay.py [--quick] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import gzip
import io
import json
import tempfile
import time
from pathlib import Path


def make_log(directory: Path, frames_wanted: int) -> tuple[Path, Path, int]:
    """A plain and a gzip candump log of about ``frames_wanted`` frames (tiled synthetic drive)."""
    from gbe_filters.drivers.candump import candump_lines
    from gbe_filters.drivers.synthetic import encode_frames, synthetic_telemetry, tile_frames

    base = encode_frames(synthetic_telemetry(duration_s=1800.0, seed=1))
    copies = max(1, -(-frames_wanted // len(base)))
    frames = tile_frames(base, copies)
    text = candump_lines(frames).encode("ascii")
    plain, gz = directory / "bench.log", directory / "bench.log.gz"
    plain.write_bytes(text)
    gz.write_bytes(gzip.compress(text, 6))
    return plain, gz, len(frames)


def gbe_replay(log: Path) -> tuple[float, dict]:
    """Seconds and summary of ``gbe replay LOG --profile gbe-sim --json`` run in-process."""
    from gbe_filters.replay.cli import main

    buf = io.StringIO()
    t = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        code = main(["replay", str(log), "--profile", "gbe-sim", "--json", "--quiet"])
    dt = time.perf_counter() - t
    if code != 0:
        raise RuntimeError("gbe replay failed")
    return dt, json.loads(buf.getvalue())


def baseline_replay(log: Path, max_frames: int) -> tuple[float, int, dict]:
    """python-can reader + cantools decode_message + sample-and-hold, then the same segmenter/estimator."""
    import can
    import cantools
    import numpy as np

    from gbe_filters.drivers.can_profile import load_profile
    from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig
    from gbe_filters.drivers.telemetry import Telemetry
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.model.greybox import GreyBoxModel
    from gbe_filters.model.trace import TraceModel
    from gbe_filters.replay.tracker import OnlineTracker

    t0 = time.perf_counter()
    db = cantools.database.load_file(str(load_profile("gbe-sim").dbc[0]))
    ids = {m.frame_id for m in db.messages}
    held = {
        "VehicleSpeed": np.nan,
        "AmbientTemperature": np.nan,
        "RoadGrade": 0.0,
        "HeadwindSpeed": 0.0,
        "VehicleMass": 1100.0,
        "HvacPower": np.nan,
    }
    rows = []
    n = 0
    with gzip.open(log, "rt") if log.suffix == ".gz" else open(log) as fh:
        for msg in can.CanutilsLogReader(fh):
            n += 1
            if n > max_frames:
                n -= 1
                break
            if msg.arbitration_id not in ids:
                continue
            sig = db.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
            if "PackCurrent" in sig:
                if not (np.isnan(held["VehicleSpeed"]) or np.isnan(held["AmbientTemperature"])):
                    rows.append(
                        (
                            msg.timestamp,
                            held["VehicleSpeed"] / 3.6,
                            sig["PackVoltage"] * sig["PackCurrent"],
                            held["AmbientTemperature"],
                            held["RoadGrade"],
                            held["VehicleMass"],
                            held["HeadwindSpeed"],
                            held["HvacPower"],
                        )
                    )
            else:
                held.update({k: v for k, v in sig.items() if k in held})
    a = np.array(rows, dtype=float)
    model = GreyBoxModel.default()
    seg = Segmenter(SegmenterConfig(), TraceModel.from_model(model))  # what gbe replay runs: trace-integrated
    tracker = OnlineTracker(OnlineModel(model))
    for s in seg.push(Telemetry(*a.T)):
        tracker.process(s)
    dt = time.perf_counter() - t0
    return dt, n, {"distance_m": seg.totals["distance_m"], "segments": seg.counts.segments}


def reader_rate(log: Path) -> tuple[float, int]:
    from gbe_filters.drivers.candump import CandumpReader

    t = time.perf_counter()
    n = sum(len(c) for c in CandumpReader(log))
    return n / (time.perf_counter() - t), n


def python_can_reader_rate(log: Path, max_lines: int) -> float:
    import can

    t = time.perf_counter()
    n = 0
    with open(log) as fh:
        for _ in can.CanutilsLogReader(fh):
            n += 1
            if n >= max_lines:
                break
    return n / (time.perf_counter() - t)


def _warm_imports() -> None:
    """Import what both pipelines use, so that neither timing includes module loading."""
    import can  # noqa: F401
    import cantools  # noqa: F401

    import gbe_filters.drivers.can_decode  # noqa: F401
    import gbe_filters.filters.online  # noqa: F401
    import gbe_filters.replay.cmd_replay  # noqa: F401


def run(quick: bool = False) -> dict:
    _warm_imports()
    frames_wanted = 30_000 if quick else 2_000_000
    base_frames = 15_000 if quick else 300_000
    with tempfile.TemporaryDirectory() as d:
        plain, gz, n_frames = make_log(Path(d), frames_wanted)
        repeat = 1 if quick else 2  # best of N for every measurement (the machine may be shared)
        ours = [gbe_replay(gz) for _ in range(repeat)]
        summary = ours[0][1]
        ours_rate = summary["frames"] / min(s for s, _ in ours)
        base = [baseline_replay(gz, base_frames) for _ in range(repeat)]
        base_n, base_sum = base[0][1], base[0][2]
        base_rate = base_n / min(b[0] for b in base)
        r_plain = max(reader_rate(plain)[0] for _ in range(repeat))
        r_gz = max(reader_rate(gz)[0] for _ in range(repeat))
        pc_rate = max(python_can_reader_rate(plain, base_frames) for _ in range(repeat))
    rows = [
        {
            "name": f"gbe replay end to end ({summary['frames']} frames, gzip), frames/s",
            "frames_per_s": ours_rate,
            "ratio": ours_rate / base_rate,
            "goal": ">= 10x python-can + cantools + same segment/estimator code",
        },
        {
            "name": f"python-can CanutilsLogReader + cantools decode_message pipeline ({base_n} frames), frames/s",
            "frames_per_s": base_rate,
        },
        {
            "name": "CandumpReader alone, plain log, lines/s",
            "lines_per_s": r_plain,
            "ratio": r_plain / pc_rate,
            "goal": ">= 1.5 M lines/s",
        },
        {
            "name": "CandumpReader alone, gzip log, lines/s",
            "lines_per_s": r_gz,
            "ratio": r_gz / pc_rate,
            "goal": ">= 1.5 M lines/s",
        },
        {"name": "python-can CanutilsLogReader alone, plain log, lines/s", "lines_per_s": pc_rate},
    ]
    return {
        "benchmark": "bench_replay",
        "rows": rows,
        "frames": n_frames,
        "replay_segments": summary["segments"],
        "baseline_segments": base_sum["segments"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny log (smoke test)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    res = run(args.quick)
    if args.json:
        print(json.dumps(res, indent=1))
        return
    for r in res["rows"]:
        val = r.get("frames_per_s", r.get("lines_per_s"))
        ratio = f"  ratio {r['ratio']:.1f}x (goal {r['goal']})" if "ratio" in r else ""
        print(f"{r['name']}: {val / 1e6:.3f} M{ratio}")


if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    main()
