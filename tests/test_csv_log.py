"""The CSV driver: LeafSpy and TUM i3 layouts, bad rows counted by kind, units, chunking, resume, memory."""

from __future__ import annotations

import gzip
import json
import math
import tracemalloc

import numpy as np
import pytest
from csv_fixtures import (
    EPOCH0,
    I3_SUMMER,
    I3_WINTER,
    I3_WITH_HEATER,
    LEAF_VERSIONS,
    drive,
    i3_bytes,
    i3_specific_force,
    leaf_header,
    leaf_row,
    leaf_text,
    write,
)

from gbe_filters.drivers.csv_log import MAX_TRAILING_FIELDS, TEMPERATURE_HOLD_S, CsvLog, read_csv_log
from gbe_filters.drivers.csv_profile import CSV_DEFAULTS, load_csv_profile, parse_csv_profile
from gbe_filters.drivers.segmenter import Segmenter
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import CheckpointError, LogError

FIELDS = ("t", "speed_ms", "power_w", "temperature_c", "grade_deg", "mass_kg", "wind_ms", "hvac_w", "aux_w")


def kinds(reader: CsvLog) -> dict[str, tuple[int, list[int]]]:
    return {k: (v["count"], v["first_lines"]) for k, v in reader.stats.to_dict()["kinds"].items()}


def same(a: Telemetry, b: Telemetry) -> bool:
    return len(a) == len(b) and all(
        np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in FIELDS
    )


# -- LeafSpy --------------------------------------------------------------------
@pytest.mark.parametrize("version", LEAF_VERSIONS)
def test_leafspy_each_header_version_gives_the_values_in_si_units(tmp_path, version):
    d = drive(120, seed=1)
    tel, r = read_csv_log(write(tmp_path / "a.csv", leaf_text(d, version)), "leafspy")
    assert r.layout.header and r.stats.total == 0 and len(tel) == len(d)
    assert np.allclose(tel.t, EPOCH0 + d.t)
    assert np.allclose(tel.speed_ms, d.speed_kmh / 3.6)
    assert np.allclose(tel.power_w, d.volts * d.amps)  # Pack Amps positive = discharge
    assert np.allclose(tel.temperature_c, d.ambient_c, atol=1e-4)  # degF -> degC
    assert np.allclose(
        tel.hvac_w, d.ac_w + d.heater_w
    )  # Est Pwr A/C(50w) + Est Pwr Htr(250w), not A/C Pwr too
    assert np.allclose(tel.aux_w, d.aux_w)
    # no mass column and a profile sets none (it is not a car): the library's placeholder, which a replay
    # replaces with --mass or the model's vehicle
    assert np.all(tel.mass_kg == CSV_DEFAULTS["mass_kg"]) and np.all(tel.wind_ms == 0.0)
    assert np.all(np.abs(tel.grade_deg) < 10) and np.ptp(tel.grade_deg) > 0.5  # grade from Elv: hilly


def test_leafspy_versions_agree_and_headerless_file_reads_by_index(tmp_path):
    d = drive(150, seed=2)
    tels = [read_csv_log(write(tmp_path / f"{v}.csv", leaf_text(d, v)), "leafspy")[0] for v in LEAF_VERSIONS]
    bare, r = read_csv_log(write(tmp_path / "bare.csv", leaf_text(d, 155, header=False)), "leafspy")
    assert not r.layout.header and r.stats.total == 0
    for tel in tels[1:] + [bare]:
        assert same(tel, tels[0])
    bare159, r159 = read_csv_log(write(tmp_path / "bare159.csv", leaf_text(d, 159, header=False)), "leafspy")
    assert r159.stats.total == 0 and same(
        bare159, tels[0]
    )  # header-less 159-field rows with their 160th value


def test_leafspy_misaligned_implausible_and_bad_rows_are_counted_by_line(tmp_path):
    d = drive(40, seed=3)
    rows = [leaf_row(d, k, 155) for k in range(len(d))]
    rows[5] = rows[5][:130] + ["-4010", "4008", "-4013"] * 30 + rows[5][130:]  # misaligned: 245 fields
    rows[8][130] = "203"  # ambient 203 F: no reading -- the row keeps the last reading (issue 24)
    rows[10][9] = "na"  # Pack Amps not a number
    rows[12][136] = "x"  # aux not a number: the row stays, aux unknown
    rows[19] = rows[20] = leaf_row(d, 17, 155)  # an earlier time, twice: backwards
    text = ",".join(leaf_header(155)) + "\n" + "".join(",".join(r) + "\n" for r in rows)
    tel, r = read_csv_log(write(tmp_path / "bad.csv", text), "leafspy")
    assert kinds(r) == {
        "misaligned": (1, [7]),
        "bad_number": (1, [12]),
        "time_backwards": (2, [21, 22]),
    }
    assert (
        r.field_counts["aux_power"]["bad_number"] == 1 and r.field_counts["temperature"]["out_of_range"] == 1
    )
    assert r.field_counts["temperature"]["held"] == 1
    k = int(np.argmin(np.abs(tel.t - (EPOCH0 + d.t[8]))))
    assert tel.temperature_c[k] == tel.temperature_c[k - 1]  # row 8 holds row 7's reading
    assert r.field_counts["current"]["bad_number"] == 1 and r.field_counts["speed"]["values"] == 39
    assert len(tel) == len(d) - 4
    assert np.isnan(tel.aux_w).sum() == 1 and np.isfinite(tel.hvac_w).all()
    assert np.all(np.diff(tel.t) > 0) and np.all(tel.temperature_c < 40)


def test_leafspy_gaps_are_time_jumps_and_the_profile_gap_limit_reaches_the_segmenter(tmp_path):
    d = drive(300, seed=4)
    d.t[150:] += 120.0  # a logging pause of two minutes
    tel, r = read_csv_log(write(tmp_path / "gap.csv", leaf_text(d)), "leafspy")
    assert r.stats.jumps == 1 and r.stats.first_jumps == [152]  # header is line 1, row k is line k + 2
    prof = load_csv_profile("leafspy")
    seg = Segmenter(prof.segmenter_config())
    seg.push(tel)
    assert prof.segmenter_config().max_gap_s == 30.0 and seg.counts.gaps == 1
    strict = Segmenter()  # the default 5 s limit cuts at most ordinary LeafSpy row intervals
    strict.push(tel)
    assert strict.counts.gaps > 100 and strict.totals["distance_m"] < 0.7 * seg.totals["distance_m"]


def test_negative_speed_is_dropped_and_elevation_without_fix_is_unknown(tmp_path):
    d = drive(80, seed=5)
    d.speed_kmh[10:13] = -3.6  # LeafSpy's no reading (also while driving)
    d.elevation_m[30:40] = 0.0  # no GPS fix
    tel, r = read_csv_log(write(tmp_path / "a.csv", leaf_text(d)), "leafspy")
    assert len(tel) == 77 and kinds(r) == {"speed_negative": (3, [12, 13, 14])}
    assert np.all(tel.speed_ms >= 0.0)
    assert r.field_counts["elevation"]["out_of_range"] == 10 and np.isfinite(tel.grade_deg).all()


# -- BMW i3 (TUM) ------------------------------------------------------------------
@pytest.mark.parametrize(
    "columns", [I3_SUMMER, I3_WITH_HEATER, I3_WINTER], ids=["no-heater", "heater", "winter"]
)
def test_i3_columns_by_name_sign_and_heater_product(tmp_path, columns):
    d = drive(300, dt=0.1, seed=6)
    tel, r = read_csv_log(write(tmp_path / "trip.csv", i3_bytes(d, columns)), "tum-i3")
    assert r.stats.total == 0 and len(tel) == len(d)
    assert np.allclose(tel.power_w, d.volts * d.amps)  # Battery Current negative = discharge
    assert np.allclose(tel.temperature_c, d.ambient_c) and np.allclose(tel.speed_ms, d.speed_kmh / 3.6)
    heater = d.heater_w if "Heater Voltage [V]" in columns else 0.0
    assert np.allclose(tel.hvac_w, d.ac_w + heater, atol=0.01)  # never the 5.32 kW "Heating Power CAN"
    assert np.isnan(tel.aux_w).all()  # the i3 logs no auxiliaries
    assert r.missing == ([] if "Heater Voltage [V]" in columns else ["hvac_power[1]"])
    assert r.grade_source == "acceleration"  # the accelerometer's grade, not the logged elevation's
    v = d.speed_kmh / 3.6
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(d.t))])
    true = np.degrees(np.arctan(0.04 * np.cos(s / 1500.0)))
    # the drive's instant stop reads beyond the profile's valid +-20 m/s^2: no grade for the 2 s behind it,
    # nor for the first half second (too little window); every other sample has the climb's grade
    bad = np.abs(i3_specific_force(d)) > 20.0
    first = np.maximum(
        np.searchsorted(d.t, d.t - 2.0, side="right") - 1, 0
    )  # the sample at or before t - 2 s
    blind = (d.t - d.t[0] < 0.5) | np.array([bad[j : i + 1].any() for i, j in enumerate(first)])
    assert bad.any() and np.all(tel.grade_deg[blind] == 0.0)
    assert r.accel_grade.counts["rows_default_grade"] == np.count_nonzero(blind)
    err = tel.grade_deg[~blind] - true[~blind]
    assert abs(err.mean()) < 0.05 and np.abs(err).max() < 0.5  # trailing 2 s window of a noisy speed


def test_i3_misspelt_speed_header_and_missing_required_column(tmp_path):
    d = drive(50, dt=0.1, seed=7)
    tel, _ = read_csv_log(write(tmp_path / "b38.csv", i3_bytes(d, I3_WINTER, "Velocity [km/h]]]")), "tum-i3")
    assert np.allclose(tel.speed_ms, d.speed_kmh / 3.6)
    no_current = [c for c in I3_SUMMER if c != "Battery Current [A]"]
    with pytest.raises(LogError, match=r"header has no column 'Battery Current \[A\]' for current"):
        read_csv_log(write(tmp_path / "x.csv", i3_bytes(d, no_current)), "tum-i3")


def test_duplicate_header_name_is_an_error_only_when_the_profile_uses_it(tmp_path):
    d = drive(20, dt=0.1, seed=8)
    tel, _ = read_csv_log(
        write(tmp_path / "w.csv", i3_bytes(d, I3_WINTER)), "tum-i3"
    )  # duplicated vent column
    assert len(tel) == 20
    dup = I3_SUMMER + ["AirCon Power [kW]"]
    with pytest.raises(LogError, match="appears 2 times"):
        read_csv_log(write(tmp_path / "dup.csv", i3_bytes(d, dup)), "tum-i3")


# -- generic rules -----------------------------------------------------------------
SIMPLE = """
name = "simple"
[csv]
delimiter = "{delim}"
encoding = "{enc}"
[segmenter]
max_gap_s = 2.0
[columns]
time = {{ column = "t", unit = "s" }}
speed = {{ column = "v", unit = "m/s", valid = [0, 100] }}
power = {{ column = "p", unit = "kW", discharge = "positive" }}
temperature = {{ column = "T", unit = "degC" }}
{extra}
"""


def simple(delim: str = ",", enc: str = "utf-8", extra: str = ""):
    return parse_csv_profile(SIMPLE.format(delim=delim, enc=enc, extra=extra), "simple.toml")


def simple_text(n: int, start: float = 0.0, delim: str = ",") -> str:
    rows = [delim.join(["t", "v", "p", "T"])]
    rows += [
        delim.join([f"{start + 0.5 * k:.1f}", f"{10 + k % 7}", f"{5 + k % 3}.5", "20"]) for k in range(n)
    ]
    return "\n".join(rows) + "\n"


def test_gzip_is_read_transparently(tmp_path):
    text = simple_text(500)
    a, _ = read_csv_log(write(tmp_path / "a.csv", text), simple())
    b, _ = read_csv_log(write(tmp_path / "a.csv.gz", text, gz=True), simple())
    assert len(a) == 500 and same(a, b)
    assert np.allclose(a.power_w[:3], [5500.0, 6500.0, 7500.0])  # kW


def test_chunking_and_resume_from_every_chunk_are_bit_identical(tmp_path):
    d = drive(400, seed=9)
    lines = leaf_text(d, 159).split("\r\n")
    lines[50] = lines[50][:40]  # truncated row: misaligned
    lines[90] = "\x00garbage"
    path = write(tmp_path / "r.csv.gz", "\r\n".join(lines), gz=True)
    whole, r0 = read_csv_log(path, "leafspy", chunk_bytes=1 << 20)
    for chunk in (97, 1000, 4096):
        tel, r = read_csv_log(path, "leafspy", chunk_bytes=chunk)
        assert same(tel, whole) and r.stats == r0.stats and r.field_counts == r0.field_counts
        # resume from a JSON checkpoint after every chunk
        parts, state = [], None
        while True:
            reader = CsvLog(path, "leafspy", chunk_bytes=chunk, state=state)
            it = iter(reader)
            got = next(it, None)
            if got is None:
                break
            parts.append(got)
            state = json.loads(json.dumps(reader.state_dict()))
        assert same(Telemetry.concat(parts), whole)
        assert reader.stats == r0.stats and reader.rows == r0.rows == len(whole)


def test_segments_do_not_depend_on_the_chunk_size(tmp_path):
    d = drive(600, dt=0.1, seed=10)
    path = write(tmp_path / "i3.csv", i3_bytes(d, I3_WINTER))
    prof = load_csv_profile("tum-i3")

    def segments(chunk: int):
        seg = Segmenter(prof.segmenter_config(segment_m=50.0))
        out = [s for tel in CsvLog(path, prof, chunk_bytes=chunk) for s in seg.push(tel)]
        return [(s.distance_m, s.energy_j, s.grade_deg, s.t_start) for s in out], seg.totals

    ref = segments(1 << 20)
    assert len(ref[0]) >= 3
    for chunk in (64, 333, 5000):
        assert segments(chunk) == ref


def test_bad_encoding_quotes_bom_blank_and_comment_lines(tmp_path):
    prof = simple(extra="", delim=";")
    body = simple_text(6, delim=";").split("\n")
    body[2] = body[2].replace("20", "2\xe9")  # not UTF-8 once encoded as Latin-1
    body[3] = '"1.0";"11";"6.5";"20"'  # quoted fields are fine
    body[4] = '"1.5;"12";6.5;20'  # an unbalanced quote
    raw = b"\xef\xbb\xbf" + "\n".join(body[:5]).encode("latin-1") + b"\n\n" + "\n".join(body[5:]).encode()
    tel, r = read_csv_log(write(tmp_path / "e.csv", raw), prof)
    assert r.layout.header  # the BOM does not hide the first column name
    assert kinds(r) == {"bad_encoding": (1, [3]), "malformed": (1, [5])}
    assert tel.t.tolist() == [0.0, 1.0, 2.0, 2.5]
    commented = parse_csv_profile(
        SIMPLE.format(delim=",", enc="utf-8", extra="").replace(
            'encoding = "utf-8"', 'encoding = "utf-8"\ncomment = "#"\nskip_lines = 1'
        ),
        "c.toml",
    )
    text = "logger v1.2\n# a comment\n" + simple_text(3)
    tel, r = read_csv_log(write(tmp_path / "c.csv", text), commented)
    assert r.stats.total == 0 and len(tel) == 3


def test_overlong_line_is_one_malformed_line_at_any_chunk_size(tmp_path):
    text = simple_text(20).split("\n")
    text[5] = "9" * 5000
    path = write(tmp_path / "long.csv", "\n".join(text))
    ref = None
    for chunk in (16, 100, 1 << 20):
        reader = CsvLog(path, simple(), chunk_bytes=chunk, max_line_bytes=1000)
        tel = Telemetry.concat(list(reader))
        assert kinds(reader) == {"malformed": (1, [6])} and len(tel) == 19
        ref = tel if ref is None else ref
        assert same(tel, ref)


def test_truncated_gzip_is_counted_and_the_rows_before_are_kept(tmp_path):
    raw = gzip.compress(simple_text(3000).encode())
    path = write(tmp_path / "cut.csv.gz", raw[: len(raw) // 2])
    tel, r = read_csv_log(path, simple(), chunk_bytes=4096)
    assert kinds(r)["corrupt_file"][0] == 1 and 100 < len(tel) < 3000
    assert np.all(np.diff(tel.t) > 0)


def test_unreadable_files_raise_one_line_log_errors(tmp_path):
    with pytest.raises(LogError, match="no such file"):
        read_csv_log(tmp_path / "none.csv", simple())
    with pytest.raises(LogError, match="is a directory"):
        read_csv_log(tmp_path, simple())
    wrong = write(tmp_path / "w.csv", "a,b,c\n1,2,3\n")
    with pytest.raises(
        LogError, match=r"no header row .* no column 't' \(no index\) for time"
    ):  # names nothing: data, but no index
        read_csv_log(wrong, simple())
    empty, r = read_csv_log(write(tmp_path / "empty.csv", ""), simple())
    assert len(empty) == 0 and r.layout is None
    with pytest.raises(CheckpointError, match="state is malformed"):
        CsvLog(wrong, simple(), state={"profile": "simple", "offset": "x"})
    with pytest.raises(CheckpointError, match="for profile 'leafspy', not 'simple'"):
        CsvLog(wrong, simple(), state=CsvLog(wrong, "leafspy").state_dict())


def test_datetime_text_time_and_index_only_columns(tmp_path):
    prof = parse_csv_profile(
        """
[csv]
header = "no"
[columns]
time = { index = 0, format = "%Y-%m-%d %H:%M:%S" }
speed = { index = 1, unit = "km/h" }
voltage = { index = 2, unit = "V" }
current = { index = 3, unit = "A", discharge = "negative" }
temperature = { index = 4, unit = "K" }
mass = { index = 5, unit = "t", valid = [0.5, 5] }
""",
        "dt.toml",
    )
    text = (
        "2020-01-01 00:00:00,36,400,-10,293.15,1.5\n2020-01-01 00:00:01,36,400,-12,293.15,9\n"
        "2020-01-01 00:00:0x,36,400,-12,293.15,1.5\n2020-01-01 00:00:03,72,400,5,293.15,1.6\n"
    )
    tel, r = read_csv_log(write(tmp_path / "d.csv", text), prof)
    assert kinds(r) == {"bad_number": (1, [3])}
    assert tel.t.tolist() == [1577836800.0, 1577836801.0, 1577836803.0]
    assert np.allclose(tel.power_w, [4000.0, 4800.0, -2000.0]) and np.allclose(tel.temperature_c, 20.0)
    assert tel.mass_kg.tolist() == [1500.0, 1100.0, 1600.0]  # 9 t implausible: the default


def test_repeated_time_is_dropped_and_a_clock_reset_is_a_jump(tmp_path):
    rows = [
        "t,v,p,T",
        "0,10,1,20",
        "0.5,10,1,20",
        "0.5,11,1,20",
        "1.0,10,1,20",
        "0.9,10,1,20",
        "-100,10,1,20",
        "-99.5,10,1,20",
    ]
    tel, r = read_csv_log(write(tmp_path / "r.csv", "\n".join(rows)), simple())
    assert kinds(r) == {"time_repeated": (1, [4]), "time_backwards": (1, [6])}
    assert tel.t.tolist() == [0.0, 0.5, 1.0, -100.0, -99.5] and r.stats.jumps == 1


def test_huge_file_streams_in_bounded_memory(tmp_path):
    """A log written by a generator is read chunk by chunk: peak memory stays far below its size."""
    path = tmp_path / "huge.csv"
    n = 300_000
    with open(path, "w") as fh:
        fh.write("t,v,p,T\n")
        fh.writelines(f"{0.1 * k:.1f},{10 + k % 13},{k % 17 - 3},21.5\n" for k in range(n))
    size = path.stat().st_size
    tracemalloc.start()
    reader = CsvLog(path, simple(), chunk_bytes=1 << 15)
    seg = Segmenter(simple().segmenter_config())
    biggest = 0
    for tel in reader:
        biggest = max(biggest, len(tel))
        seg.push(tel)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert reader.rows == n and reader.stats.total == 0
    assert biggest < 3_000 and peak < size / 3
    assert seg.totals["distance_m"] == pytest.approx(
        sum(10 + k % 13 for k in range(n)) * 0.1 - 0.05 * (10 + 10 + (n - 1) % 13), rel=1e-9
    )


def test_state_after_the_last_chunk_resumes_to_nothing(tmp_path):
    path = write(tmp_path / "s.csv", simple_text(10))
    reader = CsvLog(path, simple())
    assert sum(len(t) for t in reader) == 10
    again = CsvLog(path, simple(), state=json.loads(json.dumps(reader.state_dict())))
    assert list(again) == [] and again.rows == 10 and math.isfinite(again.prev_t)


def test_trailing_delimiter_and_extra_unnamed_fields(tmp_path):
    """Unnamed trailing fields (a newer logger appends columns) are read, up to MAX_TRAILING_FIELDS;
    a row too short to hold every column read, or longer than that, is misaligned."""
    rows = ["t,v,p,T", "0,10,1,20,", "0.5,10,1,20,5", "1.0,10,1,20", "1.5,10,1,20,,", "2.0,10,1"]
    rows.append("2.5,10,1,20" + ",9" * (MAX_TRAILING_FIELDS + 1))
    rows.append("3.0,10,1,20" + ",9" * MAX_TRAILING_FIELDS)
    tel, r = read_csv_log(write(tmp_path / "t.csv", "\n".join(rows)), simple())
    assert kinds(r) == {"misaligned": (2, [6, 7])} and tel.t.tolist() == [0.0, 0.5, 1.0, 1.5, 3.0]
    d = drive(10, seed=12)
    lines = leaf_text(d, 155).split("\r\n")
    lines[3] += ",7"  # a 156th value
    lines[4] += ",7,8"  # two more
    lines[5] = ",".join(lines[5].split(",")[:100])  # cut short before the columns read (Ambient, epoch time)
    tel, r = read_csv_log(write(tmp_path / "x.csv", "\r\n".join(lines)), "leafspy")
    assert kinds(r) == {"misaligned": (1, [6])} and len(tel) == 9


def test_a_missing_ambient_reading_holds_the_last_one_for_a_quarter_of_an_hour(tmp_path):
    """LeafSpy's 'no reading' (203 F) keeps the row; beyond TEMPERATURE_HOLD_S without one the rows go."""
    d = drive(400, seed=30)
    rows = [leaf_row(d, k, 155) for k in range(len(d))]
    for k in range(100, 110):  # a short gap without a reading: held
        rows[k][130] = "203"
    for k in range(200, 400):  # a long one: held for a quarter of an hour, then unknown
        rows[k][130] = "188"
    text = ",".join(leaf_header(155)) + "\n" + "".join(",".join(r) + "\n" for r in rows)
    t = np.array([float(r[134]) for r in rows])
    held = np.flatnonzero(t[200:] - t[199] <= TEMPERATURE_HOLD_S) + 200
    gone = np.arange(held[-1] + 1, 400)
    assert 0 < len(gone) < 200 and t[109] - t[99] < TEMPERATURE_HOLD_S
    for chunk in (1024, 1 << 20):  # chunk-invariant: the hold's state crosses chunks
        tel, r = read_csv_log(write(tmp_path / "amb.csv", text), "leafspy", chunk_bytes=chunk)
        assert (
            r.stats.counts == {"out_of_range": len(gone)} and r.stats.first["out_of_range"][0] == gone[0] + 2
        )
        assert r.field_counts["temperature"]["held"] == 10 + len(held)
        k = np.searchsorted(tel.t, t[[99, 105, 199, held[-1]]])
        assert tel.temperature_c[k[1]] == tel.temperature_c[k[0]]
        assert tel.temperature_c[k[3]] == tel.temperature_c[k[2]]
        assert len(tel) == 400 - len(gone)
