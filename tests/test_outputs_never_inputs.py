"""No command may destroy an input (issue 26): an output on an input, or two outputs on one file, is a
one-line error (exit 2) before anything is written, and the input is kept byte for byte."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from cli_run import gbe

DATA = Path(__file__).resolve().parents[1] / "gbe_filters" / "data"
LOG = DATA / "sample_drive.log.gz"


@pytest.fixture
def car(tmp_path) -> Path:
    p = tmp_path / "car.toml"
    shutil.copy(DATA / "vehicles" / "leaf-ze1-62.toml", p)
    return p


@pytest.fixture
def model(tmp_path) -> Path:
    p = tmp_path / "m.json"
    shutil.copy(DATA / "default_model.json", p)
    return p


def refused(capsys, victim: Path, *argv) -> str:
    before = victim.read_bytes()
    code, _, err = gbe(capsys, *argv)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert victim.read_bytes() == before, "the input was changed"
    return err


@pytest.mark.parametrize("opt", ["--out", "--save-model", "--checkpoint"])
def test_replay_never_writes_onto_its_vehicle_file(capsys, car, opt):
    err = refused(capsys, car, "replay", LOG, "--profile", "gbe-sim", "--vehicle", car, opt, car)
    assert "car.toml" in err


def test_fit_never_writes_onto_its_vehicle_file(capsys, car):
    refused(capsys, car, "fit", "--vehicle", car, "--out", car, "--sets", "10", "--points", "10")


@pytest.mark.parametrize("opt", ["--out", "--can-log"])
def test_sumo_never_writes_onto_its_model(capsys, model, opt):
    refused(capsys, model, "sumo", "--model", model, opt, model, "--steps", "10")


def test_sumo_two_outputs_on_one_file(capsys, tmp_path):
    x = tmp_path / "x"
    x.write_text("keep")
    err = refused(capsys, x, "sumo", "--out", x, "--can-log", x, "--steps", "10")
    assert "--out" in err and "--can-log" in err


def test_route_never_writes_onto_its_model_or_net(capsys, model, tmp_path):
    net = tmp_path / "n.net.xml.gz"
    shutil.copy(DATA / "gbe_town.net.xml.gz", net)
    refused(capsys, model, "route", "--from", "a0b0", "--to", "f5e5", "--model", model, "--geojson", model)
    refused(capsys, net, "route", "--net", net, "--from", "a0b0", "--to", "f5e5", "--plot", net)
    x = tmp_path / "x.png"
    x.write_bytes(b"keep")
    err = refused(capsys, x, "route", "--from", "a0b0", "--to", "f5e5", "--geojson", x, "--plot", x)
    assert "--geojson" in err and "--plot" in err


def test_compare_never_writes_onto_its_model(capsys, tmp_path, model):
    png = tmp_path / "m.png"
    shutil.copy(model, png)
    refused(capsys, png, "compare", "--model", png, "--plot", png, "--segments", "5")


def test_fleet_never_writes_onto_its_model(capsys, tmp_path, model):
    out = tmp_path / "out"
    out.mkdir()
    prior = out / "fleet_prior.json"
    shutil.copy(model, prior)
    refused(
        capsys, prior, "fleet", LOG, "--profile", "gbe-sim", "--model", prior, "--out", out, "--sequential"
    )


def test_resume_refuses_an_edited_vehicle_file(capsys, car, tmp_path):
    ck = tmp_path / "ck.json"
    code, _, err = gbe(capsys, "replay", LOG, "--profile", "gbe-sim", "--vehicle", car, "--checkpoint", ck,
                       "--json", "--quiet")  # fmt: skip
    assert code == 0, err
    car.write_text(car.read_text().replace("Nissan", "Nissan (edited)", 1))
    code, _, err = gbe(capsys, "replay", LOG, "--profile", "gbe-sim", "--vehicle", car, "--checkpoint", ck,
                       "--resume", "--json", "--quiet")  # fmt: skip
    assert code == 2 and "vehicle file" in err and "changed" in err


@pytest.mark.parametrize(
    "args", [("--from-xy", "1e308,1e308"), ("--from-xy", "-1e300,5"), ("--from-xy", "50000,5000")]
)
def test_places_far_outside_the_network_are_refused(capsys, args):
    """Issue 26: 8,000 km away snapped with a NaN distance and was routed (exit 0)."""
    code, out, err = gbe(capsys, "route", *args, "--to", "f5e5", "--json")
    assert code == 2 and "lies outside" in err and out == "" and len(err.strip().splitlines()) == 1


def test_snap_never_gives_a_nan_distance():
    import math

    from gbe_filters.drivers.sumo_net import bundled_net_path
    from gbe_filters.errors import PlaceError
    from gbe_filters.router import Network, Place
    from gbe_filters.router.places import snap

    net = Network.from_sumo(bundled_net_path())
    for x, y in ((1e308, 1e308), (math.inf, 0.0), (-30000.0, 100.0)):
        with pytest.raises(PlaceError, match="outside"):
            snap(net, Place.xy(x, y) if math.isfinite(x) else Place.xy(1e308, 1e308))
    s = snap(net, Place.xy(100.0, 0.0))
    assert math.isfinite(s.distance_m) and s.distance_m < 200


def test_stream_refuses_a_csv_profile(capsys):
    """Issue 26: gbe stream --self-test --log L1 --profile leafspy exited 0 with 0 km."""
    code, _, err = gbe(capsys, "stream", "--self-test", "--log", LOG, "--profile", "leafspy", "--json")
    assert code == 2 and "CSV logs" in err and "CAN profile" in err and len(err.strip().splitlines()) == 1


def test_a_checkpoint_records_whether_it_draws_the_plot(capsys, tmp_path):
    """Issue 26: a resume with --plot of a checkpoint made without drew only the segments after the resume."""
    ck = tmp_path / "ck.json"
    code, _, err = gbe(capsys, "replay", LOG, "--profile", "gbe-sim", "--checkpoint", ck, "--json", "--quiet")
    assert code == 0, err
    argv = ("replay", LOG, "--profile", "gbe-sim", "--checkpoint", ck, "--resume", "--json", "--quiet")
    code, _, err = gbe(capsys, *argv, "--plot", tmp_path / "p.png")
    assert code == 2 and "other options (plot)" in err
    code, _, err = gbe(capsys, *argv)
    assert code == 0, err


def test_a_bad_gap_limit_is_blamed_on_the_gap_limit(capsys, tmp_path):
    """Issue 26: a profile's max_gap_s = 1e308 was reported as a bad max_speed_range."""
    text = (DATA / "leafspy.toml").read_text()
    prof = tmp_path / "p.toml"
    prof.write_text(text.replace("max_gap_s = 30.0", "max_gap_s = 1e308", 1))
    log = tmp_path / "l.csv"
    log.write_text("x\n")
    code, _, err = gbe(capsys, "replay", log, "--profile", prof)
    assert code == 2 and "max_gap_s" in err and "max_speed_range" not in err


def test_a_writer_killed_outright_leaves_a_temp_file_that_the_next_run_removes(tmp_path):
    """gbe sumo --can-log x.gz under SIGKILL: its temp file (named with its pid) is gone after the next run."""
    import signal
    import subprocess
    import sys
    import time

    log = tmp_path / "x.log.gz"
    cmd = [sys.executable, "-m", "gbe_filters.replay", "sumo", "--can-log", str(log), "--quiet"]
    p = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob("x.log.gz.*.tmp")) and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.05)
    stale = list(tmp_path.glob("x.log.gz.*.tmp"))
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert len(stale) == 1 and stale[0].name.split(".")[3] == str(p.pid)  # x.log.gz.<pid>.<random>.tmp
    assert stale[0].exists() and not log.exists()
    alive = tmp_path / f"x.log.gz.{os.getpid()}.abcdefgh.tmp"  # a living writer's (this process)
    others = [tmp_path / n for n in ("x.log.gz.20240101.tmp", "x.log.gz.99999999999999999999.abcdefgh.tmp",
                                     "x.log.gz.2024.55555.abcdefgh.tmp", "x.log.gz.\u00b2.abcdefgh.tmp")]  # fmt: skip
    for f in (alive, *others):  # a user's file, an odd pid, the temp of a target x.log.gz.2024
        f.write_text("keep")
    old = time.time() - 7200
    for f in (stale[0], alive, *others):
        os.utime(f, (old, old))
    young = tmp_path / "x.log.gz.4194000.abcdefgh.tmp"  # a dead pid, but written a moment ago (another host?)
    young.write_text("")
    done = subprocess.run([*cmd, "--steps", "200"], cwd=tmp_path, capture_output=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert log.exists() and not stale[0].exists()
    assert alive.exists() and young.exists() and all(f.exists() for f in others)
