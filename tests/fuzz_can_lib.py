"""Mutation fuzzing of candump lines, shared by tests/test_fuzz_can.py and scripts/fuzz_can.py.

:func:`mutate_lines` makes vectorised mutations of valid candump lines (one
kind per line); :func:`check_buffer` parses a buffer whole and chunked and
checks the invariants: every non-blank line is either a frame or a counted
skip, chunking changes nothing, and accepted frames agree with python-can.
"""

from __future__ import annotations

import io

import numpy as np

from gbe_filters.drivers.candump import CandumpReader
from gbe_filters.drivers.candump_parse import parse_lines
from gbe_filters.drivers.frames import DEFAULT_MAX_JUMP_S, CanFrames

MUTATIONS = (
    "byte_flip",
    "random_byte",
    "delete",
    "insert_bytes",
    "truncate",
    "duplicate_char",
    "invalid_utf8",
    "swap_fields",
    "huge_line",
    "random_line",
    "keep",
)


def base_lines(valid: list[bytes], n: int, rng: np.random.Generator, t0: float = 1000.0) -> list[bytes]:
    """``n`` valid lines (random picks) re-timestamped 1 ms apart, in order."""
    picks = rng.integers(0, len(valid), n)
    bodies = [valid[i].split(b" ", 1)[1] for i in picks]
    return [b"(%.6f) %s" % (t0 + 1e-3 * i, body) for i, body in enumerate(bodies)]


_PIECES = (
    b"(",
    b")",
    b" ",
    b"#",
    b"##",
    b".",
    b"R",
    b"T",
    b"\r",
    b"vcan0",
    b"can1",
    b"0",
    b"9",
    b"F",
    b"f",
    b"G",
    b"123",
    b"12345678",
    b"0011223344556677",
    b"\xff",
    b"\t",
    b"-",
    b"e5",
)


def structured_lines(rng: np.random.Generator, n: int) -> list[bytes]:
    """Random lines built from candump's own delimiters and fields (hits the parser's layout paths)."""
    out = []
    for _ in range(n):
        k = int(rng.integers(0, 14))
        out.append(
            b"".join(_PIECES[int(i)] * int(rng.integers(1, 4)) for i in rng.integers(0, len(_PIECES), k))
        )
    return out


def is_blank(line: bytes) -> bool:
    """The reader's rule: at most 4 characters, all CR or space."""
    return len(line) <= 4 and not line.strip(b"\r ")


def mutate_lines(
    lines: list[bytes], rng: np.random.Generator, kinds: tuple[str, ...] = MUTATIONS
) -> tuple[list[bytes], dict[str, int]]:
    """One random mutation per line (``keep`` leaves it); returns the lines and the count per kind."""
    n = len(lines)
    pick = rng.integers(0, len(kinds), n)
    counts = {k: int(np.count_nonzero(pick == i)) for i, k in enumerate(kinds)}
    out = []
    r = rng.random((n, 4))
    for i, line in enumerate(lines):
        kind = kinds[pick[i]]
        b = bytearray(line)
        L = max(len(b), 1)
        pos = int(r[i, 0] * L)
        if kind == "byte_flip" and b:
            b[pos % len(b)] ^= 1 << int(r[i, 1] * 8)
        elif kind == "random_byte" and b:
            b[pos % len(b)] = int(r[i, 1] * 256)
        elif kind == "delete":
            del b[pos : pos + 1 + int(r[i, 1] * 6)]
        elif kind == "insert_bytes":
            b[pos:pos] = rng.integers(0, 256, 1 + int(r[i, 1] * 5), dtype=np.uint8).tobytes()
        elif kind == "truncate":
            b = b[:pos]
        elif kind == "duplicate_char" and b:
            b[pos:pos] = b[pos % len(b) : pos % len(b) + 1] * (1 + int(r[i, 1] * 30))
        elif kind == "invalid_utf8":
            b[pos:pos] = bytes([0xFF, 0xC3, 0x28, 0xED, 0xA0, 0x80][: 1 + int(r[i, 1] * 6)])
        elif kind == "swap_fields":
            parts = bytes(b).split(b" ")
            rng.shuffle(parts)
            b = bytearray(b" ".join(parts))
        elif kind == "huge_line":
            b = b + b"A" * (600 + int(r[i, 1] * 3000))
        elif kind == "random_line":
            b = bytearray(rng.integers(0, 256, int(r[i, 1] * 80), dtype=np.uint8).tobytes())
        out.append(bytes(b).replace(b"\n", b"_"))
    return out, counts


def check_buffer(
    buf: bytes,
    chunk_bytes: int,
    tmp_path,
    python_can_sample: int = 500,
    rng: np.random.Generator | None = None,
) -> dict[str, int]:
    """Parse ``buf`` whole and chunked; assert the invariants; return the outcome counts."""
    lines = buf.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    nonblank = sum(not is_blank(ln) for ln in lines)
    frames, stats, _ = parse_lines(buf, terminated=False)
    assert len(frames) + stats.total == nonblank, (len(frames), stats.to_dict(), nonblank)
    assert len(np.unique(frames.line)) == len(frames)
    step = np.diff(frames.t)
    assert np.all((step >= 0) | (step < -DEFAULT_MAX_JUMP_S))  # only clock jumps go back (counted)
    assert frames.data.shape[1] in (8, 64) and np.all(frames.dlc <= frames.data.shape[1])
    p = tmp_path / "fuzz.log"
    p.write_bytes(buf)
    reader = CandumpReader(p, chunk_bytes=chunk_bytes)
    got = CanFrames.concat(list(reader))
    assert np.array_equal(got.t, frames.t) and np.array_equal(got.line, frames.line)
    assert np.array_equal(got.data[:, : frames.data.shape[1]], frames.data[:, : got.data.shape[1]])
    assert reader.stats.counts == stats.counts
    if python_can_sample and len(frames):
        import can

        rng = rng or np.random.default_rng(0)

        def comparable(k: int) -> bool:  # python-can reads FD flags as decimal and splits on any whitespace
            raw = lines[int(frames.line[k]) - 1]
            return not frames.fd[k] and raw.isascii() and len(raw.decode().split()) == len(raw.split(b" "))

        pool = [k for k in rng.permutation(len(frames))[: 4 * python_can_sample] if comparable(int(k))]
        for k in pool[:python_can_sample]:
            text = lines[int(frames.line[k]) - 1].decode("ascii")
            (m,) = list(can.CanutilsLogReader(io.StringIO(text + "\n")))
            assert m.timestamp == frames.t[k] and m.arbitration_id == frames.can_id[k], text
            assert bytes(m.data) == bytes(frames.data[k, : frames.dlc[k]]), text
    out = dict(stats.counts)
    out["parsed"] = len(frames)
    return out
