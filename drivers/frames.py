"""Frame types of the CAN drivers: :class:`CanFrames` (columnar frames) and :class:`LineStats` (skipped lines).

Every CAN source -- the candump reader (:mod:`.candump`), python-can log
formats and live buses (:mod:`.pycan_log`), the telemetry encoder
(:mod:`.can_encode`) -- produces :class:`CanFrames`; the decoder
(:mod:`.can_decode`) consumes them.  Sources count what they had to skip in a
:class:`LineStats`, by kind, with the first line numbers of each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

BAD_KINDS: tuple[str, ...] = (
    "malformed",
    "truncated",
    "bad_hex",
    "bad_dlc",
    "time_backwards",
    "remote",
    "error_frame",
    "corrupt_file",
)
"""Kinds of skipped lines, in report order."""

FIRST_N = 5
"""How many line numbers are kept per kind."""

DEFAULT_MAX_JUMP_S = 10.0
"""A forward step in time larger than this is counted as a jump."""


@dataclass
class LineStats:
    """Counts of skipped lines by kind, with the first line numbers of each (1-based)."""

    counts: dict[str, int] = field(default_factory=dict)
    first: dict[str, list[int]] = field(default_factory=dict)
    jumps: int = 0
    first_jumps: list[int] = field(default_factory=list)
    lines_seen: int = field(default=0, compare=False, repr=False)  # lines in the last buffer parsed

    def add(self, kind: str, line_numbers: np.ndarray | list[int]) -> None:
        """Count ``len(line_numbers)`` lines of ``kind``."""
        n = len(line_numbers)
        if not n:
            return
        self.counts[kind] = self.counts.get(kind, 0) + n
        lst = self.first.setdefault(kind, [])
        if len(lst) < FIRST_N:
            lst.extend(int(x) for x in line_numbers[: FIRST_N - len(lst)])

    def add_jumps(self, line_numbers: np.ndarray) -> None:
        self.jumps += len(line_numbers)
        if len(self.first_jumps) < FIRST_N:
            self.first_jumps.extend(int(x) for x in line_numbers[: FIRST_N - len(self.first_jumps)])

    def merge(self, other: LineStats) -> None:
        for k in other.counts:
            self.add(k, other.first.get(k, []))
            self.counts[k] += other.counts[k] - len(other.first.get(k, []))
        self.add_jumps(np.asarray(other.first_jumps))
        self.jumps += other.jumps - len(other.first_jumps)

    @property
    def total(self) -> int:
        return int(sum(self.counts.values()))

    def describe(self) -> str:
        """The skipped lines in words, most frequent kind first: ``malformed 300 (first at line 1), ...``."""
        return ", ".join(
            f"{k} {n} (first at line {self.first.get(k, ['?'])[0]})"
            for k, n in sorted(self.counts.items(), key=lambda x: -x[1])
        )

    def to_dict(self) -> dict:
        """JSON form: ``{"total": n, "kinds": {kind: {"count", "first_lines"}}, "time_jumps": {...}}``."""
        kinds = {
            k: {"count": self.counts[k], "first_lines": list(self.first.get(k, []))}
            for k in BAD_KINDS + tuple(sorted(set(self.counts) - set(BAD_KINDS)))
            if k in self.counts
        }
        return {
            "total": self.total,
            "kinds": kinds,
            "time_jumps": {"count": self.jumps, "first_lines": list(self.first_jumps)},
        }

    @classmethod
    def from_dict(cls, d: dict) -> LineStats:
        s = cls()
        for k, v in d.get("kinds", {}).items():
            s.counts[k] = int(v["count"])
            s.first[k] = [int(x) for x in v["first_lines"]]
        s.jumps = int(d.get("time_jumps", {}).get("count", 0))
        s.first_jumps = [int(x) for x in d.get("time_jumps", {}).get("first_lines", [])]
        return s


@dataclass
class CanFrames:
    """Parsed frames, columnar.

    Attributes
    ----------
    t : float64 (n,) timestamps (s)
    can_id : uint32 (n,) arbitration id (without flags)
    extended : bool (n,) 29-bit identifier
    dlc : uint8 (n,) number of data bytes
    data : uint8 (n, 8) or (n, 64) when CAN FD frames are present; zero past ``dlc``
    fd : bool (n,) CAN FD frame
    channel : int16 (n,) index into ``channels``
    channels : list of interface names
    line : int64 (n,) 1-based line number in the log
    """

    t: np.ndarray
    can_id: np.ndarray
    extended: np.ndarray
    dlc: np.ndarray
    data: np.ndarray
    fd: np.ndarray
    channel: np.ndarray
    channels: list[str]
    line: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def empty(cls) -> CanFrames:
        return cls(
            np.zeros(0),
            np.zeros(0, np.uint32),
            np.zeros(0, bool),
            np.zeros(0, np.uint8),
            np.zeros((0, 8), np.uint8),
            np.zeros(0, bool),
            np.zeros(0, np.int16),
            [],
            np.zeros(0, np.int64),
        )

    def take(self, idx: np.ndarray) -> CanFrames:
        """Subset by index or boolean mask."""
        return CanFrames(
            self.t[idx],
            self.can_id[idx],
            self.extended[idx],
            self.dlc[idx],
            self.data[idx],
            self.fd[idx],
            self.channel[idx],
            self.channels,
            self.line[idx],
        )

    @classmethod
    def concat(cls, parts: list[CanFrames]) -> CanFrames:
        """Join chunks (channel codes are remapped onto one name list; data padded to one width)."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty()
        names: list[str] = []
        chans = []
        for p in parts:
            remap = np.array(
                [
                    names.index(n) if n in names else (names.append(n) or len(names) - 1)  # type: ignore[func-returns-value]  # append-or idiom
                    for n in p.channels
                ]
                or [0],
                dtype=np.int16,
            )
            chans.append(remap[p.channel])
        w = max(p.data.shape[1] for p in parts)
        data = np.concatenate([np.pad(p.data, ((0, 0), (0, w - p.data.shape[1]))) for p in parts])
        return cls(  # type: ignore[call-arg]  # mypy cannot count the starred generator: 4 arrays
            *(np.concatenate([getattr(p, f) for p in parts]) for f in ("t", "can_id", "extended", "dlc")),  # type: ignore[arg-type]
            data,
            np.concatenate([p.fd for p in parts]),
            np.concatenate(chans),
            names,
            np.concatenate([p.line for p in parts]),
        )


def time_order(t: np.ndarray, ref: float, max_jump_s: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Which frames go back in time (dropped) or jump (kept, counted); the reference after them.

    Sequential rule, per frame, with ``ref`` the latest kept timestamp:
    ``t >= ref`` is kept (a jump if ``t - ref > max_jump_s``); ``ref - t >
    max_jump_s`` is a clock jump backwards (a reset, or the recovery from a
    corrupt timestamp far in the future): kept and counted as a jump; otherwise
    (slightly out of order) the frame is dropped as ``time_backwards``.
    Vectorised with a running maximum unless a backwards jump occurs.
    """
    running = np.maximum.accumulate(np.concatenate([[ref], t]))
    before = running[:-1]
    if not np.any(before - t > max_jump_s):
        back = t < before
        jump = (t - before > max_jump_s) & np.isfinite(before)
        return back, jump, float(running[-1])
    back = np.zeros(len(t), dtype=bool)
    jump = np.zeros(len(t), dtype=bool)
    for i, x in enumerate(t.tolist()):  # exact sequential rule (only with clock jumps backwards)
        if x >= ref:
            jump[i] = x - ref > max_jump_s and ref != -math.inf
            ref = x
        elif ref - x > max_jump_s:
            jump[i] = True
            ref = x
        else:
            back[i] = True
    return back, jump, float(ref)
