"""``--profile auto``: which bundled CSV profile a time-series log is, from its first line.

A header line is scored against each bundled CSV profile (:data:`~.csv_profile.BUNDLED_CSV_PROFILES`):
split by the profile's delimiter and encoding, the number of the profile's column names it has; it
*matches* when it names every required field's columns. A file without a header matches a profile
whose columns are by index when its first row has a field count the profile accepts and numbers
where the profile reads them. E.g. a TUM i3 trip starts::

    Time [s];Velocity [km/h];Elevation [m];Throttle [%];Motor Torque [Nm];...

and is ``tum-i3``; a LeafSpy log (with or without its ``Date/Time,Lat,Long,Elv,...`` header) is
``leafspy``.  :func:`detect_csv_profile` returns the best match, or raises a one-line
:class:`~gbe_filters.errors.ProfileError` naming the closest profile and what it lacks.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass

from gbe_filters.errors import LogError, ProfileError

from .csv_profile import BUNDLED_CSV_PROFILES, REQUIRED, CsvProfile, load_csv_profile
from .logfile import open_log_bytes

logger = logging.getLogger(__name__)

FIRST_BYTES = 1 << 16
"""How much of a file is read to find its first line."""


@dataclass(frozen=True)
class Match:
    """How a file's first line fits one profile."""

    profile: str
    matched: bool
    score: int  # column names found (header) or numeric index columns (no header)
    lacking: tuple[str, ...]  # what a header lacks for a required field (empty when it matches)


def first_line(path: str | os.PathLike) -> bytes:
    """The first non-blank line of a log (plain or gzip), without its line end; b"" for an empty file."""
    try:
        with open_log_bytes(path) as fh:
            data = fh.read(FIRST_BYTES)
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    for raw in data.split(b"\n"):
        line = raw.rstrip(b"\r")
        if line.strip():
            return line
    return b""


def _score(line: bytes, prof: CsvProfile) -> Match:
    try:
        text = line.decode(prof.format.encoding)
    except UnicodeDecodeError:
        return Match(prof.name, False, 0, ("text in its encoding",))
    fields = [f.strip().strip(prof.format.quotechar) for f in text.split(prof.format.delimiter)]
    names = set(fields)
    specs = [(f, s) for f, ss in prof.columns.items() for s in ss]
    named = [(f, s) for f, s in specs if any(n in names for r in s.refs for n in r.names)]
    lacking = tuple(
        f"{s.label} ({'/'.join(n for r in s.refs for n in r.names)})"
        for f, s in specs
        if f in REQUIRED and not s.optional and (f, s) not in named
    )
    if named:
        return Match(prof.name, not lacking, len(named), lacking)
    # no header: the index columns must hold numbers (time formats aside) in a row of an accepted width
    by_index = [s for _, s in specs if all(r.index is not None for r in s.refs)]
    if not by_index or prof.format.header == "yes":
        return Match(prof.name, False, 0, lacking)
    numeric = 0
    for s in by_index:
        idx = [int(r.index or 0) for r in s.refs]  # every ref has an index here
        try:
            if s.time_format is None:
                for i in idx:
                    float(fields[i])
            numeric += 1
        except (ValueError, IndexError):
            pass
    need = max(int(r.index or 0) for s in by_index for r in s.refs) + 1
    ok = len(fields) >= need and numeric == len(by_index)
    return Match(prof.name, ok, numeric, () if ok else (f"a header, or rows of {need}+ numeric fields",))


def score_csv_profiles(path: str | os.PathLike) -> list[Match]:
    """Every bundled CSV profile's :class:`Match` for the file, best first."""
    line = first_line(path)
    out = [_score(line, load_csv_profile(n)) for n in BUNDLED_CSV_PROFILES]
    return sorted(out, key=lambda m: (not m.matched, -m.score))


def detect_csv_profile(path: str | os.PathLike) -> str:
    """The bundled CSV profile of a log (module docstring); ProfileError naming the closest one otherwise."""
    ranked = score_csv_profiles(path)
    best = ranked[0]
    if best.matched:
        logger.info("%s: profile %s (auto)", path, best.profile)
        return best.profile
    if not first_line(path):
        raise ProfileError(f"{path}: empty file: no profile to choose (give --profile)")
    why = "; ".join(best.lacking) or "no column it reads"
    raise ProfileError(
        f"{path}: matches no bundled CSV profile ({', '.join(BUNDLED_CSV_PROFILES)}); closest {best.profile}, "
        f"which needs {why} (give --profile NAME or a .toml)"
    )


_CANDUMP = re.compile(rb"^\s*\(\d+(\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]+#")
"""A candump -l line: ``(1600000000.000000) can0 123#DEADBEEF``."""


def looks_like_can_log(path: str | os.PathLike) -> bool:
    """A candump -l log or a python-can format (by its first line or its suffix), not a time-series CSV."""
    from .pycan_log import PYTHON_CAN_SUFFIXES

    name = os.fspath(path).lower().removesuffix(".gz")
    try:
        line = first_line(path)
    except LogError:
        return False
    if _CANDUMP.match(line):
        return True
    if name.endswith(".csv"):  # python-can's CSV: timestamp,arbitration_id,extended,remote,error,dlc,data
        return line.replace(b" ", b"").lower().startswith(b"timestamp,arbitration_id")
    return name.endswith(PYTHON_CAN_SUFFIXES)


def closest_csv_profile(path: str | os.PathLike, other_than: str | None = None) -> str | None:
    """The bundled CSV profile the file matches best (another than ``other_than``), or None."""
    try:
        ranked = [m for m in score_csv_profiles(path) if m.profile != other_than]
    except (LogError, ProfileError):
        return None
    return ranked[0].profile if ranked and ranked[0].matched else None
