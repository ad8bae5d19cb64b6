"""benchmarks/bench_drives.py on synthetic stand-ins for the real drives (the real data are not needed)."""

from __future__ import annotations

import importlib
from pathlib import Path

from csv_fixtures import I3_SUMMER, I3_WINTER, drive, i3_bytes, leaf_text, write

ROOT = Path(__file__).resolve().parents[1]


def _bench(monkeypatch, realdata: Path):
    monkeypatch.setenv("GBE_REALDATA", str(realdata))
    monkeypatch.syspath_prepend(str(ROOT))
    return importlib.import_module("benchmarks.bench_drives")


def test_without_real_data_the_benchmark_says_so(monkeypatch, tmp_path):
    res = _bench(monkeypatch, tmp_path / "absent").run(quick=True)
    assert res["rows"] == [{"name": f"skipped: no real data at {tmp_path / 'absent' / 'drives'}"}]


def test_reference_integration_agrees_with_the_driver_on_synthetic_sets(monkeypatch, tmp_path):
    i3 = tmp_path / "drives" / "bmw-i3-tum"
    leaf = tmp_path / "drives" / "leaf-leafspy-cr"
    i3.mkdir(parents=True)
    leaf.mkdir(parents=True)
    write(i3 / "TripA01.csv.gz", i3_bytes(drive(3000, dt=0.1, seed=1), I3_SUMMER), gz=True)
    write(
        i3 / "TripB01.csv.gz", i3_bytes(drive(3000, dt=0.1, seed=2), I3_WINTER, "Velocity [km/h]]]"), gz=True
    )
    d = drive(400, seed=3)
    d.t[200:] += 300.0  # a logging pause
    text = leaf_text(d, 159).split("\r\n")
    text[50] = text[50].replace(",", ",,", 3)  # three fields inserted: the row's columns shift
    write(leaf / "Log_1.csv.gz", "\r\n".join(text), gz=True)
    write(leaf / "Log_2.csv.gz", leaf_text(drive(300, seed=4), 155, header=False), gz=True)
    res = _bench(monkeypatch, tmp_path).run(quick=True)
    for name in ("bmw-i3-tum", "leaf-leafspy-cr"):
        s = res["sets"][name]
        assert len(s["files"]) == 2
        assert max(max(f["rel_distance"], f["rel_energy"]) for f in s["files"]) < 1e-9
        assert all(f["distance_m"] > 1000 for f in s["files"])
    facts = res["sets"]["leaf-leafspy-cr"]["facts"]
    # 158 fields fit the 155-field header plus trailing fields, so the row is read by position: its shifted
    # columns hold text where numbers belong, and it is skipped as such (the reference skips it too)
    assert facts["skipped_by_kind"] == {"bad_number": 1} and facts["reference_rows_skipped"] == 1
    assert facts["time_jumps"] == 1 and 0.1 < facts["hvac_share"] < 1 and facts["aux_share"] > 0
    assert res["sets"]["bmw-i3-tum"]["facts"]["files_missing_columns"] == 1  # the summer trip has no heater
    modes = {(g["mode"], g["window_m"]) for g in res["sets"]["leaf-leafspy-cr"]["grade"]}
    assert ("centred", 300.0) in modes and ("trailing", 300.0) in modes
