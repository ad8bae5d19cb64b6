"""Hostile arguments and files against every ``gbe`` command: 0 tracebacks, 0 hangs, 0 destroyed inputs.

Each case runs ``gbe CMD ...`` in a subprocess (timeout ``--timeout`` s, a
hang if it expires) inside a scratch directory, and is judged on:

* ``traceback``  "Traceback" on stderr (python's, a library's or a thread's);
* ``hang``       no exit within the timeout;
* ``destroyed``  an input of the case (a file it names other than as an
                 output, the device nodes, the FIFO and the directory of the
                 scratch directory) changed content or type;
* ``noisy``      a failing case printed more than one line on stderr;
* ``stray``      files left in the scratch directory that are neither inputs
                 nor outputs asked for (temp files, ``.partial``, ``.lock``).

Option kinds, per command: numbers (negative, zero, huge, 1e-300, NaN, inf,
empty, wrong type, a 100-digit integer), input paths (FIFO, ``/dev/zero``-like
and ``/dev/urandom``-like device nodes made with ``mknod`` in the scratch
directory, a directory, a missing file, an empty file, garbage, a model with a
huge integer / NaN / 1e300, and issue 26's: vehicle files nested 50,000 deep, with a 400-digit or
2^63-1 kerb mass, ``speed_ms = [5, 1e300]`` or 1e-9 wide or ``"56"``, a 1e300 HVAC field,
``1 - c3 T = 0``; model files with a negative, zero or rank-1 covariance, ``metadata.config = "x"``,
``ranges.speed_ms = "56"``, nested 50,000 deep; the vehicle file as an output), output paths (FIFO, a ``/dev/full``-like node, a
directory, an input of the same run, a missing directory), hand-made
checkpoints with a valid checksum and wrong field types, and interfaces.
Devices are made in the scratch directory, never written under /dev.

Usage: python scripts/hostile_args.py [--jobs 2] [--timeout 60] [--only CMD ...] [--json]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import hashlib
import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(
    os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]), MPLBACKEND="Agg"
)
NUMBERS = ("-1", "0", "1e308", "1e-300", "nan", "inf", "-inf", "", "abc", "1" * 100)


def make_inputs(d: Path) -> dict[str, str]:
    """Inputs of the cases in ``d``; returns name -> path."""
    sys.path.insert(0, str(ROOT))
    from gbe_filters.drivers.candump import CandumpWriter
    from gbe_filters.drivers.synthetic import encode_frames, synthetic_telemetry
    from gbe_filters.replay.checkpoint import FORMAT, VERSION, _digest

    with CandumpWriter(d / "drive.log") as w:
        w.write_frames(encode_frames(synthetic_telemetry(duration_s=120.0, seed=3)))
    data = ROOT / "gbe_filters" / "data"
    shutil.copy(data / "default_model.json", d / "model.json")
    shutil.copy(data / "gbe_sim.dbc", d / "gbe_sim.dbc")
    shutil.copy(data / "gbe-sim.toml", d / "profile.toml")
    model = json.loads((d / "model.json").read_text())
    bad_models = {
        "model_hugeint": json.dumps(model).replace(
            str(next(iter(model["regimes"]["main"]["theta"].values()))), "9" * 5000, 1
        ),
        "model_nan": json.dumps(model).replace(
            str(next(iter(model["regimes"]["main"]["theta"].values()))), "NaN", 1
        ),
        "model_1e300": json.dumps(model).replace(
            str(next(iter(model["regimes"]["main"]["theta"].values()))), "1e300", 1
        ),
        "model_string": json.dumps(model).replace(
            str(next(iter(model["regimes"]["main"]["theta"].values()))), '"x"', 1
        ),
        "model_bool_ud": json.dumps({**model, "unit_distance_m": True}),
    }
    main_cov = model["regimes"]["main"]["cov"]
    sd = [abs(main_cov[i][i]) ** 0.5 for i in range(len(main_cov))]
    covs = {  # issue 26: covariances that are not positive definite
        "model_cov_negative": [
            [-x if i == j else x for j, x in enumerate(row)] for i, row in enumerate(main_cov)
        ],
        "model_cov_zero": [[0.0] * len(main_cov) for _ in main_cov],
        "model_cov_rank1": [[a * b for b in sd] for a in sd],
    }
    for name, cov in covs.items():
        bad_models[name] = json.dumps(
            {**model, "regimes": {**model["regimes"], "main": {**model["regimes"]["main"], "cov": cov}}}
        )
    bad_models["model_config_x"] = json.dumps({**model, "metadata": {**model["metadata"], "config": "x"}})
    bad_models["model_speed_56"] = json.dumps({**model, "ranges": {**model["ranges"], "speed_ms": "56"}})
    bad_models["model_deep"] = "[" * 50_000 + "]" * 50_000
    for name, text in bad_models.items():
        (d / f"{name}.json").write_text(text)
    leaf = (data / "vehicles" / "leaf-2013-24.toml").read_text()
    for name, (old, new) in BAD_VEHICLE_EDITS.items():
        if old is not None and old not in leaf:  # an edit that matches nothing would test the valid preset
            raise RuntimeError(f"{name}: {old!r} is not in leaf-2013-24.toml (the preset changed)")
        (d / f"{name}.toml").write_text(leaf + new if old is None else leaf.replace(old, new, 1))
    shutil.copy(data / "vehicles" / "leaf-2013-24.toml", d / "car.toml")
    shutil.copy(data / "gbe_town.net.xml.gz", d / "town.net.xml.gz")
    (d / "od.csv").write_text(
        "id,from,to,from_x,from_y\nok,a0b0,f5e5,,\nfar,,f5e5,1e9,1e9\nnone,a0b0,nosuch,,\n"
    )
    (d / "od_bad.csv").write_text("id,from,to,from_x\n1,a0b0,,abc\n")
    (d / "empty.txt").write_text("")
    (d / "garbage.bin").write_bytes(os.urandom(4096))
    (d / "adir").mkdir()
    os.mkfifo(d / "fifo")
    for name, minor in (("zero", 5), ("full", 7), ("urandom", 9)):
        os.mknod(d / f"dev_{name}", 0o666 | stat.S_IFCHR, os.makedev(1, minor))
    for i, payload in enumerate(
        [
            {"kind": "replay", "inputs": 5},
            {"kind": "replay", "inputs": {"logs": "x"}},
            {"kind": "replay", "inputs": None, "settings": []},
            {"kind": 7},
            {"kind": "stream", "settings": {}, "state": {"tracker": 3}},
            {"kind": "replay", "inputs": {"logs": [], "dbc": 1}},
            [],
        ]
    ):
        body = json.dumps(payload, sort_keys=True, separators=(",", ":"))
        (d / f"ck{i}.ck").write_text(
            f'{{"format":"{FORMAT}","version":{VERSION},"sha256":"{_digest(body)}","payload":{body}}}\n'
        )
    return {p.name: str(p) for p in d.iterdir()}


def fingerprint(d: Path) -> dict[str, str]:
    """Type and content hash of every entry of ``d`` (devices and FIFOs by type only: never read)."""
    out = {}
    for p in d.iterdir():
        st = os.lstat(p)
        if stat.S_ISREG(st.st_mode):
            out[p.name] = "file:" + hashlib.sha256(p.read_bytes()).hexdigest()
        elif stat.S_ISDIR(st.st_mode):
            out[p.name] = "dir:" + ",".join(sorted(x.name for x in p.iterdir()))
        else:
            out[p.name] = f"mode:{stat.S_IFMT(st.st_mode)}:{st.st_rdev}"
    return out


BAD_VEHICLE_EDITS: dict[
    str, tuple[str | None, str]
] = {  # issue 26: (text of the Leaf preset, its replacement)
    "veh_deep": (None, "\n[x]\ny = " + "[" * 50_000 + "]" * 50_000 + "\n"),
    "veh_int400": ("kerb_kg = 1520.0", "kerb_kg = " + "9" * 400),
    "veh_kerb_2_63": ("kerb_kg = 1520.0", "kerb_kg = 9223372036854775807"),
    "veh_speed_1e300": ("speed_ms = [5.0, 40.0]", "speed_ms = [5, 1e300]"),
    "veh_speed_narrow": ("speed_ms = [5.0, 40.0]", "speed_ms = [5.0, 5.000000001]"),
    "veh_speed_56": ("speed_ms = [5.0, 40.0]", 'speed_ms = "56"'),
    "veh_heat_1e300": ("heating_w_per_k = 100.0", "heating_w_per_k = 1e300"),
    "veh_c3_zero": (
        'model = "paper"\nc1 = 0.00961                 # 0.008 at 25 C / 0.8325\nc2 = 0.0\nc3 = 0.0067',
        'model = "road-load"\na_n = 150.0\nb_n_per_ms = 1.0\nc_n_per_ms2 = 0.5\nc3 = 0.05\ntest_temperature_c = 20.0',
    ),
}
VEHICLES = tuple(f"{name}.toml" for name in BAD_VEHICLE_EDITS)
BAD_INPUTS = ("fifo", "dev_zero", "dev_urandom", "adir", "missing", "empty.txt", "garbage.bin")
BAD_OUTPUTS = ("fifo", "dev_full", "adir", "drive.log", "model.json", "nodir/x")
MODELS = BAD_INPUTS + (
    "model_hugeint.json",
    "model_nan.json",
    "model_1e300.json",
    "model_string.json",
    "model_bool_ud.json",
    "model_cov_negative.json",
    "model_cov_zero.json",
    "model_cov_rank1.json",
    "model_config_x.json",
    "model_speed_56.json",
    "model_deep.json",
)

COMMANDS: dict[str, dict] = {
    "replay": {
        "base": ["drive.log", "--profile", "gbe-sim"],
        "numbers": [
            "--forgetting",
            "--saturation",
            "--segment-m",
            "--max-speed-range",
            "--checkpoint-every",
            "--chunk-bytes",
            "--mass",
            "--max-gap",
        ],
        "inputs": ["LOG", "--profile", "--dbc", "--model", "--vehicle"],
        "outputs": ["--out", "--checkpoint", "--save-model", "--plot"],
        "checkpoints": True,
        "extra": [
            ["--link-groups", ""],
            ["--link-groups", "nan"],
            ["--link-groups", "base,base"],
            ["--link-groups", "base", "--estimator", "rls"],
            ["--regressor", "nan"],
            ["--vehicle", "no-such-car"],
            ["--vehicle", "paper", "--model", "drive.log"],
            ["--vehicle", "car.toml", "--out", "car.toml"],
            ["--vehicle", "car.toml", "--save-model", "car.toml"],
            ["--vehicle", "car.toml", "--checkpoint", "car.toml"],
        ],
    },
    "stream": {
        "base": [
            "--self-test",
            "--log",
            "drive.log",
            "--profile",
            "gbe-sim",
            "--idle-timeout",
            "1",
            "--quiet",
        ],
        "numbers": [
            "--speed",
            "--rx-queue",
            "--idle-timeout",
            "--max-frames",
            "--retries",
            "--loss-warn",
            "--segment-m",
        ],
        "inputs": ["--log", "--model", "--profile", "--dbc"],
        "outputs": ["--checkpoint"],
        "checkpoints": True,
    },
    "play": {
        "base": ["drive.log", "--interface", "virtual", "--channel", "hostile"],
        "numbers": ["--speed"],
        "inputs": ["LOG"],
        "outputs": [],
        "interfaces": ["--interface"],
    },
    "fit": {
        "base": ["--sets", "32", "--points", "6", "--drag-sets", "2", "--out", "fit.json", "--quiet"],
        "numbers": ["--sets", "--points", "--drag-sets", "--noise", "--seed"],
        "inputs": ["--vehicle"],
        "outputs": ["--out"],
        "extra": [["--vehicle", "car.toml", "--out", "car.toml"]],
    },
    "validate": {
        "base": ["--n-test", "20"],
        "numbers": ["--seed", "--n-test"],
        "inputs": ["--model"],
        "outputs": ["--plots"],
        "models": True,
        "extra": [["--json"]],
    },
    "compare": {
        "base": ["--segments", "20"],
        "numbers": ["--segments", "--seed", "--noise", "--forgetting", "--saturation"],
        "inputs": ["--model"],
        "outputs": ["--plot"],
        "models": True,
    },
    "route": {
        "base": ["--json"],
        "numbers": [
            "--temp",
            "--mass",
            "--wind",
            "--snap-radius",
            "--local-radius",
            "--time-budget",
            "--regen-efficiency",
            "--regen-max-power",
            "--regen-cutoff",
            "--pareto",
            "--depart",
        ],
        "inputs": ["--model", "--net", "--od", "--vehicle"],
        "outputs": ["--plot", "--geojson", "--rou"],
        "models": True,
        "extra": [
            ["--from-xy", "1e308,1e308", "--to", "f5e5"],  # issue 26: places far away
            ["--from-lonlat", "90,0", "--to", "f5e5"],
            ["--from", "a0b0", "--to-xy", "-1e12,5"],
            ["--od", "od.csv"],  # trips that cannot be routed are counted, not fatal
            ["--od", "od_bad.csv"],
            ["--od", "od.csv", "--out", "od.csv"],  # an output onto the OD file
            ["--od", "od.csv", "--out", "x.csv", "--rou", "x.csv"],  # two outputs on one file
            ["--od", "od.csv", "--geojson", "x.geojson"],  # the bundled net has no projection
            ["--vehicle", "car.toml", "--geojson", "car.toml"],
            ["--vehicle", "car.toml", "--model", "model.json"],  # a model of another car
            ["--allow-extrapolation", "--temp", "1e308"],
            ["--allow-extrapolation", "--temp", "99"],
            ["--speed-range", "nan", "1"],
            ["--speed-range", "0", "0"],
        ],
    },
    "sumo": {
        "base": ["--steps", "20", "--json"],
        "numbers": [
            "--temp",
            "--mass",
            "--wind",
            "--steps",
            "--step",
            "--seed",
            "--noise",
            "--ageing",
            "--traffic",
            "--prior-rel-std",
            "--realtime",
            "--segment-m",
        ],
        "inputs": ["--net", "--model", "--vehicle"],
        "outputs": ["--out", "--can-log"],
        "models": True,
        "extra": [
            ["--vehicle", "car.toml", "--out", "car.toml"],
            ["--vehicle", "car.toml", "--can-log", "car.toml"],
            ["--vehicle", "car.toml", "--plant", "fastsim"],
            ["--vehicle", "car.toml", "--plant", "sumo", "--sumo-vehicle", "default"],
            ["--out", "x.csv", "--can-log", "x.csv"],
        ],
    },
    "net": {
        "base": ["info"],
        "numbers": [],
        "inputs": [],
        "outputs": [],
        "extra": [
            ["town.net.xml.gz", "--json"],
            ["town.net.xml.gz", "--vclass", "bicycle"],
            ["town.net.xml.gz", "--vclass", ""],
            *(
                [v]
                for v in ("fifo", "dev_zero", "dev_urandom", "adir", "missing", "empty.txt", "garbage.bin")
            ),
        ],
    },
    "fleet": {
        "base": ["drive.log", "--profile", "gbe-sim", "--workers", "1"],
        "numbers": ["--workers", "--retries", "--alpha", "--min-updates", "--connect-timeout", "--segment-m"],
        "inputs": ["LOG", "--model"],
        "outputs": ["--out"],
        "extra": [["--workers", "100000"]],
    },
    "demo": {
        "base": ["--duration", "20", "--out-dir", "demo_out"],
        "numbers": ["--duration", "--seed", "--ageing", "--replan-every"],
        "inputs": [],
        "outputs": ["--out-dir"],
    },
}


def replace_opt(base: list[str], opt: str, value: str) -> list[str]:
    """``base`` with ``opt``'s value set (replaced if present, appended otherwise); LOG = the first positional."""
    out = list(base)
    if opt == "LOG":
        return [value] + out[1:]
    if opt in out:
        out[out.index(opt) + 1] = value
        return out
    return out + [opt, value]


def cases(only: list[str] | None) -> list[tuple[str, str, list[str]]]:
    out = []
    for cmd, spec in COMMANDS.items():
        if only and cmd not in only:
            continue
        base = spec["base"]
        for opt in spec["numbers"]:
            for v in NUMBERS:
                out.append((cmd, f"{opt}={v!r}", replace_opt(base, opt, v)))
        for opt in spec["inputs"]:
            values = MODELS if opt == "--model" else BAD_INPUTS + (VEHICLES if opt == "--vehicle" else ())
            for v in values:
                out.append((cmd, f"{opt} {v}", replace_opt(base, opt, v)))
        for opt in spec["outputs"]:
            for v in BAD_OUTPUTS:
                out.append((cmd, f"{opt} {v}", replace_opt(base, opt, v)))
        if "--out" in spec["outputs"] and "--checkpoint" in spec["outputs"]:
            out.append((cmd, "--out X --checkpoint X", base + ["--out", "same.x", "--checkpoint", "same.x"]))
        if spec.get("checkpoints"):
            for i in range(7):
                out.append(
                    (cmd, f"--resume hand-made ck{i}", base + ["--checkpoint", f"ck{i}.ck", "--resume"])
                )
            for v in ("fifo", "dev_zero", "dev_urandom", "adir"):
                out.append((cmd, f"--resume --checkpoint {v}", base + ["--checkpoint", v, "--resume"]))
        for opt in spec.get("interfaces", []):
            for v in ("kvaser", "nonexistent", "", "socketcan", "udp_multicast"):
                out.append((cmd, f"{opt} {v!r}", replace_opt(base, opt, v)))
        for extra in spec.get("extra", []):
            out.append((cmd, " ".join(extra), base + extra))
    return out


OUTPUT_OPTIONS = {o for spec in COMMANDS.values() for o in spec["outputs"]}
DIR_OUTPUTS = {"--plots", "--out-dir"}
SPECIAL = ("fifo", "dev_zero", "dev_full", "dev_urandom", "adir")


def protected(argv: list[str]) -> set[str]:
    """What a case must leave intact: the files it reads (any argument not the value of an output option), the special files."""
    names = set(SPECIAL)
    for i, a in enumerate(argv):
        if not a.startswith("-") and not (i and argv[i - 1] in OUTPUT_OPTIONS):
            names.add(a)
    return names


def run_case(case: tuple[str, str, list[str]], timeout: float, keep: Path) -> dict:
    cmd, name, argv = case
    d = Path(tempfile.mkdtemp(prefix="hostile-", dir=keep))
    make_inputs(d)
    before = fingerprint(d)
    try:
        r = subprocess.run(
            [sys.executable, "-m", "gbe_filters.replay", cmd, *argv],
            cwd=d,
            env=ENV,
            capture_output=True,
            text=True,
            timeout=timeout,
            stdin=subprocess.DEVNULL,
        )
        code, err = r.returncode, r.stderr
    except subprocess.TimeoutExpired as exc:
        code, err = (
            "hang",
            (exc.stderr or b"").decode(errors="replace")
            if isinstance(exc.stderr, bytes)
            else (exc.stderr or ""),
        )
    after = fingerprint(d)
    destroyed = sorted(k for k in before if after.get(k) != before[k] and k in protected(argv))
    asked = {Path(a).parts[0] for a in argv if a and not a.startswith("-")}
    stray = sorted(
        k for k in after if k not in before and not any(k == a or k.startswith(a + ".") for a in asked)
    )
    dir_outputs = DIR_OUTPUTS | ({"--out"} if cmd == "fleet" else set())
    if any(argv[i - 1] in dir_outputs for i, a in enumerate(argv) if a == "adir" and i):
        destroyed = [
            k for k in destroyed if k != "adir"
        ]  # a directory given as an output directory is written into
    lines = [ln for ln in err.splitlines() if ln.strip()]
    res = {
        "command": cmd,
        "case": name,
        "exit": code,
        "traceback": "Traceback" in err,
        "hang": code == "hang",
        "destroyed": destroyed,
        "stray": stray,
        "noisy": code not in (0, "hang") and len(lines) > 1,
        "internal": "internal error" in err,
        "stderr": err.strip()[-300:],
    }
    shutil.rmtree(d, ignore_errors=True)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=90.0)
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if os.geteuid() != 0:
        print("hostile_args: needs root (mknod for the device-node cases)", file=sys.stderr)
        return 2
    todo = cases(args.only)
    keep = Path(tempfile.mkdtemp(prefix="gbe-hostile-"))
    results = []
    with cf.ThreadPoolExecutor(args.jobs) as ex:
        for r in ex.map(lambda c: run_case(c, args.timeout, keep), todo):
            results.append(r)
            bad = r["traceback"] or r["hang"] or r["destroyed"] or r["stray"] or r["noisy"] or r["internal"]
            if bad:
                print(
                    f"{r['command']} {r['case']}: {json.dumps({k: r[k] for k in ('exit', 'traceback', 'hang', 'destroyed', 'stray', 'noisy')})}"
                    f" {r['stderr'][-200:]!r}",
                    file=sys.stderr,
                )
    shutil.rmtree(keep, ignore_errors=True)
    summary = {
        "cases": len(results),
        "tracebacks": sum(r["traceback"] for r in results),
        "hangs": sum(r["hang"] for r in results),
        "destroyed": sum(bool(r["destroyed"]) for r in results),
        "stray_files": sum(bool(r["stray"]) for r in results),
        "noisy": sum(r["noisy"] for r in results),
        "internal_errors": sum(r["internal"] for r in results),
        "exit_codes": {
            str(k): sum(r["exit"] == k for r in results)
            for k in sorted({r["exit"] for r in results}, key=str)
        },
        "per_command": {c: sum(r["command"] == c for r in results) for c in COMMANDS},
    }
    print(json.dumps({"summary": summary, "results": results} if args.json else summary, indent=1))
    failed = summary["tracebacks"] or summary["hangs"] or summary["destroyed"] or summary["internal_errors"]
    return 0 if not failed else 1


if __name__ == "__main__":
    sys.exit(main())
