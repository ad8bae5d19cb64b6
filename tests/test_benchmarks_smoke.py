"""Every benchmark runs at a tiny size (speed goals themselves are shown by `python -m benchmarks`)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHES = sorted(p.stem for p in (ROOT / "benchmarks").glob("bench_*.py"))


@pytest.mark.parametrize("name", BENCHES)
def test_benchmark_quick(name, tmp_path):
    out = tmp_path / "r.json"
    p = subprocess.run(
        [sys.executable, "-m", "benchmarks", "--quick", "--only", name, "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(out.read_text())["results"][0]
    assert res["rows"], "a benchmark must report at least one row"
    assert all("name" in r for r in res["rows"])
    assert (tmp_path / "r.md").read_text().startswith("| benchmark")


def test_update_replaces_only_the_benchmarks_run(tmp_path):
    out = tmp_path / "r.json"
    old = {
        "machine": {},
        "quick": False,
        "results": [
            {"benchmark": "kriging", "rows": [{"name": "stale"}]},
            {"benchmark": "router_trips", "rows": [{"name": "kept as it was"}]},
        ],
    }
    out.write_text(json.dumps(old))
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "benchmarks",
            "--quick",
            "--only",
            "bench_kriging",  # a quick one: what is tested is the merge, not the benchmark
            "--update",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(out.read_text())["results"]
    assert [r["benchmark"] for r in res] == ["kriging", "router_trips"]
    assert res[1]["rows"] == [{"name": "kept as it was"}]
    assert res[0]["rows"] != [{"name": "stale"}] and "ran_at" in res[0]
    assert "kept as it was" in (tmp_path / "r.md").read_text()
