"""Origin-destination files for ``gbe route --od``: one trip per row of a CSV file.

A header names the columns (any order, case-insensitive); each trip end is
given by exactly one of an edge id, network x/y (m) or WGS84 lon/lat::

    id,from,to,from_lon,from_lat,to_lon,to_lat,time_budget_s,depart_s
    home-work,-7990940#3,4747575#1,,,,,,
    shop,,,10.4722,52.3052,10.5168,52.3099,900,

Columns: ``id`` (optional; default the row number, unique), ``from`` / ``to``
(edge ids), ``from_x``, ``from_y``, ``to_x``, ``to_y``, ``from_lon``,
``from_lat``, ``to_lon``, ``to_lat``, and optionally ``time_budget_s`` and
``depart_s`` (empty: the command's ``--time-budget`` / ``--depart``).  Empty
lines and lines starting with ``#`` are skipped, and so are trailing empty fields (a
spreadsheet's trailing commas).  An unknown column, a cell that is not a
number, an end given twice or not at all, a repeated id or one SUMO would
refuse in a route file (spaces, control characters, ``|\\'";,<>&``) is
refused with the line number, before any route is searched.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass

from gbe_filters.errors import InputError
from gbe_filters.files.fileio import read_limited

MAX_OD_ROWS = 100_000
"""Most trips one file may hold."""

_END_COLUMNS = {
    "from": (("from",), ("from_x", "from_y"), ("from_lon", "from_lat")),
    "to": (("to",), ("to_x", "to_y"), ("to_lon", "to_lat")),
}
COLUMNS = ("id", *(c for ways in _END_COLUMNS.values() for w in ways for c in w), "time_budget_s", "depart_s")


@dataclass(frozen=True)
class OdRow:
    """One trip: its id, each end as ``("edge", id)``, ``("xy", (x, y))`` or ``("lonlat", (lon, lat))``."""

    id: str
    line: int
    origin: tuple[str, object]
    destination: tuple[str, object]
    time_budget_s: float | None = None
    depart_s: float | None = None


def _number(path: str, line: int, col: str, text: str, lo: float, hi: float) -> float:
    try:
        x = float(text)
    except ValueError:
        raise InputError(f"{path}:{line}: {col} is not a number: {text[:40]!r}") from None
    if not (math.isfinite(x) and lo <= x <= hi):
        raise InputError(
            f"{path}:{line}: {col} must be a finite number in [{lo:g}, {hi:g}], got {text[:40]!r}"
        )
    return x + 0.0


def _end(path: str, line: int, row: dict[str, str], which: str) -> tuple[str, object]:
    given = []
    for ways in _END_COLUMNS[which]:
        cells = [row.get(c, "").strip() for c in ways]
        if any(cells):
            if not all(cells):
                missing = next(c for c, v in zip(ways, cells, strict=True) if not v)
                raise InputError(f"{path}:{line}: {missing} is empty (give {' and '.join(ways)} together)")
            given.append((ways, cells))
    if len(given) != 1:
        names = " or ".join("/".join(w) for w in _END_COLUMNS[which])
        what = "no" if not given else "more than one"
        raise InputError(f"{path}:{line}: {what} '{which}' end given (give exactly one of {names})")
    ways, cells = given[0]
    if len(ways) == 1:
        return "edge", cells[0]
    kind = "lonlat" if ways[0].endswith("_lon") else "xy"
    lim = (180.0, 90.0) if kind == "lonlat" else (1e9, 1e9)
    a = _number(path, line, ways[0], cells[0], -lim[0], lim[0])
    b = _number(path, line, ways[1], cells[1], -lim[1], lim[1])
    return kind, (a, b)


def _check_id(p: str, line: int, rid: str) -> str:
    """An id SUMO takes (it becomes ``<id>.<route>`` in ``--rou`` files), else InputError with the line."""
    from gbe_filters.router.rou import bad_id_chars

    bad = bad_id_chars(rid)
    if bad:
        raise InputError(
            f"{p}:{line}: id {rid[:40]!r} holds {', '.join(repr(c) for c in bad)} "
            "(SUMO ids allow no spaces, control characters or any of |\\'\";,<>&)"
        )
    if len(rid) > 200:
        raise InputError(f"{p}:{line}: id longer than 200 characters")
    return rid


def read_od(path: str | os.PathLike) -> list[OdRow]:
    """The trips of an OD file (see the module docstring); :class:`~gbe_filters.errors.InputError` on a bad one."""
    p = os.fspath(path).encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    raw = read_limited(path, "OD file", InputError, max_bytes=64 << 20)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    header: list[str] | None = None
    rows: list[OdRow] = []
    ids: set[str] = set()
    hline = 0
    try:
        for cells in reader:
            line = reader.line_num
            if not any(c.strip() for c in cells) or cells[0].lstrip().startswith("#"):
                continue  # blank lines and comments
            if header is None:
                header, hline = _header(p, line, cells), line
                continue
            while len(cells) > len(header) and not cells[-1].strip():
                cells = cells[:-1]  # trailing empty fields (a spreadsheet's trailing commas)
            if len(cells) > len(header):
                raise InputError(f"{p}:{line}: {len(cells)} fields, the header has {len(header)}")
            row = dict(zip(header, cells, strict=False))
            rid = _check_id(p, line, row.get("id", "").strip() or str(len(rows) + 1))
            if rid in ids:
                raise InputError(f"{p}:{line}: id {rid!r} given twice")
            ids.add(rid)
            tb, dep = row.get("time_budget_s", "").strip(), row.get("depart_s", "").strip()
            rows.append(
                OdRow(
                    rid,
                    line,
                    _end(p, line, row, "from"),
                    _end(p, line, row, "to"),
                    _number(p, line, "time_budget_s", tb, 1e-3, 1e7) if tb else None,
                    _number(p, line, "depart_s", dep, 0.0, 7 * 86400.0) if dep else None,
                )
            )
            if len(rows) > MAX_OD_ROWS:
                raise InputError(f"{p}: more than {MAX_OD_ROWS} trips (split the file)")
    except csv.Error as exc:
        raise InputError(f"{p}:{reader.line_num}: {exc}") from None
    if header is None:
        raise InputError(f"{p}: no header line (expected columns such as id,from,to)")
    if not rows:
        raise InputError(f"{p}:{hline}: a header but no trips")
    return rows


def _header(p: str, line: int, cells: list[str]) -> list[str]:
    header = [h.strip().lower() for h in cells]
    while header and not header[-1]:
        header.pop()  # trailing commas
    unknown = [h for h in header if h not in COLUMNS]
    if unknown:
        raise InputError(f"{p}:{line}: unknown column {unknown[0][:40]!r} (columns: {', '.join(COLUMNS)})")
    if len(set(header)) != len(header):
        dup = next(h for h in header if header.count(h) > 1)
        raise InputError(f"{p}:{line}: column {dup!r} given twice")
    return header
