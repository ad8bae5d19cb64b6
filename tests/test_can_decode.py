"""Profiles, DBC binding and the vectorised signal decoder (checked against cantools)."""

from __future__ import annotations

import math

import cantools
import numpy as np
import pytest
from can_fixtures import encode, synthetic_telemetry
from hypothesis import given, settings
from hypothesis import strategies as st

from gbe_filters.drivers.can_decode import CanDecoder, SignalExtractor
from gbe_filters.drivers.can_profile import (
    bind_profile,
    load_dbcs,
    load_profile,
    parse_profile,
    resolve_dbc_paths,
)
from gbe_filters.drivers.frames import CanFrames
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import DbcError, ProfileError

SIM_PROFILE = """
name = "t"
dbc = ["{dbc}"]
[signals]
speed = {{ signal = "VehicleSpeed", unit = "km/h" }}
voltage = {{ signal = "PackVoltage", unit = "V" }}
current = {{ signal = "PackCurrent", unit = "A", discharge = "positive" }}
temperature = {{ signal = "AmbientTemperature", unit = "degC" }}
"""


def _dbc(signals: str, frame_id: int = 100, length: int = 8, extra: str = "") -> str:
    return f'VERSION ""\nNS_ :\nBS_:\nBU_: A\nBO_ {frame_id} M: {length} A\n{signals}\n{extra}\n'


def _frames(data: np.ndarray, can_id: int = 100, t0: float = 0.0) -> CanFrames:
    n = len(data)
    return CanFrames(
        t0 + np.arange(n) * 0.01,
        np.full(n, can_id, np.uint32),
        np.zeros(n, bool),
        np.full(n, data.shape[1], np.uint8),
        data.astype(np.uint8),
        np.zeros(n, bool),
        np.zeros(n, np.int16),
        ["vcan0"],
        np.arange(1, n + 1),
    )


@st.composite
def signal_defs(draw):
    big = draw(st.booleans())
    length = draw(st.integers(1, 64))
    if big:
        # MSB at DBC bit s; the field runs "down" through the bytes (sawtooth numbering)
        s = draw(st.integers(0, 63).filter(lambda s: 8 * (s // 8) + 7 - s % 8 + length <= 64))
    else:
        s = draw(st.integers(0, 64 - length))
    signed = draw(st.booleans()) and length > 1
    scale = draw(st.sampled_from([1, 0.5, 0.01, 0.05, 2.5, -1.0]))
    offset = draw(st.sampled_from([0, -40.5, 100, -0.25]))
    return f' SG_ S : {s}|{length}@{0 if big else 1}{"-" if signed else "+"} ({scale},{offset}) [0|0] "" A'


@settings(max_examples=300, deadline=None)
@given(signal_defs(), st.lists(st.binary(min_size=8, max_size=8), min_size=1, max_size=8))
def test_vectorised_extraction_equals_cantools(sig_line, payloads):
    msg = cantools.database.load_string(_dbc(sig_line), "dbc", strict=False).messages[0]
    ext = SignalExtractor(msg.signals[0])
    data = np.frombuffer(b"".join(payloads), np.uint8).reshape(-1, 8)
    got = ext.physical(data)
    want = [float(msg.decode(p, decode_choices=False)["S"]) for p in payloads]
    assert np.allclose(got, want, rtol=1e-12, atol=0.0), (sig_line, got, want)


@pytest.mark.parametrize(
    "line, valtype",
    [
        (' SG_ F : 0|32@1- (1,0) [0|0] "" A', 1),
        (' SG_ F : 32|32@1- (0.5,3) [0|0] "" A', 1),
        (' SG_ F : 0|64@1- (2,1) [0|0] "" A', 2),
    ],
)
def test_float_signals_equal_cantools(line, valtype):
    msg = cantools.database.load_string(
        _dbc(line, extra=f"SIG_VALTYPE_ 100 F : {valtype};"), "dbc", strict=False
    ).messages[0]
    rng = np.random.default_rng(3)
    payloads = [np.float64(x).tobytes() for x in rng.normal(0, 1e3, 10)]
    payloads += [np.array([x, y], np.float32).tobytes() for x, y in rng.normal(0, 1e3, (10, 2))]
    data = np.frombuffer(b"".join(payloads), np.uint8).reshape(-1, 8)
    got = SignalExtractor(msg.signals[0]).physical(data)
    want = [msg.decode(p, decode_choices=False)["F"] for p in payloads]
    assert np.allclose(got, want, rtol=1e-12, equal_nan=True)


def test_gbe_sim_signals_equal_cantools_decode_message():
    db = cantools.database.load_file(str(load_profile("gbe-sim").dbc[0]))
    rng = np.random.default_rng(0)
    data = rng.integers(0, 256, (200, 8), dtype=np.uint8)
    for msg in db.messages:
        want = [db.decode_message(msg.frame_id, bytes(row), decode_choices=False) for row in data]
        for s in msg.signals:
            got = SignalExtractor(s).physical(data)
            assert np.allclose(got, [w[s.name] for w in want], rtol=1e-12), s.name


def _decoder(profile="gbe-sim", dbc=None):
    prof = load_profile(profile)
    return CanDecoder(prof, load_dbcs(resolve_dbc_paths(prof, dbc)))


def test_decoded_telemetry_matches_the_encoded_one():
    tel = synthetic_telemetry(duration_s=60.0)
    out = _decoder().decode(encode(tel))
    # one sample per battery frame; the first comes before any environment frame of the record? no: same sample
    assert len(out) == len(tel)
    assert np.allclose(out.speed_ms, tel.speed_ms, atol=0.01 / 3.6 + 1e-9)
    assert np.allclose(out.power_w, tel.power_w, rtol=2e-3, atol=30.0)  # 0.01 V x 0.05 A quantisation
    assert np.allclose(out.temperature_c, 15.0, atol=0.01)
    assert np.allclose(out.mass_kg, 1100.0)
    assert np.allclose(out.wind_ms, 2.0, atol=0.01)
    assert np.allclose(out.hvac_w, tel.hvac_w, atol=1.0)  # the plant's eq-11 HVAC power (943 W at 15 C)


def test_decoding_is_chunk_invariant():
    frames = encode(synthetic_telemetry(duration_s=60.0))
    frames.line = np.arange(1, len(frames) + 1)
    whole = _decoder().decode(frames)
    dec = _decoder()
    parts, i = [], 0
    rng = np.random.default_rng(1)
    while i < len(frames):
        k = int(rng.integers(1, 50))
        parts.append(dec.decode(frames.take(np.arange(i, min(i + k, len(frames))))))
        i += k
    got = Telemetry.concat(parts)
    for f in ("t", "speed_ms", "power_w", "temperature_c", "mass_kg", "wind_ms", "grade_deg"):
        assert np.array_equal(getattr(got, f), getattr(whole, f)), f


def test_unknown_unused_short_and_invalid_frames_are_counted(tmp_path):
    frames = encode(synthetic_telemetry(duration_s=10.0))
    n = len(frames)
    extra = CanFrames(
        np.full(3, 20.0),
        np.array([0x7FF, 0x100, 0x110], np.uint32),
        np.zeros(3, bool),
        np.array([8, 1, 8], np.uint8),
        np.zeros((3, 8), np.uint8),
        np.zeros(3, bool),
        np.zeros(3, np.int16),
        ["vcan0"],
        np.arange(3),
    )
    all_frames = CanFrames.concat([frames, extra])
    all_frames.line = np.arange(1, len(all_frames) + 1)
    dec = _decoder()
    dec.decode(all_frames)
    s = dec.stats
    assert s.frames == n + 3
    assert s.frames_unknown == 1  # 0x7FF is in no DBC
    assert s.frames_unused == 0  # every gbe_sim message is used by the profile
    assert s.signals["speed"].short == 1  # 1-byte GBE_Drive frame
    prof_text = SIM_PROFILE.format(dbc=load_profile("gbe-sim").dbc[0]).replace(
        'unit = "V" }', 'unit = "V", valid = [400.0, 500.0] }'
    )
    prof = parse_profile(prof_text, "t.toml")
    dec2 = CanDecoder(prof, load_dbcs([load_profile("gbe-sim").dbc[0]]))
    out = dec2.decode(frames)
    assert len(out) == 0 and dec2.stats.signals["voltage"].invalid > 0  # ~360 V pack: all outside
    assert dec2.stats.frames_unused > 0  # environment/vehicle frames not used by this profile


def test_nan_float_signal_is_counted(tmp_path):
    dbc = tmp_path / "f.dbc"
    dbc.write_text(
        _dbc(
            ' SG_ V : 0|16@1+ (0.01,0) [0|0] "" A\n SG_ I : 16|32@1- (1,0) [0|0] "" A\n'
            ' SG_ S : 48|8@1+ (1,0) [0|0] "" A\n SG_ T : 56|8@1- (1,0) [0|0] "" A',
            extra="SIG_VALTYPE_ 100 I : 1;",
        )
    )
    prof = parse_profile(
        '[signals]\nspeed={signal="S",unit="m/s"}\nvoltage={signal="V",unit="V"}\n'
        'current={signal="I",unit="A",discharge="positive"}\ntemperature={signal="T",unit="degC"}\n',
        "f",
    )
    dec = CanDecoder(prof, load_dbcs([dbc]))
    rows = []
    for cur in (10.0, math.nan, 20.0):
        b = bytearray(8)
        b[0:2] = (36000).to_bytes(2, "little")
        b[2:6] = np.float32(cur).tobytes()
        b[6], b[7] = 10, 15
        rows.append(bytes(b))
    out = dec.decode(_frames(np.frombuffer(b"".join(rows), np.uint8).reshape(-1, 8)))
    assert dec.stats.signals["current"].nan == 1
    assert len(out) == 2 and np.allclose(out.power_w, [3600.0, 7200.0])


def test_multiplexed_signal(tmp_path):
    dbc = tmp_path / "m.dbc"
    dbc.write_text(
        _dbc(
            ' SG_ Mux M : 0|8@1+ (1,0) [0|0] "" A\n SG_ V m1 : 8|16@1+ (0.1,0) [0|0] "" A\n'
            ' SG_ I m2 : 8|16@1- (0.1,0) [0|0] "" A\n SG_ S : 24|16@1+ (0.01,0) [0|0] "" A\n'
            ' SG_ T : 40|8@1- (1,0) [0|0] "" A'
        )
    )
    prof = parse_profile(
        '[signals]\nspeed={signal="S",unit="m/s"}\nvoltage={signal="V",unit="V"}\n'
        'current={signal="I",unit="A",discharge="negative"}\ntemperature={signal="T",unit="degC"}\n',
        "m",
    )
    db = cantools.database.load_file(str(dbc), strict=False)
    msg = db.messages[0]
    payloads = [
        msg.encode({"Mux": 1, "V": 350.0, "S": 10.0, "T": 20}),
        msg.encode({"Mux": 2, "I": -100.0, "S": 10.0, "T": 20}),
        msg.encode({"Mux": 2, "I": -50.0, "S": 12.0, "T": 20}),
    ]
    dec = CanDecoder(prof, load_dbcs([dbc]))
    out = dec.decode(_frames(np.frombuffer(b"".join(payloads), np.uint8).reshape(-1, 8)))
    assert np.allclose(out.power_w, [35000.0, 17500.0]) and np.allclose(out.speed_ms, [10.0, 12.0])
    assert dec.stats.signals["voltage"].not_selected == 2


# -- profiles and DBC loading ------------------------------------------------------------


def test_bundled_profiles_load_by_name():
    sim = load_profile("gbe-sim")
    assert sim.dbc and sim.dbc[0].name == "gbe_sim.dbc" and sim.dbc[0].exists()
    assert sim.signals["current"][0].factor == 1.0  # positive = discharge
    leaf = load_profile("leaf-ze1")
    assert leaf.dbc == [] and leaf.signals["current"][0].factor == -1.0  # negative = discharge
    assert leaf.signals["speed"][0].factor == pytest.approx(1 / 3.6)
    assert len(leaf.signals["hvac_power"]) == 2
    with pytest.raises(ProfileError, match="ships no DBC"):
        resolve_dbc_paths(leaf, None)


@pytest.mark.parametrize(
    "text, match",
    [
        ("[signals\n", "not valid TOML"),
        ("x = 1\n[signals]\n", "unknown key"),
        ("[signals]\nspeed = {signal='a', unit='km/h'}\n", "lacks required"),
        ("[signals]\nsped = {signal='a', unit='km/h'}\n", "unknown field"),
        (
            "[signals]\nspeed={signal='a',unit='furlong/fortnight'}\nvoltage={signal='b',unit='V'}\n"
            "current={signal='c',unit='A',discharge='positive'}\ntemperature={signal='d',unit='degC'}",
            "unit",
        ),
        (
            "[signals]\nspeed={signal='a',unit='m/s'}\nvoltage={signal='b',unit='V'}\n"
            "current={signal='c',unit='A'}\ntemperature={signal='d',unit='degC'}",
            "which sign is discharge",
        ),
        (
            "[signals]\nspeed={signal='a',unit='m/s',valid=[2,1]}\nvoltage={signal='b',unit='V'}\n"
            "current={signal='c',unit='A',discharge='negative'}\ntemperature={signal='d',unit='degC'}",
            "empty",
        ),
        (
            "[signals]\nspeed={signal='a',unit='m/s'}\nvoltage={signal='b',unit='V'}\n"
            "current={signal='c',unit='A',discharge='negative'}\ntemperature={signal='d',unit='degC'}\n"
            "[defaults]\nwind_ms='heavy'",
            "finite number",
        ),
        (
            "[signals]\nspeed={signal='a',unit='m/s'}\nvoltage={signal='b',unit='V'}\n"
            "current={signal='c',unit='A',discharge='negative'}\ntemperature={signal='d',unit='degC'}\n"
            "[defaults]\nmass_kg=1500",
            "defaults.mass_kg: a profile describes a log's format, not a car",
        ),
        (
            "[signals]\nspeed={signal='a',unit='m/s'}\nvoltage={signal='b',unit='V'}\n"
            "current=[{signal='c',unit='A',discharge='negative'},{signal='e',unit='A',discharge='negative'}]\n"
            "temperature={signal='d',unit='degC'}",
            "current must be one signal",
        ),
    ],
)
def test_profile_errors_are_one_line(text, match):
    with pytest.raises(ProfileError, match=match) as e:
        parse_profile(text, "p.toml")
    assert "\n" not in str(e.value)


def test_profile_file_errors(tmp_path):
    with pytest.raises(ProfileError, match="no such profile"):
        load_profile(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe[signals]")
    with pytest.raises(ProfileError, match="UTF-8"):
        load_profile(bad)


def test_signal_missing_from_dbc_and_ambiguous_signal(tmp_path):
    dbc = load_profile("gbe-sim").dbc[0]
    prof = parse_profile(SIM_PROFILE.format(dbc=dbc).replace('"VehicleSpeed"', '"NoSuchSignal"'), "x")
    with pytest.raises(ProfileError, match="NoSuchSignal.*none of the DBCs"):
        bind_profile(prof, load_dbcs([dbc]))
    other = tmp_path / "other.dbc"
    other.write_text(_dbc(' SG_ VehicleSpeed : 0|16@1+ (0.01,0) [0|0] "" A', frame_id=500))
    prof = parse_profile(SIM_PROFILE.format(dbc=dbc), "x")
    with pytest.raises(ProfileError, match="several messages"):
        bind_profile(prof, load_dbcs([dbc, other]))
    prof = parse_profile(
        SIM_PROFILE.format(dbc=dbc).replace('unit = "km/h"', 'unit = "km/h", message = "GBE_Drive"'), "x"
    )
    assert bind_profile(prof, load_dbcs([dbc, other]))["speed"][0].message.frame_id == 0x100


def test_dbc_errors(tmp_path):
    with pytest.raises(DbcError, match="no such DBC"):
        load_dbcs([tmp_path / "missing.dbc"])
    junk = tmp_path / "junk.dbc"
    junk.write_bytes(b"BO_ this is not a dbc \x00\xff\n")
    with pytest.raises(DbcError) as e:
        load_dbcs([junk])
    assert "\n" not in str(e.value)
