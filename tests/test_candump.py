"""The vectorised candump reader: exact agreement with python-can, counted bad lines, chunking, resume."""

from __future__ import annotations

import gzip
import io
import math

import can
import numpy as np
import pytest
from can_fixtures import log_text, write_text

from gbe_filters.drivers.candump import CandumpReader, ReaderState, read_candump
from gbe_filters.drivers.candump_parse import parse_lines
from gbe_filters.drivers.frames import CanFrames, LineStats
from gbe_filters.drivers.pycan_log import frames_from_messages, read_log
from gbe_filters.errors import LogError

MIXED = """(1436.000000) vcan0 1DB#0123456789ABCDEF
(1436.100000) vcan0 12345678#DEAD
(1436.200000) can1 123##1001122334455667788990011
(1436.300000) vcan0 123#R
(1436.400000) vcan0 123#00 R
garbage
(1436.500000) vcan0 1DG#00
(1436.600000) vcan0 1DB#001122334455667788
(1436.000000) vcan0 1DB#00
(1450.000000) vcan0 1DB#001
(1460.000000) vcan0 1DB#00
(1460.5) vcan0 7FF#
(1460.6) vcan0 20000080#0000000000000000
(1460.7) vcan0 1DB##10011223344556677889900
(1470.0) vcan0 1DB#0"""


def _python_can(text: str) -> list[can.Message]:
    return list(can.CanutilsLogReader(io.StringIO(text)))


def _assert_same(frames: CanFrames, msgs: list[can.Message]) -> None:
    assert len(frames) == len(msgs)
    for i, m in enumerate(msgs):
        assert frames.t[i] == m.timestamp  # bit-exact, like float(text)
        assert frames.can_id[i] == m.arbitration_id
        assert bool(frames.extended[i]) == m.is_extended_id
        assert bool(frames.fd[i]) == m.is_fd
        assert bytes(frames.data[i, : frames.dlc[i]]) == bytes(m.data)
        assert frames.channels[frames.channel[i]] == m.channel


def test_each_bad_kind_is_counted_with_line_numbers():
    frames, stats, latest = parse_lines(MIXED.encode(), terminated=False)
    kinds = {k: (v["count"], v["first_lines"]) for k, v in stats.to_dict()["kinds"].items()}
    assert kinds == {
        "malformed": (1, [6]),
        "truncated": (2, [10, 15]),
        "bad_hex": (1, [7]),
        "bad_dlc": (2, [8, 14]),
        "time_backwards": (1, [9]),
        "remote": (1, [4]),
        "error_frame": (1, [13]),
    }
    assert stats.jumps == 1 and stats.first_jumps == [11]
    assert list(frames.line) == [1, 2, 3, 5, 11, 12]
    assert frames.data.shape[1] == 64  # CAN FD present
    assert list(frames.dlc) == [8, 2, 12, 1, 1, 0]
    assert frames.channels[frames.channel[2]] == "can1"
    assert latest == 1460.5


def test_good_lines_match_python_can_exactly():
    good = "\n".join(ln for i, ln in enumerate(MIXED.splitlines(), 1) if i in (1, 2, 3, 5, 11, 12)) + "\n"
    frames, stats, _ = parse_lines(good.encode())
    assert stats.total == 0
    _assert_same(frames, _python_can(good))


def test_synthetic_log_matches_python_can_and_epoch_timestamps_are_exact():
    text = log_text(duration_s=30.0, dt=0.02)
    frames, stats, _ = parse_lines(text.encode())
    assert stats.total == 0 and len(frames) > 1000
    _assert_same(frames, _python_can(text))


def test_timestamp_widths_and_precision_vary():
    lines = [
        "(0.5) a 001#",
        "(12.25) a 001#",
        "(123456789.123456789) a 001#",
        "(999999999999.000001) can0 001#01",
        "(1000000000000.0) can0 001#01",
    ]
    frames, stats, _ = parse_lines(("\n".join(lines) + "\n").encode())
    assert list(frames.t) == [0.5, 12.25, 123456789.123456789, 999999999999.000001]
    assert stats.counts == {"malformed": 1}  # 13 integer digits


def test_chunking_does_not_change_anything(tmp_path):
    text = log_text(duration_s=20.0)
    lines = text.splitlines(keepends=True)
    lines[100] = "(1700000000.5) vcan0 1G0#00\n"  # one bad line
    p = write_text(tmp_path / "a.log", "".join(lines))
    whole, st_whole = read_candump(p)
    for chunk in (1024, 4099, 10000):
        r = CandumpReader(p, chunk_bytes=chunk)
        parts = list(r)
        assert len(parts) > 1
        got = CanFrames.concat(parts)
        assert np.array_equal(got.t, whole.t) and np.array_equal(got.data, whole.data)
        assert np.array_equal(got.line, whole.line)
        assert r.stats.to_dict() == st_whole.to_dict()
        assert r.state.lines == len(lines)


def test_gzip_and_plain_give_the_same_frames(tmp_path):
    text = log_text(duration_s=10.0)
    a, _ = read_candump(write_text(tmp_path / "a.log", text))
    b, _ = read_candump(write_text(tmp_path / "a.log.gz", text))
    assert np.array_equal(a.t, b.t) and np.array_equal(a.data, b.data) and np.array_equal(a.can_id, b.can_id)


def test_crlf_and_blank_lines():
    frames, stats, _ = parse_lines(b"(1.0) vcan0 001#01\r\n\r\n\n(2.0) vcan0 002#02\r\n")
    assert list(frames.can_id) == [1, 2] and list(frames.line) == [1, 4] and stats.total == 0


def test_truncated_gzip_keeps_what_was_read(tmp_path):
    text = log_text(duration_s=60.0)
    gz = gzip.compress(text.encode())
    p = tmp_path / "cut.log.gz"
    p.write_bytes(gz[: len(gz) // 2])
    frames, stats = read_candump(p, chunk_bytes=4096)
    assert 0 < len(frames) < text.count("\n")
    assert stats.counts.get("corrupt_file") == 1


def test_huge_line_without_newline_is_one_malformed_line(tmp_path):
    text = "(1.0) vcan0 001#01\n" + "A" * 3_000_000 + "\n(2.0) vcan0 002#02\n"
    p = write_text(tmp_path / "huge.log", text)
    frames, stats = read_candump(p, chunk_bytes=65536)
    assert list(frames.can_id) == [1, 2]
    assert stats.counts == {"malformed": 1} and stats.first["malformed"] == [2]
    assert list(frames.line) == [1, 3]


def test_resume_from_reader_state_equals_the_rest(tmp_path):
    text = log_text(duration_s=20.0)
    p = write_text(tmp_path / "r.log.gz", text)
    whole, _ = read_candump(p)
    r = CandumpReader(p, chunk_bytes=8192)
    it = iter(r)
    first = [next(it), next(it)]
    state = ReaderState.from_dict(r.state.to_dict())
    rest = CanFrames.concat(list(CandumpReader(p, chunk_bytes=5000, state=state)))
    got = CanFrames.concat(first + [rest])
    assert np.array_equal(got.t, whole.t) and np.array_equal(got.line, whole.line)


def test_missing_and_directory_paths_raise_log_error(tmp_path):
    with pytest.raises(LogError, match="no such file"):
        read_candump(tmp_path / "nope.log")
    with pytest.raises(LogError, match="directory"):
        read_candump(tmp_path)


def test_other_formats_go_through_python_can(tmp_path):
    msgs = [
        can.Message(timestamp=10.0 + i * 0.01, arbitration_id=0x110 + (i % 3), data=bytes([i % 256] * 8))
        for i in range(50)
    ]
    path = tmp_path / "x.asc"
    with can.ASCWriter(str(path)) as w:
        for m in msgs:
            w.on_message_received(m)
    frames, stats = read_log(path)
    assert len(frames) == 50 and stats.total == 0
    assert list(frames.can_id[:3]) == [0x110, 0x111, 0x112]
    assert bytes(frames.data[7]) == bytes([7] * 8)
    with pytest.raises(LogError):
        read_log(tmp_path / "missing.blf")


def test_frames_from_messages_counts_error_remote_and_backwards():
    msgs = [
        can.Message(timestamp=1.0, arbitration_id=1, data=b"\x01"),
        can.Message(timestamp=2.0, is_error_frame=True),
        can.Message(timestamp=3.0, arbitration_id=2, is_remote_frame=True, dlc=2),
        can.Message(timestamp=0.5, arbitration_id=3, data=b""),
    ]
    frames, stats, latest = frames_from_messages(msgs)
    assert latest == 1.0
    assert len(frames) == 1 and stats.counts == {"error_frame": 1, "remote": 1, "time_backwards": 1}


def test_empty_and_whitespace_inputs():
    for buf in (b"", b"\n", b"\n\n\r\n"):
        frames, stats, latest = parse_lines(buf)
        assert len(frames) == 0 and stats.total == 0 and latest == -math.inf


def test_prefetching_reader_gives_the_same_chunks_and_state(tmp_path):
    text = log_text(duration_s=30.0)
    p = write_text(tmp_path / "p.log.gz", text + "(1.0) vcan0 bad\n")
    a = CandumpReader(p, chunk_bytes=4096)
    b = CandumpReader(p, chunk_bytes=4096, prefetch=True)
    pa, pb = list(a), list(b)
    assert len(pa) == len(pb) > 3
    for x, y in zip(pa, pb):
        assert np.array_equal(x.t, y.t) and np.array_equal(x.data, y.data)
    assert a.state == b.state and a.stats.to_dict() == b.stats.to_dict()
    it = iter(CandumpReader(p, chunk_bytes=4096, prefetch=True))
    next(it)
    it.close()  # stopping early ends the background thread


def test_clock_jump_backwards_is_kept_and_counted_a_small_step_back_dropped():
    buf = (
        b"(1000.0) vcan0 001#01\n(1000.5) vcan0 001#02\n(99999.0) vcan0 001#03\n(1001.0) vcan0 001#04\n"
        b"(1000.9) vcan0 001#05\n(1001.1) vcan0 001#06\n(5.0) vcan0 001#07\n(5.1) vcan0 001#08\n"
    )
    frames, stats, latest = parse_lines(buf)
    assert [int(d[0]) for d in frames.data] == [1, 2, 3, 4, 6, 7, 8]
    assert stats.counts == {"time_backwards": 1} and stats.first_jumps == [3, 4, 7]
    assert latest == 5.1
    # the same rule chunk by chunk
    cut = len(b"".join(buf.splitlines(keepends=True)[:3]))
    a, s1, la = parse_lines(buf[:cut])
    b, _, lb = parse_lines(buf[cut:], line_offset=3, prev_t=la, stats=s1)
    assert list(CanFrames.concat([a, b]).line) == list(frames.line) and lb == latest


def test_resume_after_each_chunk_around_a_huge_line_equals_the_whole_read(tmp_path):
    # the state yielded with a chunk must be a line boundary even when an over-long line starts in it
    text = "(1.0) vcan0 001#01\n" + "A" * 10_000 + "(1.5) vcan0 003#03\n(2.0) vcan0 002#02\n"
    p = write_text(tmp_path / "huge.log", text)
    whole, wstats = read_candump(p, chunk_bytes=4096)
    r = CandumpReader(p, chunk_bytes=4096)
    first = []
    for chunk in r:
        first.append(chunk)
        state = ReaderState.from_dict(r.state.to_dict())
        rest = CandumpReader(p, chunk_bytes=4096, state=state, stats=LineStats.from_dict(r.stats.to_dict()))
        got = CanFrames.concat(first + list(rest))
        assert list(got.can_id) == [1, 2] and list(got.line) == [1, 3]
        assert rest.stats.counts == wstats.counts == {"malformed": 1}


@pytest.mark.parametrize("bad", [None, 3, ["a.log"]])
def test_read_log_names_a_path_that_is_not_one(bad):
    with pytest.raises(LogError, match="a CAN log is a file path"):
        read_log(bad)
