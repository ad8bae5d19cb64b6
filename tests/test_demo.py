"""`gbe demo` end to end on bundled data: outputs, live-bus counts, error after updating < before."""

import json
import subprocess
import sys

from PIL import Image

from gbe_filters.filters.registry import estimator_kinds


def test_demo_end_to_end(tmp_path):
    out = tmp_path / "demo"
    p = subprocess.run(
        [sys.executable, "-m", "gbe_filters.replay", "demo", "--out-dir", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads(p.stdout)
    assert s["segments"] >= 40
    assert s["frames_sent"] > 10000 and s["frames_lost"] == 0 and s["bad_frames"] == 0
    assert s["segments_compared"] >= 10
    names = [k for k in estimator_kinds() if k != "none"]
    assert set(s["estimators"]) == set(names)
    err = {n: s["estimators"][n]["mean_abs_rel_error_after_warmup"] for n in names}
    for name in names:
        assert err[name] < s["error_before_updating"]
    assert err["imm"] < err["rls"]  # the tracking estimator is visibly different from the paper's
    assert s["replans"] >= 2
    assert s["route_last_plan"]["energy_j"] > 0
    for name in (
        "drive.log",
        "estimates.csv",
        "summary.json",
        "prediction_error.png",
        "sub_parameters.png",
        "routes.png",
    ):
        assert (out / name).stat().st_size > 0, name
    with Image.open(out / "routes.png") as im:
        assert im.size[0] > 300
    lines = (out / "estimates.csv").read_text().splitlines()
    assert lines[0].startswith("estimator,segment")
    assert len(lines) == 1 + len(names) * s["segments"]
    log = (out / "drive.log").read_text().splitlines()
    assert len(log) == s["frames_sent"] and log[0].startswith("(")


def test_demo_bad_options(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "gbe_filters.replay", "demo", "--duration", "-5"],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    for bad in ("inf", "nan"):
        p = subprocess.run(
            [
                sys.executable,
                "-m",
                "gbe_filters.replay",
                "demo",
                "--duration",
                bad,
                "--out-dir",
                str(tmp_path / "o"),
            ],
            capture_output=True,
            text=True,
        )
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
