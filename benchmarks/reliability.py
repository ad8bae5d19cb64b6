"""Reliability figures of issue 15, measured with the real command line in subprocesses.

``signals``  N random SIGINT, SIGTERM and SIGKILL trials each during
             ``gbe replay --checkpoint ... --out ...`` on a >= 1 M-frame log, each
             resumed to the end: theta, P and the CSV compared with an
             uninterrupted run (identical = bit-identical theta and P, byte-identical CSV).
``bounded``  the clean log against the same log with one float32 3e38 km/h
             speed frame (a profile without a ``valid`` range), ``--segment-m
             1e-300`` and a profile ``scale = 1e308`` (and the largest scale
             accepted): wall time and peak memory (best of N, ``/usr/bin/time -v``).
``formats``  ASC, BLF, TRC, CSV replay of 2.64 M frames: peak memory and time.
``udp``      ``gbe play --speed 0/1/10/50`` into ``gbe stream`` over python-can
             ``udp_multicast`` inside a network namespace made for the run on its
             loopback (``ip netns``; root): distance and energy against ``gbe
             replay`` of the same log, frames lost as counted by the stream against
             the true number (sent - received), a flood of 2.64 M frames, and one
             malformed datagram in the middle of a stream.

Logs are written to a temporary directory (or ``--dir``).  The machine may be
shared: times are best of ``--repeat`` runs.

Usage: python -m benchmarks.reliability signals|bounded|formats [--trials N] [--frames N] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
GBE = [sys.executable, "-m", "gbe_filters.replay"]


def make_log(directory: Path, frames_wanted: int, name: str = "big.log") -> tuple[Path, int]:
    """A plain candump log of about ``frames_wanted`` frames (the tiled synthetic drive of bench_replay)."""
    from gbe_filters.drivers.candump import candump_lines
    from gbe_filters.drivers.synthetic import encode_frames, synthetic_telemetry, tile_frames

    base = encode_frames(synthetic_telemetry(duration_s=1800.0, seed=1))
    frames = tile_frames(base, max(1, -(-frames_wanted // len(base))))
    path = directory / name
    with open(path, "w", encoding="ascii") as fh:
        step = 200_000
        for i in range(0, len(frames), step):
            import numpy as np

            fh.write(candump_lines(frames.take(np.arange(i, min(i + step, len(frames))))))
    return path, len(frames)


def final_state(ck: Path) -> tuple[list, list]:
    """theta and P of both regimes in a checkpoint (as exact floats)."""
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.replay.checkpoint import load_checkpoint

    online = OnlineModel.from_state_dict(load_checkpoint(ck)["state"]["tracker"]["online"])
    return (
        [online.estimators[r].theta.tolist() for r in ("main", "tail")],
        [online.estimators[r].P.tolist() for r in ("main", "tail")],
    )


def replay_cmd(log: Path, ck: Path, out: Path, every: int) -> list[str]:
    return GBE + [
        "replay",
        str(log),
        "--profile",
        "gbe-sim",
        "--checkpoint",
        str(ck),
        "--out",
        str(out),
        "--checkpoint-every",
        str(every),
        "--quiet",
        "--json",
    ]


def signals(args: argparse.Namespace) -> dict:
    work = Path(args.dir or tempfile.mkdtemp(prefix="gbe-signals-"))
    work.mkdir(parents=True, exist_ok=True)
    log, n = make_log(work, args.frames)
    ref_ck, ref_csv = work / "ref.ck", work / "ref.csv"
    t = time.perf_counter()
    subprocess.run(replay_cmd(log, ref_ck, ref_csv, args.every), env=ENV, check=True, capture_output=True)
    ref_s = time.perf_counter() - t
    ref = final_state(ref_ck), ref_csv.read_bytes()
    rng = random.Random(args.seed)
    rows = []
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        ok = 0
        for trial in range(args.trials):
            ck, csv = work / "t.ck", work / "t.csv"
            for p in work.glob("t.*"):
                p.unlink()
            delay = rng.uniform(0.3, 0.9 * ref_s)
            proc = subprocess.Popen(
                replay_cmd(log, ck, csv, args.every),
                env=ENV,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
            )
            time.sleep(delay)
            proc.send_signal(sig)
            _, err = proc.communicate()
            code = proc.returncode
            resumes = 0
            while True:  # resume until done (a kill before the first checkpoint starts again)
                cmd = replay_cmd(log, ck, csv, args.every) + (["--resume"] if ck.exists() else [])
                r = subprocess.run(cmd, env=ENV, capture_output=True)
                resumes += 1
                if r.returncode == 0 or resumes > 3:
                    break
            same = r.returncode == 0 and (final_state(ck), csv.read_bytes()) == ref
            ok += same
            rows.append(
                {
                    "signal": signal.Signals(sig).name,
                    "trial": trial,
                    "delay_s": round(delay, 3),
                    "exit": code,
                    "resume_exit": r.returncode,
                    "identical": same,
                    "stderr": err.decode()[-200:].strip(),
                }
            )
            if not same:
                print(
                    f"  {signal.Signals(sig).name} trial {trial}: NOT identical ({rows[-1]})", file=sys.stderr
                )
        print(f"{signal.Signals(sig).name}: {ok}/{args.trials} identical", file=sys.stderr)
    exits = {}
    for r in rows:
        exits.setdefault(r["signal"], set()).add(r["exit"])
    return {
        "benchmark": "signals",
        "frames": n,
        "uninterrupted_s": ref_s,
        "trials": args.trials,
        "identical": {
            s: sum(r["identical"] for r in rows if r["signal"] == s) for s in ("SIGINT", "SIGTERM", "SIGKILL")
        },
        "exit_codes": {k: sorted(v) for k, v in exits.items()},
        "rows": rows,
    }


# -- bounded work -------------------------------------------------------------------------------

FLOAT_DBC = """VERSION ""
NS_ :
BS_:
BU_: VCU BMS ENV GBE
BO_ 256 GBE_Drive: 8 VCU
 SG_ VehicleSpeed : 0|32@1- (1,0) [0|0] "km/h" GBE
BO_ 272 GBE_Battery: 8 BMS
 SG_ PackVoltage : 0|16@1+ (0.01,0) [0|655.35] "V" GBE
 SG_ PackCurrent : 16|16@1- (0.05,0) [-1638.4|1638.35] "A" GBE
BO_ 288 GBE_Environment: 8 ENV
 SG_ AmbientTemperature : 0|16@1- (0.01,0) [-327.68|327.67] "degC" GBE
SIG_VALTYPE_ 256 VehicleSpeed : 1;
"""

FLOAT_PROFILE = """name = "float-speed"
dbc = ["float_speed.dbc"]
[signals]
speed = {{ signal = "VehicleSpeed", unit = "km/h"{scale} }}
voltage = {{ signal = "PackVoltage", unit = "V" }}
current = {{ signal = "PackCurrent", unit = "A", discharge = "positive" }}
temperature = {{ signal = "AmbientTemperature", unit = "degC" }}
"""


def make_float_logs(directory: Path) -> dict[str, Path]:
    """The bundled sample drive with its speed as a float32 km/h signal: clean, and with one 3e38 frame."""
    import numpy as np

    from gbe_filters.drivers.candump import candump_lines, read_candump

    frames, _ = read_candump(ROOT / "gbe_filters" / "data" / "sample_drive.log.gz")
    sel = frames.can_id == 0x100
    kmh = (frames.data[sel, 0].astype(np.uint16) | (frames.data[sel, 1].astype(np.uint16) << 8)) * 0.01
    data = frames.data.copy()
    data[sel] = 0
    data[np.flatnonzero(sel)[:, None], np.arange(4)] = kmh.astype("<f4").view(np.uint8).reshape(-1, 4)
    frames.data = data
    (directory / "float_speed.dbc").write_text(FLOAT_DBC)
    (directory / "float.toml").write_text(FLOAT_PROFILE.format(scale=""))
    (directory / "float_scale.toml").write_text(FLOAT_PROFILE.format(scale=", scale = 1e308"))
    (directory / "float_scale_max.toml").write_text(FLOAT_PROFILE.format(scale=", scale = 1e9"))
    clean = directory / "clean.log"
    clean.write_text(candump_lines(frames, epoch_s=0.0))
    k = int(np.flatnonzero(sel)[len(kmh) // 2])
    data[k, :4] = np.array([3e38], "<f4").view(np.uint8)
    bad = directory / "f3e38.log"
    bad.write_text(candump_lines(frames, epoch_s=0.0))
    return {"clean": clean, "f3e38": bad}


def timed(cmd: list[str], repeat: int, timeout: float) -> dict:
    """Best wall time and peak RSS (MB) of ``/usr/bin/time -v cmd`` over ``repeat`` runs, and the last output."""
    best_s, best_mb, out, code = float("inf"), float("inf"), "", None
    for _ in range(repeat):
        t = time.perf_counter()
        try:
            r = subprocess.run(
                ["/usr/bin/time", "-v"] + cmd, env=ENV, capture_output=True, text=True, timeout=timeout
            )
        except subprocess.TimeoutExpired:
            return {"seconds": None, "peak_mb": None, "exit": "timeout", "stdout": ""}
        dt = time.perf_counter() - t
        m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", r.stderr)
        best_s, best_mb = min(best_s, dt), min(best_mb, int(m.group(1)) / 1024 if m else float("inf"))
        out, code = r.stdout, r.returncode
        err = "\n".join(
            line for line in r.stderr.splitlines() if not line.startswith("\t") and "Command" not in line
        )
    return {"seconds": best_s, "peak_mb": best_mb, "exit": code, "stdout": out, "stderr": err.strip()[:300]}


def bounded(args: argparse.Namespace) -> dict:
    work = Path(args.dir or tempfile.mkdtemp(prefix="gbe-bounded-"))
    work.mkdir(parents=True, exist_ok=True)
    logs = make_float_logs(work)
    base = GBE + ["replay", "--json", "--quiet"]
    cases = {
        "clean (float32 speed profile)": base + [str(logs["clean"]), "--profile", str(work / "float.toml")],
        "one float32 3e38 km/h frame, no valid range": base
        + [str(logs["f3e38"]), "--profile", str(work / "float.toml")],
        "--segment-m 1e-300": base
        + [str(logs["clean"]), "--profile", str(work / "float.toml"), "--segment-m", "1e-300"],
        "profile scale = 1e308": base + [str(logs["clean"]), "--profile", str(work / "float_scale.toml")],
        "profile scale = 1e9 (largest accepted)": base
        + [str(logs["clean"]), "--profile", str(work / "float_scale_max.toml")],
    }
    rows = []
    for name, cmd in cases.items():
        r = timed(cmd, args.repeat, timeout=600)
        s = json.loads(r["stdout"]) if r["exit"] == 0 and r["stdout"].strip() else {}
        sig = s.get("signals", {}).get("speed", {})
        rows.append(
            {
                "name": name,
                "seconds": r["seconds"],
                "peak_mb": r["peak_mb"],
                "exit": r["exit"],
                "segments": s.get("segments"),
                "speed_invalid": sig.get("invalid"),
                "samples_out_of_range": s.get("samples_out_of_range"),
                "message": r.get("stderr", ""),
            }
        )
        print(rows[-1], file=sys.stderr)
    return {"benchmark": "bounded", "repeat": args.repeat, "rows": rows}


# -- python-can formats --------------------------------------------------------------------------


def formats(args: argparse.Namespace) -> dict:
    import can
    import numpy as np

    from gbe_filters.drivers.candump import CandumpReader

    work = Path(args.dir or tempfile.mkdtemp(prefix="gbe-formats-"))
    work.mkdir(parents=True, exist_ok=True)
    log, n = make_log(work, args.frames, "big.log")
    rows = [{"format": "candump", "frames": n, **timed(base_replay(log), args.repeat, 3600)}]
    for ext in ("asc", "blf", "trc", "csv"):
        path = work / f"big.{ext}"
        with can.Logger(str(path)) as w:
            for chunk in CandumpReader(log):
                for i in range(len(chunk)):
                    k = int(chunk.dlc[i])
                    w.on_message_received(
                        can.Message(
                            timestamp=float(chunk.t[i]),
                            arbitration_id=int(chunk.can_id[i]),
                            is_extended_id=bool(chunk.extended[i]),
                            data=bytes(chunk.data[i, :k]),
                            dlc=k,
                        )
                    )
        r = timed(base_replay(path), args.repeat, 3600)
        rows.append({"format": ext, "frames": n, "bytes": path.stat().st_size, **r})
        print({k: v for k, v in rows[-1].items() if k not in ("stdout",)}, file=sys.stderr)
        path.unlink()
    for r in rows:
        s = json.loads(r.pop("stdout")) if r["exit"] == 0 else {}
        r["segments"], r["distance_m"] = s.get("segments"), s.get("distance_m")
        r["bad_lines"] = s.get("bad_lines", {}).get("total")
    del np
    return {"benchmark": "formats", "rows": rows}


# -- UDP multicast in a network namespace ---------------------------------------------------------

GROUP = "239.74.163.2"


class Netns:
    """A network namespace with only its loopback up (multicast on, the IPv4 multicast route on lo)."""

    def __init__(self) -> None:
        self.name = f"gbe-udp-{os.getpid()}"

    def __enter__(self) -> Netns:
        subprocess.run(["ip", "netns", "add", self.name], check=True, capture_output=True)
        for cmd in (
            ["ip", "link", "set", "lo", "up"],
            ["ip", "link", "set", "lo", "multicast", "on"],
            ["ip", "route", "add", "224.0.0.0/4", "dev", "lo"],
        ):
            subprocess.run(self.wrap(cmd), check=True, capture_output=True)
        return self

    def wrap(self, cmd: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.name] + cmd

    def __exit__(self, *exc) -> None:
        subprocess.run(["ip", "netns", "delete", self.name], capture_output=True)


def netns_available() -> str | None:
    """None if namespaces can be made here, else why not."""
    import shutil

    if os.geteuid() != 0 or shutil.which("ip") is None:
        return "needs root and iproute2 (ip netns)"
    try:
        import msgpack  # noqa: F401
    except ImportError:
        return "needs msgpack (pip install gbe-filters[udp])"
    name = f"gbe-probe-{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    subprocess.run(["ip", "netns", "delete", name], capture_output=True)
    return None if r.returncode == 0 else f"ip netns add failed: {r.stderr.strip()[:100]}"


def udp_run(ns: Netns, log: Path, speed: float, bad_datagram: bool = False, idle_s: float = 4.0) -> dict:
    """``gbe stream`` (udp_multicast) fed by ``gbe play`` inside ``ns``; both JSON summaries."""
    stream = subprocess.Popen(
        ns.wrap(
            GBE
            + [
                "stream",
                "--interface",
                "udp_multicast",
                "--channel",
                GROUP,
                "--profile",
                "gbe-sim",
                "--json",
                "--idle-timeout",
                str(idle_s),
            ]
        ),
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert "listening" in stream.stderr.readline()
    player = subprocess.Popen(
        ns.wrap(
            GBE
            + [
                "play",
                str(log),
                "--interface",
                "udp_multicast",
                "--channel",
                GROUP,
                "--speed",
                str(speed),
                "--json",
            ]
        ),
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    if bad_datagram:
        time.sleep(1.0)
        code = (
            "import socket; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); "
            f"s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1); s.sendto(b'not msgpack', ('{GROUP}', 43113))"
        )
        subprocess.run(ns.wrap([sys.executable, "-c", code]), check=True)
    p_out, p_err = player.communicate(timeout=3600)
    s_out, s_err = stream.communicate(timeout=3600)
    if player.returncode != 0 or stream.returncode != 0:
        raise RuntimeError(
            f"play exit {player.returncode}: {p_err[-300:]}; stream exit {stream.returncode}: {s_err[-300:]}"
        )
    return {"play": json.loads(p_out), "stream": json.loads(s_out), "stream_stderr": s_err.strip()[-300:]}


def udp(args: argparse.Namespace) -> dict:
    why = netns_available()
    if why:
        return {"benchmark": "udp", "skipped": why, "rows": []}
    from gbe_filters.drivers.candump import CandumpWriter
    from gbe_filters.drivers.synthetic import encode_frames, synthetic_telemetry

    work = Path(args.dir or tempfile.mkdtemp(prefix="gbe-udp-"))
    work.mkdir(parents=True, exist_ok=True)
    sample = ROOT / "gbe_filters" / "data" / "sample_drive.log.gz"
    short = work / "short.log"
    with CandumpWriter(short) as w:
        w.write_frames(encode_frames(synthetic_telemetry(duration_s=60.0, seed=4)))
    plan = [(sample, 0.0), (short, 1.0), (sample, 10.0), (sample, 50.0)]
    if not args.quick:
        flood, n = make_log(work, 2_640_000, "flood.log")
        plan.append((flood, 0.0))
    rows = []
    with Netns() as ns:
        for log, speed in plan:
            ref = json.loads(
                subprocess.run(base_replay(log), env=ENV, capture_output=True, text=True, check=True).stdout
            )
            r = udp_run(ns, log, speed)
            st, pl = r["stream"], r["play"]
            true_lost = pl["frames_sent"] - st["frames_received"] - st["datagrams_malformed"]
            rows.append(
                {
                    "log": log.name,
                    "speed": speed,
                    "frames_sent": pl["frames_sent"],
                    "frames_received": st["frames_received"],
                    "true_lost": true_lost,
                    "counted_lost": st["frames_lost"],
                    "loss_count_error": (st["frames_lost"] - true_lost) / true_lost if true_lost else None,
                    "distance_rel": st["distance_m"] / ref["distance_m"] - 1,
                    "energy_rel": st["energy_out_j"] / ref["energy_out_j"] - 1,
                    "time_source": st["time_source"],
                    "stream_stderr": r["stream_stderr"],
                }
            )
            print(rows[-1], file=sys.stderr)
        r = udp_run(ns, short, 10.0, bad_datagram=True)
        rows.append(
            {
                "log": short.name,
                "speed": 10.0,
                "malformed_datagram": True,
                "frames_sent": r["play"]["frames_sent"],
                "frames_received": r["stream"]["frames_received"],
                "datagrams_malformed": r["stream"]["datagrams_malformed"],
            }
        )
        print(rows[-1], file=sys.stderr)
    return {"benchmark": "udp", "rows": rows}


def base_replay(log: Path) -> list[str]:
    return GBE + ["replay", str(log), "--profile", "gbe-sim", "--json", "--quiet"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("signals", "bounded", "formats", "udp"))
    ap.add_argument("--quick", action="store_true", help="udp: without the 2.64 M-frame flood")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--every", type=int, default=20, help="signals: --checkpoint-every")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=15)
    ap.add_argument("--dir", default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    res = {"signals": signals, "bounded": bounded, "formats": formats, "udp": udp}[args.what](args)
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print(json.dumps({k: v for k, v in res.items() if k != "rows"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
