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
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(out.read_text())["results"][0]
    assert res["rows"], "a benchmark must report at least one row"
    assert all("name" in r for r in res["rows"])
    assert (tmp_path / "r.md").read_text().startswith("| benchmark")
