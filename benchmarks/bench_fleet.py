"""gbe fleet on Dask: 2 worker processes vs the same vehicles replayed one by one in one process.

A synthetic fleet (:mod:`gbe_filters.drivers.fleet_synth`: vehicles of different masses
and ageing on the bundled sample's speed profile) of 20 vehicles x 3 logs
(60 logs, ~80 k frames each) is replayed

* sequentially in this process (:func:`gbe_filters.replay.fleet.run_sequential`: what a
  user without Dask would run -- a loop of ``gbe replay`` over the vehicles), and
* as one Dask task per vehicle on a ``LocalCluster`` of 2 single-threaded
  worker processes (:func:`gbe_filters.replay.fleet.run_dask`), the cluster started and its
  workers' imports done before the clock starts (as on a running cluster);
  the cold figure (start-up included) is reported too.

Both in the same run, alternating, best of 3; theta of every vehicle must agree
exactly.  Usage: ``python benchmarks/bench_fleet.py [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _warm() -> bool:
    import gbe_filters.drivers.can_decode  # noqa: F401
    import gbe_filters.filters.fleet  # noqa: F401
    import gbe_filters.replay.logreplay  # noqa: F401

    return True


def _spin(n: int) -> int:
    """Pure-Python CPU work: the parallel speed-up this machine offers right now (others may load it)."""
    x = 0
    for i in range(n):
        x = (x * 31 + i) % 1000003
    return x


def _spin_ratio(client, tasks: int, n: int) -> tuple[float, float]:
    t = time.perf_counter()
    ref = [_spin(n + i) for i in range(tasks)]
    seq = time.perf_counter() - t
    t = time.perf_counter()
    got = client.gather(client.map(_spin, [n + i for i in range(tasks)], pure=False))
    par = time.perf_counter() - t
    assert got == ref
    return seq, par


def _theta(results: list[dict]) -> list[list[float]]:
    out = []
    for r in results:
        if r["error"] is not None:
            raise RuntimeError(f"vehicle {r['vehicle']} failed: {r['error']}")
        th = r["posterior"]["theta"]
        out.append([x for reg in ("main", "tail") for x in th[reg].values()])
    return out


def run(quick: bool = False) -> dict:
    from gbe_filters.drivers.fleet_synth import SynthVehicle, base_profile, write_fleet_logs
    from gbe_filters.replay.config import ReplayConfig
    from gbe_filters.replay.fleet import dask_client, fleet_config, group_logs, run_dask, run_sequential

    n_veh, trips, trip_s, repeat, repeats = (4, 1, 300.0, 1, 1) if quick else (20, 3, 600.0, 6, 3)
    settings = fleet_config(ReplayConfig())
    with tempfile.TemporaryDirectory(prefix="gbe-bench-fleet-") as tmp:
        t = time.perf_counter()
        vehicles = [
            SynthVehicle(f"veh{i:03d}", 1000.0 + 10.0 * (i % 21), 1.0 + 0.002 * i, seed=i)
            for i in range(n_veh)
        ]
        paths = write_fleet_logs(
            tmp, vehicles, trips=trips, trip_s=trip_s, profile=base_profile(), repeat=repeat
        )
        gen_s = time.perf_counter() - t
        groups = group_logs([tmp], r"^(veh\d+)_")
        size_mb = sum(os.path.getsize(p) for p in paths) / 1e6
        _warm()
        seq_s, par_s = [], []
        t = time.perf_counter()
        with dask_client(None, workers=2, processes=True) as client:
            start_s = time.perf_counter() - t
            t = time.perf_counter()
            client.run(_warm)
            warm_s = time.perf_counter() - t
            spin = []
            for _ in range(repeats):  # alternate, so load from elsewhere hits both alike
                t = time.perf_counter()
                seq = run_sequential(groups, settings)
                seq_s.append(time.perf_counter() - t)
                t = time.perf_counter()
                par = run_dask(groups, settings, client)
                par_s.append(time.perf_counter() - t)
                spin.append(_spin_ratio(client, len(groups), 20_000 if quick else 1_500_000))
        frames = sum(r["summary"]["frames"] for r in seq)
        equal = _theta(seq) == _theta(par)
    best_seq, best_par = min(seq_s), min(par_s)
    cold = best_par + start_s + warm_s
    spin_ratio = min(a for a, _ in spin) / min(b for _, b in spin)
    return {
        "benchmark": "fleet",
        "logs": len(paths),
        "vehicles": len(groups),
        "frames": frames,
        "log_mb": round(size_mb, 1),
        "generate_s": round(gen_s, 2),
        "cluster_start_s": round(start_s, 2),
        "worker_warmup_s": round(warm_s, 2),
        "sequential_s": [round(x, 3) for x in seq_s],
        "dask_s": [round(x, 3) for x in par_s],
        "theta_equal": equal,
        "cpus": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
        "spin_s": [[round(a, 3), round(b, 3)] for a, b in spin],
        "rows": [
            {
                "name": f"gbe fleet, 2 Dask workers vs 1 process ({len(paths)} logs, {len(groups)} vehicles)",
                "dask_s": best_par,
                "sequential_s": best_seq,
                "ratio": best_seq / best_par,
                "goal": ">= 1.7x",
            },
            {
                "name": "same, cold: LocalCluster start-up and worker imports included",
                "dask_s": cold,
                "ratio": best_seq / cold,
                "goal": "",
            },
            {
                "name": "reference: pure-Python CPU tasks on the same 2 workers (what the machine allows now)",
                "ratio": spin_ratio,
                "goal": "",
            },
            {"name": "theta per vehicle identical to sequential replay", "equal": int(equal), "goal": "1"},
        ],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny fleet (smoke test)")
    args = ap.parse_args(argv)
    res = run(quick=args.quick)
    print(json.dumps(res, indent=1))
    return 0 if res["theta_equal"] else 1


if __name__ == "__main__":
    sys.exit(main())
