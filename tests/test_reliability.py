"""Issue 15 (Reliability II), the deterministic regression cases.

Interrupts saved only at chunk boundaries (SIGINT, SIGTERM, SIGKILL resume
bit-identically), outputs that never harm inputs, locks, resume verifying its
inputs, special files never read, bounded work per input, python-can formats
streamed with bad lines counted, the stream's time base and loss counting,
argument types, model values on load, the last-resort error handler.  The
full figures (20 random trials per signal on a 1 M-frame log, the hostile
table, UDP in a network namespace) are in benchmarks/reliability.py and
scripts/hostile_args.py.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from can_fixtures import encode, synthetic_telemetry, write_log

from gbe_filters.drivers.can_decode import SignalExtractor
from gbe_filters.drivers.frames import CanFrames
from gbe_filters.drivers.pycan_log import PycanReader, read_log
from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import InputError, ModelFileError, OutputError
from gbe_filters.filters.online import OnlineModel
from gbe_filters.replay import argtypes
from gbe_filters.replay.checkpoint import RunLock, load_checkpoint
from gbe_filters.replay.cli import main

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
GBE = [sys.executable, "-m", "gbe_filters.replay"]


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    """A 40-minute synthetic drive as a plain candump log (about 53,000 frames)."""
    return write_log(
        tmp_path_factory.mktemp("rel") / "drive.log", synthetic_telemetry(duration_s=2400.0, seed=5)
    )


def replay_args(log: Path, d: Path, *extra) -> list[str]:
    return [
        "replay",
        str(log),
        "--profile",
        "gbe-sim",
        "--checkpoint",
        str(d / "r.ck"),
        "--out",
        str(d / "r.csv"),
        "--checkpoint-every",
        "2",
        "--chunk-bytes",
        "4096",
        "--quiet",
        "--json",
        *map(str, extra),
    ]


def state(ck: Path) -> tuple[list, list]:
    online = OnlineModel.from_state_dict(load_checkpoint(ck)["state"]["tracker"]["online"])
    return (
        [online.estimators[r].theta.tolist() for r in ("main", "tail")],
        [online.estimators[r].P.tolist() for r in ("main", "tail")],
    )


def one_line_error(capsys, argv: list[str], code: int = 2) -> str:
    try:
        got = main(argv)
    except SystemExit as exc:
        got = exc.code
    out, err = capsys.readouterr()
    assert got == code, (out, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.fixture(scope="module")
def reference(log, tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    subprocess.run(GBE + replay_args(log, d), env=ENV, check=True, capture_output=True)
    return state(d / "r.ck"), (d / "r.csv").read_bytes()


# -- interrupts --------------------------------------------------------------------------------------


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGKILL, -9)])
def test_signal_mid_run_then_resume_is_bit_identical(log, reference, tmp_path, sig, code):
    proc = subprocess.Popen(
        GBE + replay_args(log, tmp_path), env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 60
    while not (tmp_path / "r.ck").exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.002)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert b"Traceback" not in err
    if sig != signal.SIGKILL:
        assert not load_checkpoint(tmp_path / "r.ck")["finished"]
    r = subprocess.run(
        GBE + replay_args(log, tmp_path, "--resume"), env=ENV, capture_output=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert (state(tmp_path / "r.ck"), (tmp_path / "r.csv").read_bytes()) == reference
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "r.ck",
        "r.ck.prev",
        "r.csv",
    ]  # no lock, temp or partial left


def test_signal_inside_a_chunk_is_saved_at_the_chunk_boundary(log, reference, tmp_path, monkeypatch, capsys):
    """The regression of the SIGINT trials that resumed to 3141 instead of 3142 segments: the half-done chunk."""
    from gbe_filters.replay.pipeline import CanPipeline

    calls = {"n": 0}
    feed = CanPipeline.feed

    def feed_with_signal(self, frames):
        calls["n"] += 1
        if calls["n"] == 40:
            os.kill(os.getpid(), signal.SIGINT)  # lands inside this chunk's decode/segment/update
        return feed(self, frames)

    monkeypatch.setattr(CanPipeline, "feed", feed_with_signal)
    argv = replay_args(log, tmp_path)
    assert main(argv) == 130
    ck = load_checkpoint(tmp_path / "r.ck")
    assert ck["state"]["decoder"]["seq"] > 0 and not ck["finished"]
    monkeypatch.setattr(CanPipeline, "feed", feed)
    capsys.readouterr()
    assert main(argv + ["--resume"]) == 0
    assert (state(tmp_path / "r.ck"), (tmp_path / "r.csv").read_bytes()) == reference


def test_stream_saves_on_sigterm_and_exits_143(tmp_path):
    ck = tmp_path / "s.ck"
    proc = subprocess.Popen(
        GBE
        + [
            "stream",
            "--interface",
            "virtual",
            "--channel",
            "gbe-term",
            "--profile",
            "gbe-sim",
            "--checkpoint",
            str(ck),
            "--json",
        ],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert "listening" in proc.stderr.readline()
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 143, err
    assert "Traceback" not in err and json.loads(out)["frames"] == 0
    assert load_checkpoint(ck)["kind"] == "stream"


# -- outputs never harm inputs -------------------------------------------------------------------------


def test_output_equal_to_an_input_is_refused_and_the_input_kept(log, tmp_path, capsys):
    before = log.read_bytes()
    for opt in ("--out", "--checkpoint"):
        err = one_line_error(capsys, ["replay", str(log), "--profile", "gbe-sim", opt, str(log)])
        assert "is the input" in err
    link = tmp_path / "alias.log"
    os.link(log, link)  # the same file under another name
    assert "is the input" in one_line_error(
        capsys, ["replay", str(log), "--profile", "gbe-sim", "--out", str(link)]
    )
    same = tmp_path / "same"
    assert "--out and --checkpoint name the same file" in one_line_error(
        capsys, ["replay", str(log), "--profile", "gbe-sim", "--out", str(same), "--checkpoint", str(same)]
    )
    png = tmp_path / "x.png"  # the message names the two options that collide (issue 26: it named --out)
    assert "--save-model and --plot name the same file" in one_line_error(
        capsys, ["replay", str(log), "--profile", "gbe-sim", "--save-model", str(png), "--plot", str(png)]
    )
    assert log.read_bytes() == before


def test_fifo_directory_and_device_outputs_are_refused_without_stray_files(log, tmp_path, capsys):
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "adir").mkdir()
    targets = ["fifo", "adir"]
    if os.geteuid() == 0:
        os.mknod(tmp_path / "full", 0o666 | stat.S_IFCHR, os.makedev(1, 7))
        targets.append("full")
    for name in targets:
        err = one_line_error(
            capsys, ["replay", str(log), "--profile", "gbe-sim", "--out", str(tmp_path / name)]
        )
        assert "refused" in err or "not a regular file" in err
    assert not stat.S_ISREG(os.stat(tmp_path / "fifo").st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(targets)
    if "full" in targets:
        assert stat.S_ISCHR(os.stat(tmp_path / "full").st_mode)
    with pytest.raises(OutputError, match="not a regular file"):
        from gbe_filters.files.atomic import write_atomic

        write_atomic(tmp_path / "fifo", b"x")


def test_a_second_run_on_the_same_out_fails_at_once(log, tmp_path, capsys):
    with RunLock(tmp_path / "r.csv"):
        t = time.monotonic()
        err = one_line_error(
            capsys, ["replay", str(log), "--profile", "gbe-sim", "--out", str(tmp_path / "r.csv")]
        )
        assert "in use by another run" in err and time.monotonic() - t < 10
    assert not (tmp_path / "r.csv.lock").exists()
    with RunLock(tmp_path / "x"):  # a lock left by a killed run is not held: taken over
        pass


# -- resume verifies its inputs ----------------------------------------------------------------------------


def _interrupted_run(log: Path, d: Path, *extra: str) -> list[str]:
    """A checkpoint from the middle of a run (its .prev), with the CSV as it was then."""
    argv = replay_args(log, d, *extra)
    assert main(argv) == 0
    os.replace(d / "r.ck.prev", d / "r.ck")
    ck = load_checkpoint(d / "r.ck")
    data = (d / "r.csv").read_bytes()
    (d / "r.csv.partial").write_bytes(data[: ck["csv"]["bytes"] + 10])
    os.unlink(d / "r.csv")
    return argv + ["--resume"]


def test_changed_log_dbc_or_csv_is_refused_on_resume(log, tmp_path, capsys):
    import shutil

    mine = tmp_path / "drive.log"
    shutil.copy(log, mine)
    dbc = tmp_path / "gbe_sim.dbc"
    shutil.copy(ROOT / "gbe_filters" / "data" / "gbe_sim.dbc", dbc)
    argv = _interrupted_run(mine, tmp_path, "--dbc", str(dbc))
    capsys.readouterr()
    data = bytearray(mine.read_bytes())
    data[-100] ^= 1  # edited far past the first MiB... of a small log: the last lines; same size
    mine.write_bytes(bytes(data))
    assert "changed since checkpoint" in one_line_error(capsys, argv)
    data[-100] ^= 1
    mine.write_bytes(bytes(data))
    text = dbc.read_text()
    dbc.write_text(
        text.replace("Battery current", "Battery kurrent")
    )  # edited in place: same path, same size
    err = one_line_error(capsys, argv)
    assert "DBC" in err and "changed since checkpoint" in err
    dbc.write_text(text)
    partial = tmp_path / "r.csv.partial"
    keep = partial.read_bytes()
    partial.write_bytes(keep[:100])
    assert "has 100 of" in one_line_error(capsys, argv)
    partial.write_bytes(keep.replace(b",", b";", 1))
    assert "differs from what was written" in one_line_error(capsys, argv)
    partial.unlink()
    assert "is missing" in one_line_error(capsys, argv)
    partial.write_bytes(keep)
    other = [a if a != str(tmp_path / "r.csv") else str(tmp_path / "other.csv") for a in argv]
    assert "wrote its CSV to" in one_line_error(capsys, other)
    assert main(argv) == 0  # the untouched state resumes


def test_relative_profile_that_resolves_elsewhere_is_refused(log, tmp_path, capsys, monkeypatch):
    import shutil

    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        shutil.copy(ROOT / "gbe_filters" / "data" / "gbe-sim.toml", tmp_path / sub / "p.toml")
        shutil.copy(ROOT / "gbe_filters" / "data" / "gbe_sim.dbc", tmp_path / sub / "gbe_sim.dbc")
    argv = [
        "replay",
        str(log),
        "--profile",
        "p.toml",
        "--checkpoint",
        str(tmp_path / "c.ck"),
        "--checkpoint-every",
        "1000",
    ]
    monkeypatch.chdir(tmp_path / "a")
    assert main(argv + ["--quiet"]) == 0
    monkeypatch.chdir(tmp_path / "b")
    capsys.readouterr()
    assert "another profile" in one_line_error(capsys, argv + ["--resume"])


def test_hand_made_checkpoints_with_valid_checksums_are_one_line_errors(log, tmp_path, capsys):
    from gbe_filters.replay.checkpoint import save_checkpoint

    good = tmp_path / "good.ck"
    assert main(["replay", str(log), "--profile", "gbe-sim", "--checkpoint", str(good), "--quiet"]) == 0
    payload = load_checkpoint(good)
    bad = [
        {**payload, "state": 5},
        {**payload, "position": "x"},
        {**payload, "line_stats": [{"kinds": 3}]},
        {**payload, "inputs": 7},
        {**payload, "position": {"file": 99, "reader": None}},
        {**payload, "state": {**payload["state"], "segmenter": {"prev": "x"}}},
        {**payload, "finished": []},
    ]
    for i, p in enumerate(bad):
        ck = tmp_path / f"bad{i}.ck"
        save_checkpoint(ck, p)
        one_line_error(
            capsys, ["replay", str(log), "--profile", "gbe-sim", "--checkpoint", str(ck), "--resume"]
        )


# -- special files are never read ------------------------------------------------------------------------------


def test_fifo_and_devices_as_inputs_are_one_line_errors_not_hangs(tmp_path):
    os.mkfifo(tmp_path / "fifo")
    cases = [
        ["replay", "fifo", "--profile", "gbe-sim"],
        ["replay", "/dev/zero", "--profile", "gbe-sim"],
        ["replay", "/dev/urandom", "--profile", "gbe-sim"],
        ["validate", "--model", "/dev/zero"],
        ["replay", "x.log", "--profile", "/dev/zero"],
        ["play", "fifo", "--interface", "virtual", "--channel", "x"],
        ["validate", "--model", "fifo"],
    ]
    (tmp_path / "x.log").write_text("")
    for argv in cases:
        r = subprocess.run(GBE + argv, cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, (
            argv,
            r.stderr,
        )
        assert "not a regular" in r.stderr, r.stderr


def test_oversize_model_file_is_refused_without_reading_it(tmp_path):
    from gbe_filters.files.fileio import MAX_SMALL_FILE_BYTES
    from gbe_filters.model.modelfile import read_model_file

    big = tmp_path / "big.json"
    with open(big, "wb") as fh:
        fh.truncate(MAX_SMALL_FILE_BYTES + 1)  # sparse: no disk used
    with pytest.raises(ModelFileError, match="larger than"):
        read_model_file(big)


# -- bounded work per input -------------------------------------------------------------------------------------


FLOAT_DBC = (
    'VERSION ""\nNS_ :\nBS_:\nBU_: A\nBO_ 256 D: 8 A\n SG_ V : 0|32@1- (1,0) [0|0] "km/h" A\n'
    'BO_ 272 B: 8 A\n SG_ U : 0|16@1+ (0.01,0) [0|0] "V" A\n SG_ I : 16|16@1- (0.05,0) [0|0] "A" A\n'
    'BO_ 288 E: 8 A\n SG_ T : 0|16@1- (0.01,0) [0|0] "degC" A\nSIG_VALTYPE_ 256 V : 1;\n'
)


def _float_profile(d: Path, scale: str = "") -> Path:
    (d / "f.dbc").write_text(FLOAT_DBC)
    p = d / "f.toml"
    p.write_text(
        f'name = "f"\ndbc = ["f.dbc"]\n[signals]\nspeed = {{ signal = "V", unit = "km/h"{scale} }}\n'
        'voltage = { signal = "U", unit = "V" }\ncurrent = { signal = "I", unit = "A", discharge = "positive" }\n'
        'temperature = { signal = "T", unit = "degC" }\n'
    )
    return p


def _float_log(d: Path, bad: float | None) -> Path:
    from gbe_filters.drivers.candump import CandumpWriter

    fr = encode(synthetic_telemetry(duration_s=600.0, seed=6))
    sel = np.flatnonzero(fr.can_id == 0x100)
    kmh = (fr.data[sel, 0].astype(np.uint16) | (fr.data[sel, 1].astype(np.uint16) << 8)) * 0.01
    fr.data[sel] = 0
    fr.data[sel[:, None], np.arange(4)] = kmh.astype("<f4").view(np.uint8).reshape(-1, 4)
    if bad is not None:
        fr.data[sel[len(sel) // 2], :4] = np.array([bad], "<f4").view(np.uint8)
    path = d / ("bad.log" if bad is not None else "clean.log")
    with CandumpWriter(path) as w:
        w.write_frames(fr)
    return path


def test_one_float32_3e38_frame_is_counted_not_integrated(tmp_path, capsys):
    prof = _float_profile(tmp_path)
    runs = {}
    for bad in (None, 3e38):
        t = time.perf_counter()
        assert (
            main(["replay", str(_float_log(tmp_path, bad)), "--profile", str(prof), "--json", "--quiet"]) == 0
        )
        runs[bad] = (time.perf_counter() - t, json.loads(capsys.readouterr().out))
    clean, hit = runs[None][1], runs[3e38][1]
    assert hit["signals"]["speed"]["invalid"] == 1 and clean["signals"]["speed"]["invalid"] == 0
    assert hit["distance_m"] < 1.01 * clean["distance_m"]
    assert abs(hit["segments"] - clean["segments"]) <= 1


def test_segment_length_and_profile_scale_are_bounded(log, tmp_path, capsys):
    for v in ("1e-300", "0.01", "1e9"):
        assert "segment-m" in one_line_error(
            capsys, ["replay", str(log), "--profile", "gbe-sim", "--segment-m", v]
        )
    assert "scale" in one_line_error(
        capsys, ["replay", str(log), "--profile", str(_float_profile(tmp_path, ", scale = 1e308"))]
    )
    with pytest.raises(InputError):
        SegmenterConfig(segment_m=1e-300)


def test_segmenter_drops_out_of_range_samples_and_bounds_its_work():
    n = 2000
    t = np.arange(n) * 0.1
    v = np.full(n, 20.0)
    v[1000] = 1e30  # finite, absurd: once 2e28 segment boundaries in one interval
    tel = Telemetry(
        t=t,
        speed_ms=v,
        power_w=np.full(n, 2e4),
        temperature_c=np.full(n, 15.0),
        grade_deg=np.zeros(n),
        mass_kg=np.full(n, 1000.0),
        wind_ms=np.zeros(n),
        hvac_w=np.full(n, np.nan),
    )
    seg = Segmenter()
    out = seg.push(tel)
    assert seg.counts.samples_out_of_range == 1
    assert len(out) == 7 and abs(seg.totals["distance_m"] - 20.0 * 199.9) < 1e-6


def test_float16_signals_decode_like_cantools():
    dbc = 'VERSION ""\nNS_ :\nBS_:\nBU_: A\nBO_ 100 M: 8 A\n SG_ H : 8|16@1- (1,0) [0|0] "A" A\nSIG_VALTYPE_ 100 H : 1;\n'
    msg = cantools.database.load_string(dbc, "dbc", strict=False).messages[0]
    values = np.array([100.0, -0.5, 65504.0, 1e-4, 3.14], np.float16)
    data = np.zeros((len(values), 8), np.uint8)
    data[:, 1:3] = values.view(np.uint8).reshape(-1, 2)
    got = SignalExtractor(msg.signals[0]).physical(data)
    want = [msg.decode(bytes(row), decode_choices=False)["H"] for row in data]
    assert got[0] == 100.0
    np.testing.assert_allclose(got, want, rtol=1e-12)


# -- python-can formats streamed, bad lines counted -----------------------------------------------------------------


@pytest.fixture(scope="module")
def messages():
    fr = encode(synthetic_telemetry(duration_s=120.0, seed=7))
    return fr, [
        can.Message(
            timestamp=1.7e9 + float(fr.t[i]),
            arbitration_id=int(fr.can_id[i]),
            is_extended_id=False,
            data=bytes(fr.data[i, : fr.dlc[i]]),
        )
        for i in range(len(fr))
    ]


@pytest.mark.parametrize(
    "ext, bad_line, kind",
    [
        ("csv", "1700000000.5,0xZZ,0,0,0,8,AAAAAAAAAAA=\n", "bad_hex"),
        ("csv", "1700000000.5,0x100,0,0,0\n", "malformed"),
        ("asc", " 12.000000 1  1ZZ             Rx   d 8 00 00 00 00 00 00 00 00\n", "bad_hex"),
        ("trc", "    999        12.000 DT  1      0100 Rx -  8    00 GG\n", "malformed"),
        ("asc", "1.0 1 " + "7" * 10_000 + " Rx d 8\n", "malformed"),
    ],
)
def test_one_bad_line_is_counted_and_never_rejects_the_log(tmp_path, messages, ext, bad_line, kind):
    fr, msgs = messages
    path = tmp_path / f"x.{ext}"
    with can.Logger(str(path)) as w:
        for m in msgs:
            w.on_message_received(m)
    lines = path.read_text().splitlines(True)
    k = len(lines) // 2
    path.write_text("".join(lines[:k] + [bad_line] + lines[k:]))
    frames, stats = read_log(path)
    assert len(frames) == len(fr)
    assert stats.counts == {kind: 1} and stats.first[kind] == [k + 1]


def test_python_can_reader_resumes_at_its_position(tmp_path, messages):
    fr, msgs = messages
    path = tmp_path / "x.blf"
    with can.Logger(str(path)) as w:
        for m in msgs:
            w.on_message_received(m)
    whole, _ = read_log(path)
    r = PycanReader(path, chunk_frames=300)
    it = iter(r)
    parts = [next(it), next(it)]
    parts += list(PycanReader(path, chunk_frames=500, state=r.state, stats=r.stats))
    got = CanFrames.concat(parts)
    assert np.array_equal(got.t, whole.t) and np.array_equal(got.data, whole.data)


# -- streams: time base, loss, malformed datagrams ------------------------------------------------------------------


def test_loss_counter_counts_per_id_against_its_period():
    from gbe_filters.replay.stream import LossCounter

    rng = np.random.default_rng(1)
    t = np.concatenate([np.arange(0, 100, 0.1), np.arange(0.05, 100, 0.5)])
    key = np.concatenate([np.full(1000, 1), np.full(200, 2)])
    order = np.argsort(t, kind="stable")
    keep = rng.random(len(t)) > 0.3
    keep[:80] = True
    lc = LossCounter()
    for chunk in np.array_split(order[keep[order]], 7):
        lc.add(t[chunk], key[chunk])
    assert (
        lc.lost == int(np.count_nonzero(~keep[order][: np.flatnonzero(keep[order])[-1]]))
        or abs(lc.lost - np.count_nonzero(~keep)) <= 2
    )  # the very last frames of an id cannot be known lost


def test_stream_takes_the_frames_time_base_and_counts_sequence_loss():
    import threading

    from gbe_filters.replay.playback import SendCounts, play
    from gbe_filters.replay.stream import StreamConfig, stream

    fr = encode(synthetic_telemetry(duration_s=300.0, seed=8))
    msgs = [
        can.Message(
            timestamp=float(fr.t[i]),
            arbitration_id=int(fr.can_id[i]),
            is_extended_id=False,
            data=bytes(fr.data[i, : fr.dlc[i]]),
        )
        for i in range(len(fr))
    ]
    rx = can.Bus(interface="virtual", channel="gbe-seq", preserve_timestamps=True)
    tx = can.Bus(interface="virtual", channel="gbe-seq", preserve_timestamps=True)
    rng = np.random.default_rng(3)

    class Lossy:  # loses 30 % of what it is given, silently (like UDP); sequence frames too
        def send(self, msg, timeout=None):
            if rng.random() >= 0.3:
                tx.send(msg, timeout)

    counts = SendCounts()
    th = threading.Thread(
        target=play,
        args=(Lossy(), iter(msgs)),
        kwargs={"speed": 0.0, "counts": counts, "sequence_every": 100},
    )
    th.start()
    res = stream(
        StreamConfig(interface="virtual", channel="gbe-seq", idle_timeout_s=1.0),
        bus=rx,
        until=lambda: not th.is_alive(),
    )
    th.join()
    tx.shutdown()
    rx.shutdown()
    s = res.summary
    true_lost = counts.sent - res.frames_received
    assert true_lost > 0.25 * counts.sent
    assert s["time_source"] == "frame" and s["loss_method"] == "sequence"
    assert s["frames_lost"] == true_lost
    assert s["duration_s"] > 290  # the frames' own times (unpaced playback took well under a second)


def test_a_malformed_datagram_costs_only_itself():
    from can.interfaces.udp_multicast.utils import pack_message

    from gbe_filters.replay.stream import _Malformed, _Receiver

    good = pack_message(can.Message(timestamp=5.0, arbitration_id=0x10, data=b"\x01"))

    class FakeSocket:
        def __init__(self):
            self.items = [(good, None, 99.0), (b"\xc1garbage", None, 99.1), (good, None, 99.2)]

        def recv(self, timeout):
            return self.items.pop(0) if self.items else None

    class FakeBus:
        _multicast = FakeSocket()

    rx = _Receiver(FakeBus(), "udp_multicast", "frame")
    got = []
    for _ in range(4):
        try:
            m = rx.recv(0.01)
        except _Malformed:
            continue
        if m is not None:
            got.append(m.timestamp)
    assert got == [5.0, 5.0] and rx.malformed == 1  # the sender's timestamp, not the arrival time


@pytest.mark.skipif(sys.platform != "linux", reason="network namespaces are Linux only")
def test_udp_multicast_in_a_network_namespace(tmp_path):
    sys.path.insert(0, str(ROOT))
    from benchmarks.reliability import Netns, base_replay, netns_available, udp_run

    why = netns_available()
    if why:
        pytest.skip(why)
    log = write_log(tmp_path / "short.log", synthetic_telemetry(duration_s=60.0, seed=4))
    ref = json.loads(
        subprocess.run(base_replay(log), env=ENV, capture_output=True, text=True, check=True).stdout
    )
    with Netns() as ns:
        r = udp_run(ns, log, 20.0, bad_datagram=True, idle_s=3.0)
    st = r["stream"]
    assert st["datagrams_malformed"] == 1 and st["frames_received"] == r["play"]["frames_sent"]
    assert st["frames_lost"] == 0 and st["time_source"] == "frame"
    assert (
        abs(st["distance_m"] / ref["distance_m"] - 1) < 1e-3
        and abs(st["energy_out_j"] / ref["energy_out_j"] - 1) < 1e-3
    )


# -- every argument checked ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "fn, bad, good",
    [
        (argtypes.seed, ["-1", "4294967296", "1.5", "", "9" * 50], ["0", "4294967295"]),
        (argtypes.positive_int, ["0", "-3", "1e3", "1" * 30], ["1", "1000000000"]),
        (argtypes.playback_speed, ["1e-308", "-1", "nan", "inf", "1e5"], ["0", "0.001", "50"]),
        (argtypes.fraction, ["-0.1", "1.5", "nan"], ["0", "1"]),
        (argtypes.duration, ["0", "-1", "inf", "1e300"], ["0.5", "3600"]),
        (argtypes.segment_length, ["1e-300", "0.5", "1e6", "nan"], ["1", "500", "100000"]),
    ],
)
def test_argument_types_refuse_hostile_values(fn, bad, good):
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError):
            fn(text)
    for text in good:
        fn(text)


def test_worker_count_is_capped_by_the_machine():
    cap = 4 * (os.cpu_count() or 1)
    assert argtypes.workers(str(cap)) == cap
    with pytest.raises(argparse.ArgumentTypeError):
        argtypes.workers(str(cap + 1))


@pytest.mark.parametrize("cmd", [["compare"], ["fit", "--quiet"], ["validate"], ["sumo"]])
def test_negative_seed_is_a_one_line_error(capsys, cmd):
    one_line_error(capsys, [*cmd, "--seed", "-1"])


@pytest.mark.parametrize("edit", ["huge_int", "nan", "1e300", "string"])
def test_bad_model_values_are_refused_on_load(tmp_path, capsys, edit):
    d = json.loads((ROOT / "gbe_filters" / "data" / "default_model.json").read_text())
    name = next(iter(d["regimes"]["main"]["theta"]))
    text = json.dumps(d).replace(
        f'"{name}": {d["regimes"]["main"]["theta"][name]!r}',
        f'"{name}": ' + {"huge_int": "9" * 5000, "nan": "NaN", "1e300": "1e300", "string": '"x"'}[edit],
        1,
    )
    path = tmp_path / "m.json"
    path.write_text(text)
    for cmd in (["validate", "--n-test", "10"], ["compare", "--segments", "5"], ["route", "--json"]):
        assert "not a valid gbe-filters model file" in one_line_error(capsys, [*cmd, "--model", str(path)])


def test_an_unexpected_exception_is_one_line_and_exit_1(capsys, monkeypatch):
    from gbe_filters.replay import cmd_validate

    def boom(args):
        raise RuntimeError("x" * 100_000)

    monkeypatch.setattr(cmd_validate, "run", boom)
    monkeypatch.setattr("gbe_filters.replay.cli.importlib.import_module", _patched_import(cmd_validate, boom))
    err = one_line_error(capsys, ["validate"], code=1)
    assert "internal error: RuntimeError" in err and len(err) < 400


def _patched_import(module, fn):
    import importlib

    real = importlib.import_module

    def imp(name):
        mod = real(name)
        if mod is module:
            orig = mod.register

            def register(sub):
                orig(sub)
                sub.choices["validate"].set_defaults(func=fn)

            class Shim:
                pass

            shim = Shim()
            shim.register = register
            return shim
        return mod

    return imp


def test_play_with_an_unusable_interface_is_one_line(log, capsys):
    for iface in ("kvaser", "nonexistent"):
        assert "cannot open CAN bus" in one_line_error(
            capsys, ["play", str(log), "--interface", iface, "--channel", "0"]
        )
