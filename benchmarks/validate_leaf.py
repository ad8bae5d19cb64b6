"""Real-data check (issue 4): ``gbe replay`` on the Nissan Leaf ZE1 log vs an independent python-can + cantools integration.

The independent side reads the log with python-can's ``CanutilsLogReader``,
decodes with cantools ``decode_message`` (both DBCs, ``strict=False``) and
integrates each signal on its *own* frame times with the trapezoid rule:

* distance = integral of ``VehicleSpeedFromABS`` (0x284, CAR-can_AZE0.dbc, km/h);
* net battery energy = integral of ``-LB_Total_Voltage * LB_Current`` (0x1DB,
  EV-can_ZE1.dbc; the current is negative when discharging).

``gbe replay ... --profile leaf-ze1 --json`` must agree within 1% on both, and
every Leaf log must replay without a crash.  The Kona log, whose frames the Leaf
profile does not know, must be the one-line "nothing usable read" error (exit 2)
and, with ``--skip-unusable``, a warning (exit 0).  Not a test: the data live outside the
repository (``../shared/realdata``, or ``$GBE_REALDATA``); without them the
script says so and exits 0.

Usage: python benchmarks/validate_leaf.py [--json]
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REALDATA = Path(os.environ.get("GBE_REALDATA", ROOT.parent / "shared" / "realdata"))
LEAF_LOGS = (
    "leaf_ze1_62kWh_EV-CANepluseco.log.gz",
    "leaf_ze1_62kWh_EV-CANeplus2.log.gz",
    "leaf_ze1_62kWh_EV-CANeplus3.log.gz",
)
OTHER_LOGS = ("kona_comp_can_heating.log.gz",)


def independent(log: Path, ev_dbc: Path, car_dbc: Path) -> dict:
    """Distance (m) and net battery energy (J) by python-can + cantools, each signal on its own times."""
    import can
    import cantools

    ev = cantools.database.load_file(str(ev_dbc), strict=False)
    car = cantools.database.load_file(str(car_dbc), strict=False)
    speed_t, speed_v, pw_t, pw_v = [], [], [], []
    with gzip.open(log, "rt") as fh:
        for msg in can.CanutilsLogReader(fh):
            if msg.arbitration_id == 0x284:
                d = car.decode_message(0x284, msg.data, decode_choices=False)
                speed_t.append(msg.timestamp)
                speed_v.append(d["VehicleSpeedFromABS"] / 3.6)
            elif msg.arbitration_id == 0x1DB:
                d = ev.decode_message(0x1DB, msg.data, decode_choices=False)
                pw_t.append(msg.timestamp)
                pw_v.append(-d["LB_Total_Voltage"] * d["LB_Current"])

    def trapz(t, y):
        return sum(0.5 * (y[i] + y[i - 1]) * (t[i] - t[i - 1]) for i in range(1, len(t)))

    return {
        "distance_m": trapz(speed_t, speed_v),
        "energy_out_j": trapz(pw_t, pw_v),
        "speed_frames": len(speed_t),
        "battery_frames": len(pw_t),
    }


def gbe_replay(log: Path, ev_dbc: Path, car_dbc: Path, *extra: str) -> tuple[int, dict | None, str]:
    cmd = [
        sys.executable,
        "-m",
        "gbe_filters.replay",
        "replay",
        str(log),
        "--dbc",
        str(ev_dbc),
        "--dbc",
        str(car_dbc),
        "--profile",
        "leaf-ze1",
        "--json",
        *extra,
    ]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    return p.returncode, (json.loads(p.stdout) if p.returncode == 0 else None), p.stderr


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()
    ev, car = REALDATA / "dbc" / "EV-can_ZE1.dbc", REALDATA / "dbc" / "CAR-can_AZE0.dbc"
    if not (ev.exists() and car.exists()):
        print(f"validate_leaf: no real data at {REALDATA} (set GBE_REALDATA); skipped")
        return 0
    results, ok = [], True
    for name in LEAF_LOGS + OTHER_LOGS:
        log = REALDATA / "can" / name
        if not log.exists():
            continue
        code, s, err = gbe_replay(log, ev, car)
        row = {"log": name, "exit": code, "crash": "Traceback" in err}
        if name in OTHER_LOGS:  # another car's log: nothing for the Leaf profile, said in one line
            row["error"] = err.strip()
            ok &= code == 2 and "nothing usable" in err and len(err.strip().splitlines()) == 1
            code, s, err = gbe_replay(log, ev, car, "--skip-unusable")
            row["exit_skip_unusable"] = code
            ok &= code == 0 and "Traceback" not in err
        else:
            ok &= code == 0 and not row["crash"]
        if s is not None:
            row.update(
                {
                    k: s[k]
                    for k in (
                        "frames",
                        "frames_decoded",
                        "frames_unknown",
                        "distance_m",
                        "energy_out_j",
                        "regen_j",
                        "segments",
                        "bad_lines",
                    )
                }
            )
            row["bad_lines"] = row["bad_lines"]["total"]
        if name in LEAF_LOGS and s is not None:
            ref = independent(log, ev, car)
            row["independent"] = ref
            for k in ("distance_m", "energy_out_j"):
                rel = (s[k] - ref[k]) / ref[k] if ref[k] else float("nan")
                row[f"{k}_rel_diff"] = rel
                ok &= abs(rel) <= 0.01
        results.append(row)
    if args.json:
        print(json.dumps({"ok": ok, "results": results}, indent=1))
    else:
        for r in results:
            line = (
                f"{r['log']}: exit {r['exit']}, frames {r.get('frames')} (decoded {r.get('frames_decoded')})"
            )
            if "error" in r:
                line += f" [{r['error']}; with --skip-unusable: exit {r['exit_skip_unusable']}]"

            if "independent" in r:
                ind = r["independent"]
                line += (
                    f", distance {r['distance_m']:.2f} m vs {ind['distance_m']:.2f} m ({100 * r['distance_m_rel_diff']:+.3f}%)"
                    f", net energy {r['energy_out_j'] / 1e3:.2f} kJ vs {ind['energy_out_j'] / 1e3:.2f} kJ"
                    f" ({100 * r['energy_out_j_rel_diff']:+.3f}%)"
                )
            print(line)
        print("OK: within 1%, no crash" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
