"""CSV profiles: the bundled ones, CSV-or-CAN detection, hostile profiles and fuzzed logs.

Outcome is always a profile, or one ProfileError line; a log always reads to
rows plus counted skips -- never another exception.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from csv_fixtures import drive, leaf_text, write
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gbe_filters.drivers.can_profile import load_profile
from gbe_filters.drivers.csv_log import CsvLog, read_csv_log
from gbe_filters.drivers.csv_profile import (
    BUNDLED_CSV_PROFILES,
    load_csv_profile,
    parse_csv_profile,
    profile_kind,
)
from gbe_filters.drivers.profile_file import bundled_profile_path
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import ProfileError

HYP = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

GOOD = """
name = "g"
[columns]
time = { column = "t", unit = "s" }
speed = { column = "v", unit = "km/h" }
voltage = { column = "U", unit = "V" }
current = { column = "I", unit = "A", discharge = "negative" }
temperature = { column = "T", unit = "degC" }
"""


def test_bundled_profiles_load_with_their_settings():
    leaf, i3 = (load_csv_profile(n) for n in BUNDLED_CSV_PROFILES)
    assert leaf.max_gap_s == 30.0 and leaf.format.delimiter == "," and leaf.format.fields == (155, 158, 159)
    assert leaf.columns["temperature"][0].conv.convert(212.0) == pytest.approx(100.0)  # degF
    assert leaf.columns["current"][0].conv.factor == 1.0  # positive = discharge
    assert [s.conv.factor for s in leaf.columns["hvac_power"]] == [50.0, 250.0]
    assert i3.max_gap_s == 1.0 and i3.format.delimiter == ";" and i3.format.encoding == "iso8859-1"
    assert i3.columns["current"][0].conv.factor == -1.0  # negative = discharge
    assert len(i3.columns["hvac_power"][1].refs) == 2 and i3.columns["hvac_power"][1].optional
    assert i3.columns["speed"][0].refs[0].names == ("Velocity [km/h]", "Velocity [km/h]]]")
    # a profile is not a car: the mass of rows without one comes from --mass or the model's vehicle,
    # whose driving mass (kerb + a 75 kg driver) is what the two profiles used to carry
    from gbe_filters.model.vehicle_file import load_preset

    assert load_preset("bmw-i3-60ah").driving_mass_kg == 1320.0
    assert load_preset("leaf-2013-24").driving_mass_kg == 1595.0
    assert i3.segmenter_config(segment_m=250.0).max_gap_s == 1.0
    heavier = i3.with_defaults(mass_kg=1500.0)
    assert heavier.defaults["mass_kg"] == 1500.0 and i3.defaults["mass_kg"] != 1500.0
    with pytest.raises(ProfileError, match="mass_kg"):
        i3.with_defaults(mass_kg=-1.0)


def test_profile_kind_tells_csv_from_can(tmp_path):
    assert [profile_kind(n) for n in ("leafspy", "tum-i3", "gbe-sim", "leaf-ze1")] == [
        "csv",
        "csv",
        "can",
        "can",
    ]
    (tmp_path / "c.toml").write_text(GOOD)
    can_text = load_profile("gbe-sim").dbc[0].with_name("gbe-sim.toml").read_text()
    (tmp_path / "k.toml").write_text(can_text)
    assert profile_kind(tmp_path / "c.toml") == "csv" and profile_kind(tmp_path / "k.toml") == "can"
    (tmp_path / "both.toml").write_text(GOOD + "\n[signals]\n")
    (tmp_path / "none.toml").write_text('name = "x"\n')
    (tmp_path / "bad.toml").write_text("[columns\n")
    for f, msg in (
        ("both.toml", "not both"),
        ("none.toml", "found neither"),
        ("bad.toml", "not valid TOML"),
        ("missing.toml", "no such profile"),
    ):
        with pytest.raises(ProfileError, match=msg):
            profile_kind(tmp_path / f)


HOSTILE = [
    ("", "a \\[columns\\] table is required"),
    ("[columns]\nfoo = 1", "unknown field"),
    (GOOD + "\n[extra]\n", "unknown key"),
    (GOOD.replace('time = { column = "t", unit = "s" }\n', ""), "lacks required field.*time"),
    (
        GOOD.replace('voltage = { column = "U", unit = "V" }\n', ""),
        "either power or both voltage and current",
    ),
    (GOOD + 'power = { column = "P", unit = "W", discharge = "positive" }', "either power or both"),
    (GOOD.replace(', discharge = "negative"', ""), "say which sign is discharge"),
    (GOOD.replace('discharge = "negative"', 'discharge = ["negative"]'), "discharge must be one of"),
    (GOOD.replace('unit = "km/h"', 'unit = "furlong/fortnight"'), "unit 'furlong/fortnight' not one of"),
    (GOOD.replace('column = "v"', 'column = ""'), "non-empty header name"),
    (GOOD.replace('column = "v"', "column = 3"), "non-empty header name"),
    (GOOD.replace('column = "v"', "index = -1"), "index must be a whole number"),
    (GOOD.replace('column = "v"', "index = 1.5"), "index must be a whole number"),
    (GOOD.replace('column = "v"', "index = true"), "index must be a whole number"),
    (GOOD.replace('column = "v", ', ""), "say which column"),
    (GOOD.replace('unit = "degC"', 'unit = "degC", valid = [10, -10]'), "is empty"),
    (GOOD.replace('unit = "degC"', 'unit = "degC", valid = "hot"'), "valid must be"),
    (GOOD.replace('unit = "degC"', 'unit = "degC", scale = 0'), "scale must be finite with magnitude in"),
    (GOOD.replace('unit = "degC"', 'unit = "degC", scale = nan'), "scale must be finite"),
    (GOOD.replace('unit = "degC"', 'unit = "degC", sign = 2'), "sign \\+1 or -1"),
    (GOOD.replace('unit = "degC"', 'unit = "degC", positive = "up"'), "does not apply"),
    (GOOD.replace('unit = "degC"', 'unit = "degC", optional = true'), "optional applies to a term"),
    (GOOD.replace('unit = "degC"', 'unit = "degC", format = "%H"'), "applies to time only"),
    (GOOD.replace('unit = "s" }', 'unit = "s", format = "%H" }'), "no unit and no product"),
    (
        GOOD.replace('{ column = "v", unit = "km/h" }', '[{ column = "v", unit = "km/h" }]'),
        "must be one column",
    ),
    (GOOD + "hvac_power = []", "empty list"),
    (GOOD + 'hvac_power = [{ column = "a", unit = "W", optional = true }]', "at least one term"),
    (GOOD + 'hvac_power = { product = ["a"], unit = "W" }', "list of 2 to 8"),
    (GOOD + 'hvac_power = { product = ["a", "b"], column = "c", unit = "W" }', "not both"),
    (GOOD + 'hvac_power = { product = ["a", { column = "b", x = 1 }], unit = "W" }', "unknown key"),
    (GOOD + 'hvac_power = { product = ["a", [1]], unit = "W" }', "non-empty header name"),
    (GOOD + 'hvac_power = { product = "ab", unit = "W" }', "list of 2 to 8"),
    (GOOD + 'hvac_power = "AC"', "must be a table"),
    (GOOD + 'elevation = { column = "z", unit = "m" }\ngrade = { column = "g", unit = "deg" }', "not both"),
    (GOOD + "[csv]\ndelimiter = ';;'", "one character"),
    (GOOD + "[csv]\ndelimiter = '\\n'", "one character"),
    (GOOD + "[csv]\ndelimiter = '\"'", "must differ"),
    (GOOD + "[csv]\nencoding = 'utf-16'", "ASCII-compatible"),
    (GOOD + "[csv]\nencoding = 'klingon'", "ASCII-compatible"),
    (GOOD + "[csv]\nencoding = 5", "ASCII-compatible"),
    (GOOD + "[csv]\nheader = 'maybe'", "header must be"),
    (GOOD + "[csv]\nfields = [0]", "csv.fields"),
    (GOOD + "[csv]\nfields = 155", "csv.fields"),
    (GOOD + "[csv]\nskip_lines = -1", "skip_lines"),
    (GOOD + "[csv]\ncomment = 1", "comment"),
    (GOOD + "[csv]\nsep = ','", "unknown key"),
    ("csv = 3\n" + GOOD, "must be a table"),
    (GOOD + "[segmenter]\nmax_gap_s = 0", "max_gap_s must be a finite number > 0"),
    (GOOD + "[segmenter]\nmax_gap_s = inf", "max_gap_s must be a finite number > 0"),
    (GOOD + "[segmenter]\nmax_gap_s = '5'", "max_gap_s must be a finite number > 0"),
    (GOOD + "[segmenter]\nsegment_m = 5", "unknown key"),
    (GOOD + "[grade]\nmode = 'future'", "grade.mode"),
    (GOOD + "[grade]\nwindow_m = -5", "window_m must be"),
    (GOOD + "[grade]\nwindow_m = 10\nmin_span_m = 20", "must not exceed"),
    (GOOD + "[grade]\nmax_step_m = true", "grade.max_step_m must be a finite number, got True"),
    (GOOD + "[defaults]\nmass_kg = 1500", "defaults.mass_kg: a profile describes a log's format, not a car"),
    (GOOD + "[defaults]\nwind_ms = nan", "wind_ms must be a finite number"),
    (GOOD + "[defaults]\nhvac_w = inf", "hvac_w must be a finite number or nan"),
    (GOOD + "[defaults]\nspeed = 1", "unknown key"),
    (GOOD + "[defaults]\ngrade_deg = '1.5'", "grade_deg must be a finite number, got '1.5'"),
    ("name = 5\n" + GOOD.replace('name = "g"', ""), "name must be a string"),
    ("[columns\n", "not valid TOML"),
    ("a = " + "[" * 5000 + "]" * 5000, "not valid TOML"),
]


@pytest.mark.parametrize("text,msg", HOSTILE)
def test_hostile_profiles_are_one_line_profile_errors(text, msg):
    with pytest.raises(ProfileError, match=msg) as exc:
        parse_csv_profile(text, "p.toml")
    assert "\n" not in str(exc.value) and str(exc.value).startswith("p.toml")


def test_nan_hvac_default_and_named_bundled_files(tmp_path):
    p = parse_csv_profile(GOOD + "[defaults]\nhvac_w = nan\naux_w = 120\n", "p.toml")
    assert math.isnan(p.defaults["hvac_w"]) and p.defaults["aux_w"] == 120.0
    (tmp_path / "leafspy").write_text(GOOD)  # a path that exists wins over the bundled name
    assert load_csv_profile(tmp_path / "leafspy").name == "g"
    with pytest.raises(ProfileError, match="bundled profiles: leafspy, tum-i3"):
        load_csv_profile(tmp_path / "nope.toml")
    (tmp_path / "latin.toml").write_bytes(GOOD.replace('"g"', '"\xe9"').encode("latin-1"))
    with pytest.raises(ProfileError, match="not UTF-8"):
        load_csv_profile(tmp_path / "latin.toml")


@HYP
@given(st.integers(0, 2**32 - 1), st.integers(1, 40))
def test_mutated_profile_text_is_a_profile_or_one_profile_error(seed, n_mut):
    rng = np.random.default_rng(seed)
    text = list(bundled_profile_path("leafspy").read_text())
    alphabet = list("[]{}=,\"'.-+0123456789 \nabcxyz_#") + [
        "nan",
        "inf",
        "true",
        "column",
        "index",
        "product",
    ]
    for _ in range(n_mut):
        k = int(rng.integers(0, len(text)))
        op = rng.integers(0, 3)
        if op == 0:
            del text[k]
        elif op == 1:
            text.insert(k, alphabet[int(rng.integers(0, len(alphabet)))])
        else:
            text[k] = alphabet[int(rng.integers(0, len(alphabet)))]
    try:
        parse_csv_profile("".join(text), "m.toml")
    except ProfileError as exc:
        assert "\n" not in str(exc)


# -- fuzzed logs --------------------------------------------------------------------
LEAF = leaf_text(drive(60, seed=11), 159).encode("latin-1").split(b"\r\n")[:-1]


def _mutate(line: bytes, rng: np.random.Generator) -> bytes:
    op = int(rng.integers(0, 8))
    if op == 0:
        return line[: int(rng.integers(0, len(line) + 1))]
    if op == 1:
        k = int(rng.integers(0, len(line) + 1))
        return line[:k] + bytes(rng.integers(0, 256, int(rng.integers(1, 20)), dtype=np.uint8)) + line[k:]
    if op == 2:
        f = line.split(b",")
        rng.shuffle(f)
        return b",".join(f)
    if op == 3:
        return line.replace(b",", b"", int(rng.integers(1, 4)))
    if op == 4:
        return line + b"," + line
    if op == 5:
        return line.replace(b".", b'"', 1)
    if op == 6:
        return b"9" * int(rng.integers(1, 3000))
    return line


def _data_lines(buf: bytes) -> int:
    lines = buf.split(b"\n")
    return sum(bool(x.rstrip(b"\r").decode("latin-1").strip()) for x in lines[1:])


@HYP
@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.integers(16, 5000))
def test_mutated_leafspy_rows_are_rows_or_counted_skips_at_any_chunk_size(seed, n, chunk):
    rng = np.random.default_rng(seed)
    body = [_mutate(LEAF[int(rng.integers(1, len(LEAF)))], rng) for _ in range(n)]
    buf = b"\r\n".join([LEAF[0]] + body) + (b"\r\n" if rng.integers(0, 2) else b"")
    with tempfile.TemporaryDirectory() as d:
        path = write(Path(d) / "f.csv", buf)
        whole, r = read_csv_log(path, "leafspy")
        part = CsvLog(path, "leafspy", chunk_bytes=chunk, max_line_bytes=1 << 16)
        parts = Telemetry.concat(list(part))
    assert len(whole) + r.stats.total == _data_lines(buf)
    assert part.stats == r.stats and len(parts) == len(whole)
    assert np.array_equal(parts.t, whole.t) and np.array_equal(parts.grade_deg, whole.grade_deg)
    assert np.count_nonzero(np.diff(whole.t) <= 0) <= r.stats.jumps  # only clock resets go back (counted)
    assert np.all(whole.speed_ms >= 0) and np.isfinite(whole.power_w).all()
