"""Damaged gzip logs keep their good data (issue 26): trailing garbage, a cut-off end or one corrupt block
give every frame/row before the damage -- as ``gzip -d`` recovers them -- whatever the chunk size."""

from __future__ import annotations

import gzip
import json
import zlib

import pytest
from can_fixtures import write_log
from cli_run import gbe
from csv_fixtures import I3_SUMMER, drive, i3_bytes

from gbe_filters.drivers.logfile import GzipStream, open_log_bytes


def zcat(data: bytes) -> bytes:
    """What gzip -d recovers: the content up to the damage."""
    d, out = zlib.decompressobj(16 + zlib.MAX_WBITS), bytearray()
    for i in range(len(data)):
        try:
            out += d.decompress(data[i : i + 1])
        except zlib.error:
            break
        if d.eof:
            break
    return bytes(out)


def damaged(raw: bytes) -> dict[str, bytes]:
    gz = gzip.compress(raw, 6)
    mid = len(gz) // 2
    return {
        "trailing garbage": gz + b"this is not gzip" * 10,
        "cut off": gz[: int(len(gz) * 0.7)],
        "corrupt block": gz[:mid] + bytes(b ^ 0x5A for b in gz[mid : mid + 40]) + gz[mid + 40 :],
    }


@pytest.fixture(scope="module")
def candump(tmp_path_factory):
    return write_log(tmp_path_factory.mktemp("c") / "d.log", duration_s=300.0).read_bytes()


def test_the_stream_gives_every_byte_before_the_damage(tmp_path, candump):
    for name, data in damaged(candump).items():
        p = tmp_path / "x.gz"
        p.write_bytes(data)
        want = candump if name == "trailing garbage" else zcat(data)
        assert len(want) > len(candump) // 3, name
        for n in (1, 4096, 1 << 20):
            got, stream = bytearray(), open_log_bytes(p)
            assert isinstance(stream, GzipStream)
            with pytest.raises(OSError, match="garbage|cut off|damaged"):
                while True:
                    piece = stream.read(n)
                    if not piece:
                        break
                    got += piece
                raise AssertionError("no damage reported")
            assert bytes(got) == want, (name, n)
    two = gzip.compress(candump[:1000]) + gzip.compress(candump[1000:]) + b"\x00" * 512  # members, padding
    p = tmp_path / "m.gz"
    p.write_bytes(two)
    assert open_log_bytes(p).read() == candump


@pytest.mark.parametrize("kind", ["trailing garbage", "cut off", "corrupt block"])
def test_replay_of_a_damaged_candump_keeps_the_frames_before_it(capsys, tmp_path, candump, kind):
    p, plain = tmp_path / "d.log.gz", tmp_path / "recovered.log"
    p.write_bytes(damaged(candump)[kind])
    plain.write_bytes(candump if kind == "trailing garbage" else zcat(p.read_bytes()))  # what gzip -d gives
    code, out, _ = gbe(capsys, "replay", plain, "--profile", "gbe-sim", "--json", "--quiet")
    want = json.loads(out)["frames"]
    assert want > candump.count(b"\n") // 3
    for chunk in ("4096", "1048576"):
        argv = ("replay", p, "--profile", "gbe-sim", "--json", "--quiet", "--chunk-bytes", chunk)
        code, out, err = gbe(capsys, *argv)
        s = json.loads(out)
        assert code == 0 and s["bad_lines"]["kinds"]["corrupt_file"]["count"] == 1, err
        assert s["frames"] == want, (
            kind,
            chunk,
        )  # every frame gzip -d recovers (a damaged block's garbage counted)


def test_a_damaged_csv_gz_keeps_its_rows(tmp_path):
    from gbe_filters.drivers.csv_log import read_csv_log

    raw = i3_bytes(drive(3000, dt=0.1, seed=80), I3_SUMMER)
    for kind, data in damaged(raw).items():
        p, plain = tmp_path / "t.csv.gz", tmp_path / "recovered.csv"
        p.write_bytes(data)
        plain.write_bytes(raw if kind == "trailing garbage" else zcat(data))
        want, _ = read_csv_log(plain, "tum-i3")
        assert len(want) > 1000
        for chunk in (4096, 1 << 20):
            tel, r = read_csv_log(p, "tum-i3", chunk_bytes=chunk)
            assert r.stats.counts["corrupt_file"] == 1 and len(tel) == len(want), (kind, chunk)


def test_a_decompression_bomb_is_read_no_further_than_the_ratio_allows(tmp_path, candump):
    """2 MB of gzipped blank lines inflate to 2 GB: the stream stops once the ratio passes MAX_RATIO."""
    co = zlib.compressobj(9, zlib.DEFLATED, 31)
    p = tmp_path / "bomb.log.gz"
    with open(p, "wb") as fh:
        for _ in range(60):
            fh.write(co.compress(b"\n" * (10 << 20)))
        fh.write(co.flush())
    stream, n = open_log_bytes(p), 0
    with pytest.raises(OSError, match="decompression bomb"):
        while piece := stream.read(1 << 20):
            n += len(piece)
    assert (
        GzipStream.RATIO_AFTER <= n <= GzipStream.RATIO_AFTER + 64 * GzipStream.PIECE * GzipStream.MAX_RATIO
    )
    ok = tmp_path / "ok.gz"  # a long real log (about 8 times smaller compressed) is read whole
    big = candump * (2 * GzipStream.RATIO_AFTER // len(candump))
    ok.write_bytes(gzip.compress(big))
    assert open_log_bytes(ok).read() == big
