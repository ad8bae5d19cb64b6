"""``gbe replay`` end to end: summary totals, CSV, bad input, checkpoints (incl. SIGKILL + resume)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from can_fixtures import synthetic_telemetry, write_log, write_text

from gbe_filters.filters.online import OnlineModel
from gbe_filters.replay.checkpoint import load_checkpoint
from gbe_filters.replay.cli import main

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_LOG = ROOT / "gbe_filters" / "data" / "sample_drive.log.gz"
ISSUE_KEYS = (
    "frames",
    "frames_decoded",
    "bad_lines",
    "distance_m",
    "energy_out_j",
    "regen_j",
    "segments",
    "segments_rejected",
    "theta",
    "mean_abs_rel_error",
    "mean_abs_rel_error_after_warmup",
)


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """A 25-minute synthetic drive (about 40 segments) and its log."""
    tel = synthetic_telemetry(duration_s=1500.0, seed=2)
    path = write_log(tmp_path_factory.mktemp("logs") / "drive.log.gz", tel)
    return tel, path


def run_json(capsys, *argv) -> dict:
    code = main(["replay", *map(str, argv), "--json", "--quiet"])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


def fail(capsys, *argv) -> str:
    try:
        code = main(["replay", *map(str, argv)])
    except SystemExit as exc:  # argparse errors
        code = exc.code
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


def test_summary_has_the_issue_keys_and_right_totals(capsys, drive, tmp_path):
    tel, log = drive
    s = run_json(capsys, log, "--profile", "gbe-sim", "--out", tmp_path / "est.csv")
    for k in ISSUE_KEYS:
        assert k in s
    dt = np.diff(tel.t)
    dist = np.sum(0.5 * (tel.speed_ms[1:] + tel.speed_ms[:-1]) * dt)
    energy = np.sum(0.5 * (tel.power_w[1:] + tel.power_w[:-1]) * dt)
    assert s["distance_m"] == pytest.approx(dist, rel=2e-3)
    assert s["energy_out_j"] == pytest.approx(energy, rel=5e-3)
    assert s["frames"] == s["frames_decoded"] > 0 and s["bad_lines"]["total"] == 0
    assert s["segments"] == int(s["distance_m"] // 500)
    assert s["segments_updated"] >= 30
    assert s["mean_abs_rel_error"] < 0.05  # the plant is the paper's baseline
    assert set(s["theta"]) >= {"b_m1_1", "b0_1", "b2_3"}
    rows = (tmp_path / "est.csv").read_text().splitlines()
    assert len(rows) == 1 + s["segments"]
    assert rows[0].startswith("segment,log,t_start,duration_s,distance_m")
    assert not (tmp_path / "est.csv.partial").exists()


@pytest.mark.parametrize("est", ["kf", "kf-rw"])
def test_other_estimators_run(capsys, drive, est):
    s = run_json(capsys, drive[1], "--profile", "gbe-sim", "--estimator", est, "--segment-m", "1000")
    assert s["estimator"] == est and s["segments_updated"] > 5 and s["segment_m"] == 1000.0


def test_bad_lines_are_counted_and_replay_continues(capsys, drive, tmp_path):
    import gzip

    lines = gzip.decompress(drive[1].read_bytes()).decode().splitlines(keepends=True)
    lines[10] = "not a candump line\n"
    lines[20] = lines[20].replace("#", "#G")[:-2] + "\n"
    t29 = float(lines[29][1:].split(")")[0])
    lines.insert(30, f"({t29 - 1.0:.6f}) vcan0 110#0000000000000000\n")  # 1 s backwards: dropped
    lines.insert(40, "(1.0) vcan0 110#0000000000000000\n")  # clock jump far back: kept, counted as a jump
    p = write_text(tmp_path / "bad.log", "".join(lines) + "\xff\xfe garbage")
    s = run_json(capsys, p, "--profile", "gbe-sim")
    kinds = s["bad_lines"]["kinds"]
    assert kinds["malformed"]["first_lines"] == [11]
    assert kinds["bad_hex"]["count"] == 1 and kinds["time_backwards"]["count"] == 1
    assert kinds["truncated"]["count"] == 1
    assert s["bad_lines"]["time_jumps"]["count"] == 2 and s["time_gaps"]["count"] >= 2  # there and back
    assert s["segments_updated"] >= 30 and np.isfinite(s["energy_out_j"])


def test_user_errors_are_one_line_exit_2(capsys, drive, tmp_path):
    log = drive[1]
    assert "no such file" in fail(capsys, tmp_path / "missing.log", "--profile", "gbe-sim")
    assert "no such profile" in fail(capsys, log, "--profile", "no-such-profile")
    assert "ships no DBC" in fail(capsys, log, "--profile", "leaf-ze1")
    assert "none of the DBCs" in fail(
        capsys, log, "--profile", "leaf-ze1", "--dbc", ROOT / "gbe_filters/data/gbe_sim.dbc"
    )
    junk = write_text(tmp_path / "junk.dbc", b"\x00\x01 definitely not a DBC")
    assert "cannot read DBC" in fail(capsys, log, "--profile", "gbe-sim", "--dbc", junk)
    assert "no such DBC" in fail(capsys, log, "--profile", "gbe-sim", "--dbc", tmp_path / "none.dbc")
    assert "--resume needs --checkpoint" in fail(capsys, log, "--profile", "gbe-sim", "--resume")
    assert "run it again without --resume" in fail(  # e.g. a Ctrl-C before the first chunk wrote none
        capsys, log, "--profile", "gbe-sim", "--resume", "--checkpoint", tmp_path / "ck"
    )
    bad_model = write_text(tmp_path / "m.json", "{}")
    assert "model" in fail(capsys, log, "--profile", "gbe-sim", "--model", bad_model)
    assert "--segment-m" in fail(capsys, log, "--profile", "gbe-sim", "--segment-m", "-5")
    assert "--estimator" in fail(capsys, log, "--profile", "gbe-sim", "--estimator", "magic")
    # an option that would change nothing is refused, not ignored
    assert "applies to --regressor mean-speed" in fail(
        capsys, log, "--profile", "gbe-sim", "--no-ke-correction"
    )


def _final_state(ck: Path) -> OnlineModel:
    return OnlineModel.from_state_dict(load_checkpoint(ck)["state"]["tracker"]["online"])


def test_resume_after_interrupt_equals_uninterrupted(capsys, drive, tmp_path):
    log = drive[1]
    full = run_json(
        capsys,
        log,
        "--profile",
        "gbe-sim",
        "--checkpoint",
        tmp_path / "full.ck",
        "--out",
        tmp_path / "full.csv",
    )
    # simulate an interrupted run: stop the reader after a few chunks by truncating the log copy? No:
    # run the same log with a checkpoint, then resume from a checkpoint saved mid-way by copying it.
    args = [
        "--profile",
        "gbe-sim",
        "--checkpoint",
        tmp_path / "part.ck",
        "--checkpoint-every",
        "3",
        "--chunk-bytes",
        "20000",
        "--out",
        tmp_path / "part.csv",
    ]
    run_json(capsys, log, *args)
    prev = load_checkpoint(tmp_path / "part.ck.prev")  # the checkpoint before the final one
    assert not prev["finished"] and prev["position"]["reader"]["lines"] > 0
    (tmp_path / "part.ck").write_text((tmp_path / "part.ck.prev").read_text())
    # the CSV as it was then: the partial file plus rows written after the checkpoint
    (tmp_path / "part.csv.partial").write_text(
        (tmp_path / "part.csv").read_text() + "junk after checkpoint\n"
    )
    resumed = run_json(capsys, log, *args, "--resume")
    for k in ("frames", "distance_m", "energy_out_j", "segments", "mean_abs_rel_error"):
        assert resumed[k] == full[k], k
    assert resumed["theta"] == full["theta"]
    assert (tmp_path / "part.csv").read_text() == (tmp_path / "full.csv").read_text()


def test_sigkill_midway_then_resume_gives_the_same_theta_and_p(capsys, drive, tmp_path):
    log = drive[1]
    ref_ck = tmp_path / "ref.ck"
    run_json(capsys, log, "--profile", "gbe-sim", "--checkpoint", ref_ck)
    ck = tmp_path / "kill.ck"
    cmd = [
        sys.executable,
        "-m",
        "gbe_filters.replay",
        "replay",
        str(log),
        "--profile",
        "gbe-sim",
        "--checkpoint",
        str(ck),
        "--checkpoint-every",
        "1",
        "--chunk-bytes",
        "2048",
        "--quiet",
        "--json",
    ]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not ck.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.002)
    time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "replay finished before it could be killed"
    mid = load_checkpoint(ck)
    assert not mid["finished"] and mid["state"]["segmenter"]["counts"]["segments"] >= 1
    resumed = subprocess.run(cmd + ["--resume"], env=env, capture_output=True, text=True, timeout=120)
    assert resumed.returncode == 0, resumed.stderr
    a, b = _final_state(ref_ck), _final_state(ck)
    for r in ("main", "tail"):
        np.testing.assert_allclose(b.estimators[r].theta, a.estimators[r].theta, rtol=1e-12, atol=0)
        np.testing.assert_allclose(b.estimators[r].P, a.estimators[r].P, rtol=1e-12, atol=1e-300)
    assert (
        json.loads(resumed.stdout)["segments"]
        == load_checkpoint(ref_ck)["state"]["segmenter"]["counts"]["segments"]
    )


def test_corrupt_checkpoint_is_a_clear_error_and_prev_is_kept(capsys, drive, tmp_path):
    log = drive[1]
    ck = tmp_path / "c.ck"
    run_json(capsys, log, "--profile", "gbe-sim", "--checkpoint", ck, "--checkpoint-every", "5")
    good_prev = (tmp_path / "c.ck.prev").read_bytes()
    text = ck.read_text()
    for broken in (text[: len(text) // 2], text.replace('"segments":', '"segments": 1, "x":', 1), "\xff\x00"):
        ck.write_text(broken, errors="surrogateescape") if isinstance(broken, str) else ck.write_bytes(broken)
        err = fail(capsys, log, "--profile", "gbe-sim", "--checkpoint", ck, "--resume")
        assert "corrupt or truncated" in err and "c.ck.prev" in err
        assert (tmp_path / "c.ck.prev").read_bytes() == good_prev
    # a fresh run over the corrupt file does not rotate it into .prev
    run_json(capsys, log, "--profile", "gbe-sim", "--checkpoint", ck, "--checkpoint-every", "1000")
    assert load_checkpoint(tmp_path / "c.ck.prev")["finished"] is False or load_checkpoint(
        tmp_path / "c.ck.prev"
    )


def test_checkpoint_of_another_log_or_other_options_is_refused(capsys, drive, tmp_path):
    log = drive[1]
    ck = tmp_path / "o.ck"
    run_json(capsys, log, "--profile", "gbe-sim", "--checkpoint", ck)
    other = write_log(tmp_path / "other.log", duration_s=100.0, seed=9)
    assert "another log" in fail(capsys, other, "--profile", "gbe-sim", "--checkpoint", ck, "--resume")
    assert "other options" in fail(
        capsys, log, "--profile", "gbe-sim", "--estimator", "kf", "--checkpoint", ck, "--resume"
    )
    # a CSV the first run did not write cannot start half-way through on resume
    msg = fail(
        capsys, log, "--profile", "gbe-sim", "--out", tmp_path / "late.csv", "--checkpoint", ck, "--resume"
    )
    assert "other options" in msg and "csv_out" in msg


@pytest.mark.skipif(not SAMPLE_LOG.exists(), reason="bundled sample log not built yet (gbe sumo --can-log)")
def test_bundled_sample_log_replays_with_its_known_totals(capsys):
    """Totals of gbe_filters/data/sample_drive.log.gz (scripts/make_sample_log.sh), and an independent check."""
    import gzip

    import can
    import cantools

    s = run_json(capsys, SAMPLE_LOG, "--profile", "gbe-sim")
    assert s["bad_lines"]["total"] == 0 and s["frames"] == s["frames_decoded"] == 13200
    assert s["samples"] == 6000 and s["segments"] == 22
    assert s["distance_m"] == pytest.approx(11368.478193, rel=1e-6)
    assert s["energy_out_j"] == pytest.approx(4083980.98786, rel=1e-6)
    assert s["regen_j"] == pytest.approx(2665826.34312, rel=1e-6)
    # independent: python-can + cantools, each signal integrated on its own frame times
    db = cantools.database.load_file(str(ROOT / "gbe_filters" / "data" / "gbe_sim.dbc"))
    sp, pw = [], []
    with gzip.open(SAMPLE_LOG, "rt") as fh:
        for m in can.CanutilsLogReader(fh):
            d = db.decode_message(m.arbitration_id, m.data)
            if "VehicleSpeed" in d:
                sp.append((m.timestamp, d["VehicleSpeed"] / 3.6))
            elif "PackCurrent" in d:
                pw.append((m.timestamp, d["PackVoltage"] * d["PackCurrent"]))
    sp_a, pw_a = np.array(sp), np.array(pw)
    assert s["distance_m"] == pytest.approx(np.trapezoid(sp_a[:, 1], sp_a[:, 0]), rel=1e-3)
    assert s["energy_out_j"] == pytest.approx(np.trapezoid(pw_a[:, 1], pw_a[:, 0]), rel=1e-3)


def test_python_can_formats_replay_like_candump(capsys, drive, tmp_path):
    import gzip

    import can

    msgs = list(can.CanutilsLogReader(gzip.open(drive[1], "rt")))
    asc = tmp_path / "drive.asc"
    with can.ASCWriter(str(asc)) as w:
        for m in msgs:
            w.on_message_received(m)
    a = run_json(capsys, asc, "--profile", "gbe-sim", "--checkpoint", tmp_path / "a.ck")
    b = run_json(capsys, drive[1], "--profile", "gbe-sim")
    assert a["frames"] == b["frames"] and a["segments"] == b["segments"]
    assert a["distance_m"] == pytest.approx(b["distance_m"], rel=1e-6)  # ASC keeps fewer timestamp digits
    r = run_json(capsys, asc, "--profile", "gbe-sim", "--checkpoint", tmp_path / "a.ck", "--resume")
    assert r["segments"] == a["segments"]  # a finished checkpoint resumes to the same summary


@pytest.mark.parametrize("regressor", ["trace", "mean-speed"])
def test_dropped_segments_are_counted_as_dropped(capsys, drive, tmp_path, regressor):
    out = tmp_path / "rows.csv"
    argv = (drive[1], "--profile", "gbe-sim", "--unsteady", "drop", "--regressor", regressor, "--out", out)
    s = run_json(capsys, *argv)
    dropped = sum(s["segments_dropped"].values())
    assert dropped > 0 and not any(s["segments_flagged"].values())
    assert s["segments"] == s["segments_updated"] + s["segments_rejected"] + dropped
    assert len(out.read_text().splitlines()) - 1 == s["segments"] - dropped  # no row for a dropped one
    code = main(["replay", *map(str, argv[:-2]), "--quiet"])
    assert code == 0 and f"{dropped} unsteady dropped" in capsys.readouterr().out


def test_the_frozen_prior_is_not_said_to_reject_every_segment(capsys, drive):
    code = main(["replay", str(drive[1]), "--profile", "gbe-sim", "--estimator", "none"])
    out = capsys.readouterr().out
    assert (
        code == 0
        and "predicted by the frozen prior" in out
        and "rejected" not in out.split("segments ")[1][:80]
    )
