"""The vectorised candump ``-l`` line parser behind :class:`~gbe_filters.drivers.candump.CandumpReader`.

:func:`parse_lines` turns a buffer of whole lines into :class:`~gbe_filters.drivers.frames.CanFrames` with
numpy only: newline and delimiter positions are found once, every field is
gathered into fixed-width byte matrices and decoded with lookup tables, so no
Python code runs per line.  Bad lines are counted by kind (see
:mod:`gbe_filters.drivers.candump` for the format and the kinds).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .frames import BAD_KINDS, DEFAULT_MAX_JUMP_S, CanFrames, LineStats, time_order

MAX_LINE = 512
"""Longer lines are malformed (a CAN FD line is at most ~190 characters)."""

_MAX_STRIP = 4
"""Trailing CR/space characters removed per line; a line of only these (at most 4) is blank and ignored."""

CAN_ERR_FLAG = 0x20000000
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)

_HEX = np.full(256, 255, dtype=np.uint8)
for _i, _c in enumerate(b"0123456789abcdef"):
    _HEX[_c] = _i
for _i, _c in enumerate(b"ABCDEF"):
    _HEX[_c] = 10 + _i
_DIGIT = np.full(256, 255, dtype=np.uint8)
for _i in range(10):
    _DIGIT[48 + _i] = _i
_FD_OK = np.zeros(65, dtype=bool)
_FD_OK[list(FD_LENGTHS)] = True
_POW10F = 10.0 ** np.arange(19)
_POW10U = 10 ** np.arange(19, dtype=np.uint64)

_INT_W = 12  # integer digits of a timestamp (up to 1e12 s)
_FRAC_W = 9  # fractional digits (nanoseconds)


_PAD = 16  # zero bytes before the buffer so that windows may start before it


class _Windows:
    """Fixed-width byte windows of a zero-padded buffer (gathering rows is a cheap memcpy)."""

    def __init__(self, a: np.ndarray) -> None:
        self.buf = np.concatenate([np.zeros(_PAD, np.uint8), a, np.zeros(144, np.uint8)])
        self.w16 = sliding_window_view(self.buf, 16)
        self._w128: np.ndarray | None = None
        self._w32: np.ndarray | None = None

    def rows(self, start: np.ndarray, width: int) -> np.ndarray:
        """Bytes a[start + j], j < width, as an (n, width) matrix (zeros outside the buffer)."""
        start = start + _PAD  # callers keep start within [-_PAD, len(a) + 2]
        if width <= 16:
            return self.w16[start][:, :width]
        if width <= 32:
            if self._w32 is None:
                self._w32 = sliding_window_view(self.buf, 32)
            return self._w32[start][:, :width]
        if self._w128 is None:
            self._w128 = sliding_window_view(self.buf, 128)
        return self._w128[start][:, :width]


def _first_at_or_after(pos: np.ndarray, q: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """For each query q, the first position in sorted ``pos`` >= q, or -1 if none before ``limit``."""
    if len(pos) == 0:
        return np.full(len(q), -1, dtype=np.int64)
    k = np.searchsorted(pos, q)
    r = pos[np.minimum(k, len(pos) - 1)]
    return np.where((k < len(pos)) & (r < limit), r, -1)


def _mask_table(width: int, right: bool) -> np.ndarray:
    """Row k: ``width`` bytes with the first (or last, ``right``) k set to 0xFF."""
    cols = np.arange(width)
    k = np.arange(width + 1)[:, None]
    sel = cols >= width - k if right else cols < k
    return np.where(sel, 0xFF, 0).astype(np.uint8)


_ML16 = _mask_table(16, right=False)
_MR16 = _mask_table(16, right=True)
_MR8 = _mask_table(8, right=True)
_U = np.uint64


def _swar(x: np.ndarray, base: int) -> np.ndarray:
    """Value of 8 digit bytes packed in a little-endian uint64 (byte 0 most significant).

    Three multiply-shift steps combine digit pairs, then pairs of pairs ...
    (SWAR), so there is no per-digit work.
    """
    x = ((x * _U(base * 256 + 1)) >> _U(8)) & _U(0x00FF00FF00FF00FF)
    x = ((x * _U(base * base * 65536 + 1)) >> _U(16)) & _U(0x0000FFFF0000FFFF)
    return (x * _U(base**4 * 2**32 + 1)) >> _U(32)


def _mask_rows(table: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Per-line byte masks ``table[k]``; one broadcast row when every line has the same k."""
    if len(k) and np.all(k == k[0]):
        return table[int(k[0])][None, :]
    return table[k]


def _decimal(rows: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 8|16) byte rows -> value of the masked decimal digits (uint64) and which rows had a non-digit."""
    d = rows - np.uint8(48)
    nondigit = ((d > 9).view(np.uint8) & mask).view(_U)
    v = (d & mask).view(_U)
    if rows.shape[1] == 8:
        return _swar(v[:, 0], 10), nondigit[:, 0] != 0
    value = _swar(v[:, 0], 10) * _U(10**8) + _swar(v[:, 1], 10)
    return value, (nondigit[:, 0] | nondigit[:, 1]) != 0


def _layout_guess(at: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> dict | None:
    """Delimiter positions assuming every line has the first line's layout (the usual log), or None.

    The guess is cheap (a few single-byte gathers); field validation later
    checks every byte, and any line that fails sends the chunk to the general
    path, so the result never depends on the guess.
    """
    p = _PAD
    s0, e0 = int(starts[0]), int(ends[0])
    line0 = at[s0 + p : e0 + p].tobytes()
    c0, d0 = line0.find(b")"), line0.find(b".")
    sp = line0.find(b" ", c0 + 2)
    if c0 < 3 or not 0 < d0 < c0 or sp < 0:
        return None
    il0 = sp - c0 - 2
    if sp + 9 >= MAX_LINE:
        return None
    close, dot = starts + c0, starts + d0
    sp2 = close + 2 + il0
    last = len(at) - 1  # positions past the buffer read the zero padding (then the guess fails)
    clip = int(starts[-1]) + sp + 10 + p > last

    def byte(pos: np.ndarray) -> np.ndarray:
        return at[np.minimum(pos + p, last)] if clip else at[pos + p]

    ok = (
        (byte(close) == 41)
        & (byte(dot) == 46)
        & (byte(close + 1) == 32)
        & (byte(sp2) == 32)
        & (sp2 + 4 < ends)
    )
    short = byte(sp2 + 4) == 35
    hashp = np.where(short, sp2 + 4, sp2 + 9)
    ok &= (short | (byte(hashp) == 35)) & (hashp < ends)
    if not np.all(ok):
        return None
    return {"close": close, "dot": dot, "sp2": sp2, "hashp": hashp, "fend": ends}


def _layout_search(a: np.ndarray, at: np.ndarray, starts: np.ndarray, ends: np.ndarray, mark) -> dict:
    """Delimiter positions of arbitrary lines (searchsorted over all delimiter bytes)."""
    p = _PAD
    close = _first_at_or_after(np.flatnonzero(a == 41), starts, ends)
    mark("malformed", close < 0)
    close = np.where(close < 0, starts, close)
    spaces = np.flatnonzero(a == 32)
    mark("malformed", at[close + 1 + p] != 32)
    sp2 = _first_at_or_after(spaces, close + 2, ends)
    mark("malformed", sp2 < 0)
    sp2 = np.where(sp2 < 0, close + 2, sp2)
    sp3 = _first_at_or_after(spaces, sp2 + 1, ends)
    fend = np.where(sp3 < 0, ends, sp3)
    has_dir = sp3 >= 0
    if np.any(has_dir):  # optional " R" / " T" direction flag after the frame
        dir_ch = at[sp3 + 1 + p] | 0x20
        mark("malformed", has_dir & ((ends - sp3 != 2) | ((dir_ch != ord("r")) & (dir_ch != ord("t")))))
    hashp = _first_at_or_after(np.flatnonzero(a == 35), sp2 + 1, fend)
    mark("malformed", hashp < 0)
    hashp = np.where(hashp < 0, sp2 + 1, hashp)
    dot = _first_at_or_after(np.flatnonzero(a == 46), starts + 1, close)
    dot = np.where(dot < 0, close, dot)
    return {"close": close, "dot": dot, "sp2": sp2, "hashp": hashp, "fend": fend}


def parse_lines(
    buf: bytes | bytearray | memoryview,
    line_offset: int = 0,
    prev_t: float = -math.inf,
    max_jump_s: float = DEFAULT_MAX_JUMP_S,
    stats: LineStats | None = None,
    terminated: bool = True,
) -> tuple[CanFrames, LineStats, float]:
    """Parse complete candump lines.

    Parameters
    ----------
    buf : bytes
        Whole lines; the last one may lack its newline (then, unless
        ``terminated``, it counts as ``truncated`` if it does not parse).
    line_offset : int
        Number of lines before ``buf`` (for line numbers).
    prev_t : float
        Latest timestamp seen before ``buf`` (for the backwards/jump checks).
    max_jump_s : float
        Forward steps larger than this are counted as jumps.
    stats : LineStats, optional
        Accumulator to add the counts to.

    Returns
    -------
    frames, stats, latest timestamp
    """
    stats = LineStats() if stats is None else stats
    a = np.frombuffer(buf, dtype=np.uint8)
    n_bytes = len(a)
    if n_bytes == 0:
        return CanFrames.empty(), stats, prev_t
    win = _Windows(a)
    at = win.buf  # at[pos + _PAD] is a[pos], zero outside
    nl = np.flatnonzero(a == 10)
    unterminated = a[-1] != 10
    stats.lines_seen = len(nl) + int(unterminated)
    ends = (np.concatenate([nl, [n_bytes]]) if unterminated else nl).astype(np.int64)
    starts = np.concatenate([[0], nl + 1])[: len(ends)].astype(np.int64)
    last_start = int(starts[-1])
    for _ in range(_MAX_STRIP):  # strip trailing carriage returns and spaces
        last = at[ends - 1 + _PAD]
        strip = (ends > starts) & ((last == 13) | (last == 32))
        if not np.any(strip):
            break
        ends = ends - strip
    line_no = line_offset + 1 + np.arange(len(starts), dtype=np.int64)
    length = ends - starts
    keep = length > 0  # blank lines are ignored
    if not np.all(keep):
        starts, ends, line_no, length = starts[keep], ends[keep], line_no[keep], length[keep]
    n = len(starts)
    if n == 0:
        return CanFrames.empty(), stats, prev_t
    code = {k: i + 1 for i, k in enumerate(BAD_KINDS)}
    lay = _layout_guess(at, starts, ends)
    while True:
        bad = np.zeros(n, dtype=np.int8)  # 0 = ok, else 1 + index into BAD_KINDS

        def mark(kind: str, cond: np.ndarray, bad=bad) -> None:
            if np.any(cond):
                bad[(bad == 0) & cond] = code[kind]

        mark("malformed", (length > MAX_LINE) | (at[starts + _PAD] != 40))
        guessed = lay is not None
        if lay is None:
            lay = _layout_search(a, at, starts, ends, mark)
        fields = _fields(win, starts, lay, mark)
        if not guessed or not np.any(bad):
            break
        lay = None  # a line did not fit the guessed layout: redo the chunk the general way
    ts, can_id, extended, nbytes, data, is_fd, iface_len, names = fields
    if unterminated and not terminated and starts[-1] == last_start:
        if bad[-1] != 0 and bad[-1] != code["remote"]:
            bad[-1] = code["truncated"]
    ok = np.flatnonzero(bad == 0)
    back, jump, latest = time_order(ts[ok], prev_t, max_jump_s)
    if np.any(back):
        bad[ok[back]] = code["time_backwards"]
    if np.any(jump):
        stats.add_jumps(line_no[ok[jump]])
    if np.any(bad):
        for i, k in enumerate(BAD_KINDS):
            stats.add(k, line_no[bad == i + 1])
        gi = np.flatnonzero(bad == 0)
        ts, can_id, extended, nbytes, data, is_fd = (
            x[gi] for x in (ts, can_id, extended, nbytes, data, is_fd)
        )
        line_no, iface_len = line_no[gi], iface_len[gi]
        names = names if len(names) == 1 else names[gi]
    channels, chan = _channels(names, iface_len)
    frames = CanFrames(ts, can_id, extended, nbytes.astype(np.uint8), data, is_fd, chan, channels, line_no)
    return frames, stats, latest


def _uniform_timestamps(win: _Windows, dot: np.ndarray, n_int: int, n_frac: int, mark) -> np.ndarray:
    """Timestamps that all have ``n_int`` integer and ``n_frac`` fractional digits (the usual log).

    The digits without the dot, right-aligned in 16 bytes, are one SWAR
    number ``int * 10**n_frac + frac``; dividing it once by ``10**n_frac``
    rounds exactly like ``float(text)`` while it is below 2**53.
    """
    n = len(dot)
    raw = win.rows(dot - n_int, 32)[:, np.r_[0:n_int, n_int + 1 : n_int + 1 + n_frac]]
    digits = np.zeros((n, 16), dtype=np.uint8)
    digits[:, 16 - n_int - n_frac :] = raw - np.uint8(48)
    nd = (digits > 9).view(_U)
    mark("malformed", (nd[:, 0] | nd[:, 1]) != 0)
    v = digits.view(_U)
    num = _swar(v[:, 0], 10) * _U(10**8) + _swar(v[:, 1], 10)
    den = float(10**n_frac)
    ts = num.astype(np.float64) / den
    big = num >= _U(2**53)
    if np.any(big):  # beyond exact integers: integer and fraction apart
        scale = _U(10**n_frac)
        ts = np.where(big, (num // scale).astype(np.float64) + (num % scale).astype(np.float64) / den, ts)
    return ts


def _fields(win: _Windows, starts: np.ndarray, lay: dict, mark) -> tuple:
    """Validate and decode every field given the delimiter positions (marks bad lines)."""
    at, p = win.buf, _PAD
    close, dot, sp2, hashp, fend = lay["close"], lay["dot"], lay["sp2"], lay["hashp"], lay["fend"]
    iface_len = sp2 - close - 2
    mark("malformed", (iface_len < 1) | (iface_len > 16))
    iface = win.rows(close + 2, 16)
    ifm = _mask_rows(_ML16, np.clip(iface_len, 0, 16))
    named = iface & ifm
    single = ifm.shape[0] == 1 and bool(np.all(named.view(_U) == named[0].view(_U)))
    if not (single and not np.any(named[0] == 32)):  # one interface name without spaces: nothing to check
        mark("malformed", (((iface == 32).view(np.uint8) & ifm).view(_U) != 0).any(axis=1))
    id_len = hashp - sp2 - 1
    mark("malformed", (id_len != 3) & (id_len != 8))
    # timestamp "(int.frac)": integers, then one division (== float(text))
    int_len = dot - starts - 1
    frac_len = np.clip(close - dot - 1, 0, None)
    mark("malformed", (int_len < 1) | (int_len > _INT_W) | (frac_len > _FRAC_W))
    fl = np.minimum(frac_len, _FRAC_W)
    il = np.clip(int_len, 0, _INT_W)
    i0, f0 = int(il[0]), int(fl[0])
    if 0 < i0 and i0 + f0 <= 16 and np.all(il == i0) and np.all(fl == f0):
        ts = _uniform_timestamps(win, dot, i0, f0, mark)
    else:
        wi = 8 if int(il.max()) <= 8 else 16  # 8 digits cover timestamps below ~3 years
        ip, nd_i = _decimal(win.rows(dot - wi, wi), _mask_rows(_MR8 if wi == 8 else _MR16, il))
        wf = 8 if int(fl.max()) <= 8 else 16
        frw, nd_f = _decimal(win.rows(dot + 1, wf), _mask_rows(_ML16, fl)[:, :wf])
        mark("malformed", nd_i | nd_f)
        frac = frw // _POW10U[wf - fl]
        den = _POW10F[fl]
        num = ip * _POW10U[fl] + frac
        exact = (int_len + fl <= 18) & (num < _U(2**53))  # one correctly rounded division of exact values
        ts = np.where(exact, num.astype(np.float64) / den, ip.astype(np.float64) + frac / den)
    # identifier (3 or 8 hex digits)
    nib = _HEX[win.rows(hashp - 8, 8)]
    idm = _mask_rows(_MR8, np.clip(id_len, 0, 8))
    mark("bad_hex", ((nib == 255).view(np.uint8) & idm).view(_U).ravel() != 0)
    can_id = _swar((nib & idm).view(_U).ravel(), 16).astype(np.uint32)
    extended = id_len == 8
    # data: classical "#hex", FD "##Fhex", remote "#R[dlc]"
    is_fd = (at[hashp + 1 + p] == 35) & (hashp + 1 < fend)
    dstart = np.where(is_fd, hashp + 3, hashp + 1)
    dlen = fend - dstart
    remote = ~is_fd & (dlen >= 1) & ((at[dstart + p] | 0x20) == ord("r"))
    if np.any(remote):
        rdlc = at[dstart + 1 + p] - np.uint8(48)
        mark("bad_dlc", remote & ((dlen > 2) | ((dlen == 2) & (rdlc > 8))))
        mark("remote", remote)
    any_fd = bool(np.any(is_fd))
    if any_fd:
        mark("malformed", is_fd & (dlen < 0))
        mark("bad_hex", is_fd & (_HEX[at[hashp + 2 + p]] == 255))
    mark("truncated", dlen % 2 == 1)
    nbytes = np.clip(dlen, 0, None) // 2
    mark("bad_dlc", (~is_fd & (nbytes > 8)) | (is_fd & ~_FD_OK[np.minimum(nbytes, 64)]) | (nbytes > 64))
    nib = _HEX[win.rows(dstart, 16)]
    dm = _ML16[2 * np.minimum(nbytes, 8)]
    mark("bad_hex", ~is_fd & (((nib == 255).view(np.uint8) & dm).view(_U) != 0).any(axis=1))
    lanes = (nib & dm).view(np.uint16)
    data = (((lanes & 0xF) << 4) | (lanes >> 8)).astype(np.uint8)
    if any_fd:
        fi = np.flatnonzero(is_fd)
        nibf = _HEX[win.rows(dstart[fi], 128)]
        dmf = np.arange(128) < (2 * np.minimum(nbytes[fi], 64))[:, None]
        badf = np.zeros(len(is_fd), dtype=bool)
        badf[fi] = np.any(dmf & (nibf == 255), axis=1)
        mark("bad_hex", badf)
        nibf = np.where(dmf, nibf, 0)
        data = np.pad(data, ((0, 0), (0, 56)))
        data[fi] = (nibf[:, 0::2] << 4) | nibf[:, 1::2]
    mark("error_frame", extended & ((can_id & CAN_ERR_FLAG) != 0))
    can_id &= np.uint32(0x1FFFFFFF)  # as python-can: the 29-bit identifier without flag bits
    return ts, can_id, extended, nbytes, data, is_fd, iface_len, (named if not single else named[:1])


def _channels(names: np.ndarray, length: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Interface names (masked 16-byte rows, or one row if all lines share it) -> (names, code per line)."""
    if len(length) == 0:
        return [], np.zeros(0, dtype=np.int16)
    if len(names) == 1:  # the usual single-bus log
        return [bytes(names[0, : int(length[0])]).decode("utf-8", "replace")], np.zeros(
            len(length), dtype=np.int16
        )
    keys = np.ascontiguousarray(names).view("S16").ravel()
    uniq, inv = np.unique(keys, return_inverse=True)
    return [u.rstrip(b"\0").decode("utf-8", "replace") for u in uniq], inv.astype(np.int16).ravel()
