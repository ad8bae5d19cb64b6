"""Regression tests of a review of the logs-as-they-come and damaged-gzip work (each was a reproduced bug)."""

from __future__ import annotations

import json
import struct
import zlib

import numpy as np
from cli_run import gbe
from csv_fixtures import I3_SUMMER, drive, i3_bytes, leaf_text, write

from gbe_filters.drivers.csv_log import read_csv_log
from gbe_filters.drivers.logfile import GzipStream, open_log_bytes


def same(a, b) -> bool:
    return len(a) == len(b) and all(
        np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in ("t", "speed_ms", "grade_deg")
    )


def test_a_missing_elevation_does_not_make_the_speed_checks_depend_on_the_chunk_size(tmp_path):
    d = drive(60)
    d.elevation_m[28], d.elevation_m[29], d.elevation_m[30] = 1000.0, 0.0, 990.0  # 0: no GPS fix
    d.speed_kmh[30], d.amps[30] = 0.0, -20.0  # regenerating at a standstill, after a row without elevation
    p = write(tmp_path / "z.csv", leaf_text(d))
    a, ra = read_csv_log(p, "leafspy", chunk_bytes=1 << 20)
    for chunk in (1, 700, 5000):
        b, rb = read_csv_log(p, "leafspy", chunk_bytes=chunk)
        assert same(a, b) and rb.stats.counts == ra.stats.counts, chunk


def test_a_spike_before_rows_without_elevation_does_not_depend_on_the_chunk_size(tmp_path):
    d = drive(80)
    for k in (20, 50):
        d.elevation_m[k] = d.elevation_m[k - 1] + 60
        d.elevation_m[k + 1 : k + 4] = 0
    p = write(tmp_path / "s.csv", leaf_text(d))
    a, ra = read_csv_log(p, "leafspy", chunk_bytes=1 << 20)
    for chunk in (1, 3000):
        b, rb = read_csv_log(p, "leafspy", chunk_bytes=chunk)
        assert same(a, b) and rb.grade.counts == ra.grade.counts, chunk


def _member(data: bytes, fname: bytes = b"") -> bytes:
    hdr = (
        b"\x1f\x8b\x08"
        + bytes([0x08 if fname else 0])
        + b"\0\0\0\0\0\xff"
        + (fname + b"\0" if fname else b"")
    )
    c = zlib.compressobj(6, zlib.DEFLATED, -15)
    return hdr + c.compress(data) + c.flush() + struct.pack("<II", zlib.crc32(data), len(data) & 0xFFFFFFFF)


def test_a_member_ending_one_byte_before_a_piece_boundary_is_not_garbage(tmp_path):
    text1 = b"".join(b"%d,line,%d\n" % (i, i * 7919 % 1000) for i in range(20000))
    m1 = _member(text1)
    m1 = _member(
        text1, b"x" * (GzipStream.PIECE - len(m1) - 2)
    )  # the next member's magic straddles the piece
    assert len(m1) == GzipStream.PIECE - 1
    text2 = b"second member\n" * 100
    p = tmp_path / "cat.gz"
    p.write_bytes(m1 + _member(text2))
    with open_log_bytes(p) as fh:
        assert fh.read() == text1 + text2 and fh.damage is None


def test_a_concatenated_export_with_byte_order_marks_reads_both_parts(tmp_path):
    part = i3_bytes(drive(500, dt=0.1, seed=90), I3_SUMMER)
    bom = b"\xef\xbb\xbf"
    one, _ = read_csv_log(write(tmp_path / "one.csv", bom + part), "tum-i3")
    both, r = read_csv_log(write(tmp_path / "two.csv", bom + part + bom + part), "tum-i3")
    # both parts read whole; the second part's clock starts again: a reset, counted as a time jump at its header
    assert len(one) == 500 and len(both) == 1000 and r.stats.total == 0
    assert r.stats.jumps == 1 and r.stats.first_jumps == [503]


def test_a_resumed_replay_reports_the_logs_before_the_resume(capsys, tmp_path):
    bad = write(tmp_path / "bad.csv", leaf_text(drive(3, seed=91)).split("\r\n")[0] + "\r\n")  # a header only
    good = write(tmp_path / "good.csv", leaf_text(drive(400, seed=92)))
    ck = tmp_path / "ck.json"
    argv = ("replay", bad, good, "--profile", "leafspy", "--checkpoint", ck, "--json", "--quiet")
    code, out, err = gbe(capsys, *argv)
    first = json.loads(out)
    assert code == 2 and first["unusable_logs"]
    code, out, err = gbe(capsys, *argv, "--resume")  # a finished checkpoint: the same report, the same error
    again = json.loads(out)
    assert code == 2 and again["unusable_logs"] == first["unusable_logs"] and "nothing usable" in err
    assert again["logs"] == first["logs"]
