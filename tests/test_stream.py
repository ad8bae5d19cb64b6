"""Live-bus paths: paced playback, producer/consumer self-test, bursts, Ctrl-C, failing buses, vcan0."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest
from can_fixtures import synthetic_telemetry, write_log

from gbe_filters.replay.checkpoint import load_checkpoint
from gbe_filters.replay.cli import main
from gbe_filters.replay.playback import SendCounts, iter_messages, play

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return write_log(
        tmp_path_factory.mktemp("s") / "drive.log.gz", synthetic_telemetry(duration_s=400.0, seed=4)
    )


def run(capsys, *argv) -> tuple[int, dict | None, str]:
    try:
        code = main([*map(str, argv)])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, (json.loads(out) if out.strip().startswith("{") else None), err


def test_self_test_counts_match_and_estimates_equal_replay(capsys, log):
    code, s, err = run(
        capsys, "stream", "--self-test", "--log", log, "--profile", "gbe-sim", "--json", "--quiet"
    )
    assert code == 0, err
    st = s["self_test"]
    assert st["frames_attempted"] == st["frames_received"] == s["frames"] > 0 and st["frames_lost"] == 0
    code, r, _ = run(capsys, "replay", log, "--profile", "gbe-sim", "--json", "--quiet")
    for k in ("frames_decoded", "distance_m", "energy_out_j", "segments", "theta", "mean_abs_rel_error"):
        assert s[k] == r[k], k


def _with_diagnostic_bursts(log, out):
    """``log`` with a request/response id (0x7BB) as a diagnostic tool makes it: ISO-TP bursts of 6 frames 1 ms
    apart, every 0.4-2.9 s -- no period, so its pauses are not lost frames."""
    import gzip

    import numpy as np

    lines = gzip.open(log, "rt").read().splitlines()
    t0, t1 = (float(x.split(")")[0][1:]) for x in (lines[0], lines[-1]))
    rng = np.random.default_rng(12)
    t, extra = t0 + 0.5, []
    while t < t1:
        extra += [(t + 0.001 * k, f"({t + 0.001 * k:.6f}) vcan0 7BB#2{k}FFFFFFFFFFFFFF") for k in range(6)]
        t += rng.uniform(0.4, 2.9)
    merged = sorted([(float(x.split(")")[0][1:]), x) for x in lines] + extra, key=lambda p: p[0])
    out.write_text("\n".join(x for _, x in merged) + "\n")
    return out


def test_the_loss_count_skips_ids_without_a_period():
    import numpy as np

    from gbe_filters.replay.stream import LossCounter

    rng = np.random.default_rng(5)
    periodic = np.arange(0.0, 60.0, 0.01)
    keep = rng.random(len(periodic)) > 0.02
    keep[:40] = True
    starts = np.cumsum(rng.uniform(0.4, 2.9, 40))
    bursts = (starts[:, None] + 0.001 * np.arange(6)).ravel()  # a diagnostic id's ISO-TP bursts
    t = np.concatenate([periodic[keep], bursts])
    key = np.concatenate([np.full(keep.sum(), 0x1DB), np.full(len(bursts), 0x7BB)])
    order = np.argsort(t, kind="stable")
    lc = LossCounter()
    for chunk in np.array_split(order, 9):
        lc.add(t[chunk], key[chunk])
    assert abs(lc.lost - int(np.count_nonzero(~keep[: np.flatnonzero(keep)[-1]]))) <= 1  # the bursts add none
    jittery = LossCounter()  # an event-driven id: no period at all
    ev = np.cumsum(rng.exponential(0.05, 400))
    jittery.add(ev, np.full(len(ev), 0x79B))
    assert jittery.lost == 0 and 0x79B in jittery.aperiodic


def test_the_loss_count_holds_for_heavy_loss_from_the_start_and_for_bursts():
    import numpy as np

    from gbe_filters.replay.stream import LossCounter

    rng = np.random.default_rng(9)
    ts = [np.arange(0.0, 60.0, p) + rng.uniform(0, p) for p in (0.01, 0.02, 0.05, 0.1)]
    t = np.concatenate(ts)
    key = np.concatenate([np.full(len(x), 0x100 + i) for i, x in enumerate(ts)])
    order = np.argsort(t, kind="stable")
    t, key = t[order], key[order]
    for keep in (
        rng.random(len(t)) > 0.3,  # 30 % lost, from the first frame on
        ~((t >= 30.0) & (t < 31.0)),  # one second of nothing: 100 periods of the 10 ms id
    ):
        lc = LossCounter()
        for chunk in np.array_split(np.flatnonzero(keep), 11):
            lc.add(t[chunk], key[chunk])
        true = int(np.count_nonzero(~keep))
        assert abs(lc.lost - true) <= 0.01 * true + 4, (
            lc.lost,
            true,
        )  # only the ids' very last frames unseen


def test_the_self_test_reports_its_own_exact_loss_counts(capsys, log, tmp_path):
    bursty = _with_diagnostic_bursts(log, tmp_path / "bursty.log")
    base = ("stream", "--self-test", "--log", bursty, "--profile", "gbe-sim", "--json", "--quiet")
    code, s, err = run(capsys, *base)
    assert code == 0 and "lost" not in err, err
    assert s["self_test"]["frames_lost"] == s["frames_lost"] == 0 and s["loss_fraction"] == 0.0
    assert s["loss_method"] == "self-test counts"
    code, s, err = run(capsys, *base, "--max-frames", "5000")  # frames not taken are not lost: not counted
    assert code == 0 and s["frames_received"] == 5000 and s["frames_lost"] is None, err
    assert s["self_test"]["frames_lost"] is None and s["loss_method"].startswith("not counted")


def test_burst_into_a_small_queue_counts_every_drop(capsys, log):
    code, s, err = run(
        capsys,
        "stream",
        "--self-test",
        "--log",
        log,
        "--profile",
        "gbe-sim",
        "--rx-queue",
        "64",
        "--json",
        "--quiet",
    )
    st = s["self_test"]
    assert code == 0, err
    assert st["frames_attempted"] == st["frames_received"] + st["frames_dropped_counted"]
    assert st["frames_lost"] == 0


def test_paced_playback_keeps_the_recorded_timing(log):
    msgs = list(iter_messages(log))[:600]  # about 12 s of log
    span = msgs[-1].timestamp - msgs[0].timestamp
    rx = can.Bus(interface="virtual", channel="gbe-play-test")
    tx = can.Bus(interface="virtual", channel="gbe-play-test")
    try:
        counts = play(tx, iter(msgs), speed=20.0)
        got = 0
        while rx.recv(timeout=0.01) is not None:
            got += 1
    finally:
        rx.shutdown()
        tx.shutdown()
    assert counts.sent == got == 600 and counts.dropped == 0
    assert span / 20.0 * 0.9 <= counts.elapsed_s <= span / 20.0 + 2.0  # a bound, not a benchmark


def test_gbe_play_command(capsys, log):
    rx = can.Bus(interface="virtual", channel="gbe-play-cmd")
    try:
        code, s, err = run(
            capsys,
            "play",
            log,
            "--interface",
            "virtual",
            "--channel",
            "gbe-play-cmd",
            "--speed",
            "0",
            "--json",
        )
        n = 0
        while rx.recv(timeout=0.01) is not None:
            n += 1
    finally:
        rx.shutdown()
    assert code == 0, err
    assert s["frames_sent"] == n > 0
    code, _, err = run(capsys, "play", log, "--interface", "no-such-interface", "--channel", "x")
    assert code == 2 and "cannot open CAN bus" in err and err.count("\n") == 1
    code, _, err = run(capsys, "play", log, "--interface", "virtual", "--channel", "x", "--speed", "-1")
    assert code == 2


class FlakyBus(can.BusABC):
    """A bus whose recv fails: always, or the first ``fail`` times (counted per channel)."""

    failures: dict[str, int] = {}

    def __init__(self, channel, fail: int = 10**9, **kw):
        super().__init__(channel=channel, **kw)
        self.channel_info = str(channel)
        self.fail = int(str(channel).split("-")[-1]) if str(channel).startswith("fail-") else fail

    def send(self, msg, timeout=None):
        pass

    def _recv_internal(self, timeout):
        n = FlakyBus.failures.get(self.channel_info, 0)
        if n < self.fail:
            FlakyBus.failures[self.channel_info] = n + 1
            raise can.CanOperationError("device disappeared")
        time.sleep(0.01)
        return None, False


@pytest.fixture
def flaky(monkeypatch):
    monkeypatch.setitem(can.interfaces.BACKENDS, "gbe-flaky", ("test_stream", "FlakyBus"))
    monkeypatch.setattr(can.util, "VALID_INTERFACES", can.util.VALID_INTERFACES | {"gbe-flaky"})
    FlakyBus.failures.clear()


def test_bus_that_stays_down_exits_nonzero_with_state_saved(capsys, flaky, tmp_path):
    ck = tmp_path / "s.ck"
    code, _, err = run(
        capsys,
        "stream",
        "--interface",
        "gbe-flaky",
        "--channel",
        "dead",
        "--profile",
        "gbe-sim",
        "--checkpoint",
        ck,
        "--retries",
        "2",
        "--quiet",
    )
    assert code == 2 and "failed 3 times" in err and "device disappeared" in err and "state saved" in err
    assert err.count("\n") == 1
    assert load_checkpoint(ck)["kind"] == "stream"


def test_bus_that_recovers_keeps_streaming(capsys, flaky):
    code, s, err = run(
        capsys,
        "stream",
        "--interface",
        "gbe-flaky",
        "--channel",
        "fail-2",
        "--profile",
        "gbe-sim",
        "--retries",
        "3",
        "--idle-timeout",
        "0.3",
        "--json",
        "--quiet",
    )
    assert code == 0, err
    assert FlakyBus.failures["fail-2"] == 2 and s["frames"] == 0


def test_missing_channel_is_a_usage_error(capsys):
    code, _, err = run(capsys, "stream", "--profile", "gbe-sim")
    assert code == 2 and "--channel" in err


def test_ctrl_c_stops_cleanly_with_state_saved(tmp_path):
    ck = tmp_path / "c.ck"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gbe_filters.replay",
            "stream",
            "--interface",
            "virtual",
            "--channel",
            "gbe-ctrl-c",
            "--profile",
            "gbe-sim",
            "--checkpoint",
            str(ck),
            "--json",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = proc.stderr.readline()
    assert "listening" in line
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err  # interrupted: 130, like every command
    assert "Traceback" not in err and "not properly shut down" not in err and json.loads(out)["frames"] == 0
    assert load_checkpoint(ck)["kind"] == "stream"


def test_threaded_producer_counts_are_consistent():
    """play() from a thread into a bounded virtual queue: attempted = sent + dropped = received + dropped."""
    rx = can.Bus(interface="virtual", channel="gbe-burst", rx_queue_size=10)
    tx = can.Bus(interface="virtual", channel="gbe-burst")
    counts = SendCounts()
    msgs = [can.Message(arbitration_id=0x100, data=bytes(8), timestamp=i * 1e-3) for i in range(2000)]
    th = threading.Thread(
        target=play, args=(tx, iter(msgs)), kwargs={"speed": 0.0, "send_timeout": 0.0, "counts": counts}
    )
    th.start()
    got = 0
    while th.is_alive() or True:
        m = rx.recv(timeout=0.05)
        if m is None and not th.is_alive():
            break
        got += m is not None
    th.join()
    rx.shutdown()
    tx.shutdown()
    assert counts.attempted == 2000 == counts.sent + counts.dropped
    assert got == counts.sent


@pytest.mark.skipif(
    not os.path.exists("/sys/class/net/vcan0"), reason="no vcan0 (ip link add dev vcan0 type vcan)"
)
def test_socketcan_vcan0_round_trip(capsys, log):
    result = {}

    def consume():
        result["run"] = run(
            capsys,
            "stream",
            "--interface",
            "socketcan",
            "--channel",
            "vcan0",
            "--profile",
            "gbe-sim",
            "--idle-timeout",
            "1.0",
            "--json",
            "--quiet",
        )

    th = threading.Thread(target=consume)
    th.start()
    time.sleep(0.5)
    bus = can.Bus(interface="socketcan", channel="vcan0")
    try:
        counts = play(bus, iter_messages(log), speed=0.0)
    finally:
        bus.shutdown()
    th.join(timeout=60)
    code, s, err = result["run"]
    assert code == 0, err
    assert s["frames"] == counts.sent


def test_self_test_with_an_unreadable_log_is_a_one_line_error(capsys, tmp_path):
    bad = tmp_path / "bad.blf"
    bad.write_bytes(b"garbage garbage garbage garbage\n")
    code, _, err = run(capsys, "stream", "--self-test", "--log", bad, "--profile", "gbe-sim", "--quiet")
    assert code == 2 and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and "bad.blf" in err


def test_stream_takes_a_can_profile_and_defaults_to_the_bundled_one(capsys):
    code, s, err = run(capsys, "stream", "--self-test", "--json", "--quiet")  # the bundled log, its profile
    assert code == 0 and s["segments"] > 5 and s["frames_lost"] == 0, err
    code, _, err = run(capsys, "stream", "--self-test", "--profile", "tum-i3", "--quiet")
    assert code == 2 and "time-series CSV logs" in err and len(err.strip().splitlines()) == 1


def test_paced_playback_goes_on_after_the_log_clock_steps_back(log):
    """A second recording appended to a log starts its clock again: played at its own spacing, not as a burst."""
    msgs = list(iter_messages(log))[:300]  # about 6 s of log
    span = msgs[-1].timestamp - msgs[0].timestamp
    again = [
        can.Message(timestamp=m.timestamp - 100.0, arbitration_id=m.arbitration_id, data=m.data) for m in msgs
    ]
    stamps = [m.timestamp for m in msgs] + [m.timestamp for m in again]
    rx = can.Bus(interface="virtual", channel="gbe-play-back", preserve_timestamps=True)
    tx = can.Bus(interface="virtual", channel="gbe-play-back", preserve_timestamps=True)
    got = []
    try:
        counts = play(tx, iter(msgs + again), speed=10.0)
        while (m := rx.recv(timeout=0.01)) is not None:
            got.append(m.timestamp)
    finally:
        rx.shutdown()
        tx.shutdown()
    assert counts.sent == 600 and got == stamps  # the log's own timestamps go out
    assert counts.elapsed_s >= 2 * span / 10.0 * 0.9  # both parts paced (one burst took span / 10)


def test_gbe_play_of_a_file_with_no_can_frame_is_a_one_line_error(capsys, tmp_path):
    for name, raw in {"notes.toml": b"a = 1\n[x]\n", "noise.log": bytes(range(256)) * 8}.items():
        (tmp_path / name).write_bytes(raw)
        code, _, err = run(capsys, "play", tmp_path / name, "--interface", "virtual", "--channel", "gbe-none")
        assert code == 2 and "nothing to play" in err and len(err.strip().splitlines()) == 1, err


def test_gbe_play_says_how_many_lines_it_skipped(capsys, log, tmp_path):
    import gzip

    lines = gzip.open(log, "rt").read().splitlines()
    bad = tmp_path / "bad.log"
    bad.write_text("\n".join(x if k % 100 else "garbage" for k, x in enumerate(lines[:2000])) + "\n")
    code, s, err = run(
        capsys, "play", bad, "--interface", "virtual", "--channel", "gbe-bad", "--speed", "0", "--json"
    )
    assert code == 0 and s["frames_sent"] == 1980 and s["bad_lines"]["total"] == 20
    assert "20 lines skipped" in err


def test_a_bus_that_does_not_open_leaves_no_lock_file(capsys, tmp_path):
    ck = tmp_path / "ck.json"
    code, _, err = run(
        capsys, "stream", "--interface", "no-such-interface", "--channel", "x", "--checkpoint", ck
    )
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []  # neither the checkpoint nor its .lock


def test_a_stream_resumed_with_other_options_names_them(capsys, tmp_path):
    ck = tmp_path / "ck.json"
    base = ("stream", "--self-test", "--quiet", "--checkpoint", ck)
    code, _, err = run(capsys, *base)
    assert code == 0, err
    code, _, err = run(capsys, *base, "--resume", "--estimator", "rls")
    assert (
        code == 2 and "other options (" in err and "estimator" in err and len(err.strip().splitlines()) == 1
    )
