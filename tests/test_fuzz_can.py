"""Hostile input for the CAN path (issue 7): candump reader, DBC and profile loaders, CLI arguments.

Outcome is always one of: parsed, counted skip, or a one-line error with exit
code 2 -- never another exception, never a hang.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from can_fixtures import log_text, write_log
from fuzz_can_lib import base_lines, check_buffer, is_blank, mutate_lines, structured_lines
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gbe_filters.drivers.can_profile import bind_profile, load_dbcs, load_profile, parse_profile
from gbe_filters.drivers.candump import CandumpReader
from gbe_filters.drivers.candump_parse import parse_lines
from gbe_filters.errors import DbcError, ProfileError
from gbe_filters.replay.cli import main

VALID_LINES = log_text(duration_s=120.0, dt=0.05).encode().splitlines()
PROFILE_TEXT = load_profile("gbe-sim").dbc[0].with_name("gbe-sim.toml").read_text()
DBC_TEXT = load_profile("gbe-sim").dbc[0].read_bytes()
HYP = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _outcome(buf: bytes) -> None:
    frames, stats, _ = parse_lines(buf, terminated=False)
    lines = buf.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    assert len(frames) + stats.total == sum(not is_blank(ln) for ln in lines)


@HYP
@given(st.binary(max_size=3000))
def test_random_bytes(buf):
    _outcome(buf)


@HYP
@given(st.lists(st.integers(0, len(VALID_LINES) - 1), min_size=1, max_size=40), st.integers(0, 2**32 - 1))
def test_mutated_real_lines(picks, seed):
    rng = np.random.default_rng(seed)
    lines, _ = mutate_lines([VALID_LINES[i] for i in sorted(picks)], rng)
    _outcome(b"\n".join(lines) + b"\n")


@HYP
@given(st.text(alphabet=st.characters(codec="utf-8"), max_size=400))
def test_random_text_lines(text):
    _outcome(text.encode("utf-8", "surrogatepass"))


@HYP
@given(st.integers(0, 2**32 - 1), st.integers(1, 60), st.integers(0, 3))
def test_structured_random_lines(seed, n, n_valid):
    rng = np.random.default_rng(seed)
    lines = structured_lines(rng, n) + VALID_LINES[:n_valid]
    rng.shuffle(lines)
    _outcome(b"\n".join(lines))


def test_100k_mutated_lines_whole_chunked_and_python_can(tmp_path):
    rng = np.random.default_rng(2024)
    lines, kinds = mutate_lines(base_lines(VALID_LINES, 100_000, rng), rng)
    assert sum(kinds.values()) == 100_000 and min(kinds.values()) > 5000
    out = check_buffer(b"\n".join(lines) + b"\n", 1 << 16, tmp_path, python_can_sample=300, rng=rng)
    assert out["parsed"] > 9000  # the "keep" lines (and harmless mutations) still parse
    assert out["malformed"] > 1000 and out["bad_hex"] > 100 and out["truncated"] > 100


def test_truncated_files_at_every_cut(tmp_path):
    text = b"\n".join(VALID_LINES[:40]) + b"\n"
    for cut in range(0, len(text), 7):
        _outcome(text[:cut])


@HYP
@given(st.integers(1, 2000), st.integers(1, 20000))
def test_huge_lines_are_counted_once(tmp_path, n_lines, width):
    buf = b"(1.0) vcan0 001#01\n" + b"7" * width * 50 + b"\n(2.0) vcan0 002#02\n"
    p = tmp_path / "h.log"
    p.write_bytes(buf)
    r = CandumpReader(p, chunk_bytes=max(1024, n_lines * 8))
    frames = list(r)
    assert sum(len(f) for f in frames) == 2 and r.stats.counts == {"malformed": 1}


# -- DBC and profile loaders --------------------------------------------------------


@HYP
@given(st.binary(max_size=2000))
def test_random_bytes_as_dbc(tmp_path, raw):
    p = tmp_path / "x.dbc"
    p.write_bytes(raw)
    try:
        load_dbcs([p])
    except DbcError as exc:
        assert "\n" not in str(exc)


@HYP
@given(st.integers(0, len(DBC_TEXT) - 1), st.integers(0, 200), st.binary(max_size=20))
def test_mutated_dbc(tmp_path, pos, cut, junk):
    p = tmp_path / "m.dbc"
    p.write_bytes(DBC_TEXT[:pos] + junk + DBC_TEXT[pos + cut :])
    try:
        dbcs = load_dbcs([p])
        bind_profile(load_profile("gbe-sim"), dbcs)
    except (DbcError, ProfileError) as exc:
        assert "\n" not in str(exc)


@HYP
@given(st.text(max_size=600))
def test_random_profile_text(text):
    try:
        parse_profile(text, "fuzz.toml")
    except ProfileError as exc:
        assert "\n" not in str(exc)


@HYP
@given(st.integers(0, len(PROFILE_TEXT) - 1), st.integers(0, 40), st.text(max_size=20))
def test_mutated_profile(pos, cut, junk):
    try:
        parse_profile(PROFILE_TEXT[:pos] + junk + PROFILE_TEXT[pos + cut :], "fuzz.toml")
    except ProfileError as exc:
        assert "\n" not in str(exc)


def test_profile_as_invalid_utf8_file(tmp_path):
    p = tmp_path / "p.toml"
    p.write_bytes(PROFILE_TEXT.encode()[:50] + b"\xff\xfe\xc3\x28" + PROFILE_TEXT.encode()[50:])
    with pytest.raises(ProfileError, match="UTF-8"):
        load_profile(p)


# -- CLI arguments ----------------------------------------------------------------------

ARG_POOL = [
    "replay",
    "play",
    "stream",
    "--profile",
    "gbe-sim",
    "leaf-ze1",
    "--dbc",
    "--json",
    "--quiet",
    "--segment-m",
    "--estimator",
    "rls",
    "kf",
    "--checkpoint",
    "--resume",
    "--out",
    "--interface",
    "virtual",
    "--channel",
    "--speed",
    "--self-test",
    "--max-speed-range",
    "--saturation",
    "off",
    "-5",
    "nan",
    "inf",
    "1e309",
    "0",
    "\udcff\udcfe",
    "é",
    "",
    "--",
    "-",
    "--checkpoint-every",
    "--idle-timeout",
]


@HYP
@given(st.lists(st.sampled_from(ARG_POOL) | st.text(max_size=12), max_size=10))
def test_random_cli_arguments(tmp_path, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    if "--self-test" in argv or argv[:1] == ["stream"]:
        argv = [a for a in argv if a != "--self-test"] + ["--idle-timeout", "0.01"]
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    _, err = capsys.readouterr()
    assert code in (0, 2), (argv, code, err)
    if code == 2:
        assert err.count("\n") == 1 and "Traceback" not in err


def test_cli_on_hostile_logs(tmp_path, capsys):
    log = write_log(tmp_path / "ok.log", duration_s=60.0)
    data = log.read_bytes()
    cases = {
        "empty.log": b"",
        "binary.log": bytes(range(256)) * 50,
        "cut.log": data[: len(data) // 3],
        "utf8.log": data.replace(b"vcan0", "vcän0\udcff".encode("utf-8", "surrogateescape"), 50),
        "fake.log.gz": b"\x1f\x8b" + data[:100],
    }
    usable = {
        "cut.log",
        "utf8.log",
    }  # frames that decode; the others give nothing: an error, the summary still out
    for name, raw in cases.items():
        (tmp_path / name).write_bytes(raw)
        argv = ["replay", str(tmp_path / name), "--profile", "gbe-sim", "--json", "--quiet"]
        code = main(argv)
        out, err = capsys.readouterr()
        s = json.loads(out)
        assert s["frames"] >= 0 and np.isfinite(s["distance_m"])
        if name in usable:
            assert code == 0 and not s["unusable_logs"], (name, err)
        else:
            assert code == 2 and err.count("\n") == 1 and name in err and "nothing usable" in err, (name, err)
            assert main([*argv, "--skip-unusable"]) == 0  # said to skip such files: a warning
            assert "warning" in capsys.readouterr().err


def test_long_first_line_layout_does_not_read_past_the_buffer():
    # the layout guess takes delimiter offsets from the first line; shorter lines near the end must not overrun
    first = b"(" + b"1" * 300 + b"." + b"5" * 8 + b") " + b"x" * 16 + b" 123#00"
    for tail in (b"", b"\n(1", b"\n(1.0) a 1#", b"\n" + first[:30], b"\n(1.0)\n(2.0) b"):
        _outcome(first + tail)


@pytest.mark.parametrize("argv", [["replay", "replay", "-\n"], ["route", "--from\nx"], ["-\r"]])
def test_an_argument_error_naming_a_newline_is_one_line(capsys, argv):
    """Found by test_random_cli_arguments in CI: argparse echoed the unrecognized '-\\n' over two lines."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    _, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and err.endswith("--help)\n")


@pytest.mark.parametrize(
    "argv",
    [
        ["replay", "\x00"],  # found by test_random_cli_arguments: os.stat's ValueError was an internal error
        ["replay", "gbe_filters/data/sample_drive.log.gz", "--profile", "gbe-sim", "--out", "a\x00b"],
        ["play", "\x00", "--interface", "virtual", "--channel", "gbe-nul"],
        ["demo", "--out-dir", "\x00"],
        ["validate", "--plots", "\x00"],
    ],
)
def test_a_path_with_a_nul_byte_is_a_one_line_error(capsys, argv):
    import os

    if argv[0] == "replay" and len(argv) > 2:
        argv = [
            os.path.join(os.path.dirname(__file__), "..", argv[1]) if i == 1 else a
            for i, a in enumerate(argv)
        ]
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "NUL byte" in err, err
