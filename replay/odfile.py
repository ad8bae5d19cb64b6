"""Origin-destination files for ``gbe route --od``: one trip per row of a CSV file.

A header names the columns (any order, case-insensitive); each trip end is
given by exactly one of an edge id, network x/y (m) or WGS84 lon/lat::

    id,from,to,from_lon,from_lat,to_lon,to_lat,time_budget_s,depart_s
    home-work,-29718951#3,4611715#1,,,,,,
    shop,,,10.5201,52.2633,10.5512,52.2790,900,

Columns: ``id`` (optional; default the row number, unique), ``from`` / ``to``
(edge ids), ``from_x``, ``from_y``, ``to_x``, ``to_y``, ``from_lon``,
``from_lat``, ``to_lon``, ``to_lat``, and optionally ``time_budget_s`` and
``depart_s`` (empty: the command's ``--time-budget`` / ``--depart``).  Empty
lines and lines starting with ``#`` are skipped.  An unknown column, a cell
that is not a number, an end given twice or not at all, or a repeated id is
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


def read_od(path: str | os.PathLike) -> list[OdRow]:
    """The trips of an OD file (see the module docstring); :class:`~gbe_filters.errors.InputError` on a bad one."""
    p = os.fspath(path)
    raw = read_limited(path, "OD file", InputError, max_bytes=64 << 20)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    lines = [
        (k, ln) for k, ln in enumerate(text.splitlines(), 1) if ln.strip() and not ln.lstrip().startswith("#")
    ]
    if not lines:
        raise InputError(f"{p}: no header line (expected columns such as id,from,to)")
    reader = csv.reader(io.StringIO("\n".join(ln for _, ln in lines)))
    try:
        header = [h.strip().lower() for h in next(reader)]
    except csv.Error as exc:
        raise InputError(f"{p}:{lines[0][0]}: {exc}") from None
    unknown = [h for h in header if h not in COLUMNS]
    if unknown:
        raise InputError(f"{p}:{lines[0][0]}: unknown column {unknown[0]!r} (columns: {', '.join(COLUMNS)})")
    if len(set(header)) != len(header):
        dup = next(h for h in header if header.count(h) > 1)
        raise InputError(f"{p}:{lines[0][0]}: column {dup!r} given twice")
    rows: list[OdRow] = []
    ids: set[str] = set()
    for (line, _), cells in zip(lines[1:], reader, strict=False):
        if len(cells) > len(header):
            raise InputError(f"{p}:{line}: {len(cells)} fields, the header has {len(header)}")
        row = dict(zip(header, cells, strict=False))
        rid = row.get("id", "").strip() or str(len(rows) + 1)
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
    if not rows:
        raise InputError(f"{p}: a header but no trips")
    return rows
