"""``gbe route --od FILE``: every trip of an OD file routed with one network and one model.

Each row gets exactly the object a single ``gbe route --json`` query with the
same ends, budget and departure prints (plus its ``id``): the same router
answers every row, and a row that cannot be routed (no path, a place too far
from every edge, an unmeetable budget) is counted, reported on stderr and kept
in the table with its ``error``, while the others are routed.  Nothing routed
at all is an error (exit 2).

``--out FILE.csv`` writes one line per trip (eco, simple, fastest and budget
energy, its std, time and distance; the saving), ``--out FILE.json`` the
full objects; without ``--out`` the table is printed (``--json``: the JSON).
``--geojson`` holds every trip's routes and ends (``properties.id``), ``--rou``
every trip's routes as SUMO vehicles ``<id>.<route>``.
"""

from __future__ import annotations

import argparse
import csv
import io
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from gbe_filters.errors import InputError, RouterError

if TYPE_CHECKING:  # pragma: no cover
    from gbe_filters.router import Route

logger = logging.getLogger(__name__)

_ROUTES = ("eco", "simple", "fastest", "budget")
_FIELDS = ("energy_j", "energy_std_j", "time_s", "distance_m")


def _end(kind: str, value):
    from gbe_filters.router import Place

    if kind == "edge":
        return value
    return Place.xy(*value) if kind == "xy" else Place.lonlat(*value)


def _section(out: dict, name: str) -> dict | None:
    """The route object of one route name in a query's JSON."""
    if name == "eco":
        return out if "budget" not in out else out.get("unconstrained_route")
    if name == "budget":
        return out if "budget" in out else None
    return out.get("simple_route" if name == "simple" else "fastest_route")


def csv_table(rows: list[dict]) -> str:
    """One CSV line per trip (see the module docstring)."""
    cols = ["id", "status", "error", "from", "to"]
    cols += [f"{r}_{f}" for r in _ROUTES for f in (*_FIELDS, "edges")]
    cols += ["saving_pct", "saving_kj"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for row in rows:
        vals: dict = {
            "id": row["id"],
            "status": "error" if "error" in row else "ok",
            "error": row.get("error", ""),
        }
        if "error" not in row:
            vals |= {"from": row["from"], "to": row["to"]}
            for r in _ROUTES:
                sec = _section(row, r)
                if sec is not None:
                    vals |= {f"{r}_{f}": repr(float(sec[f])) for f in _FIELDS}
                    vals[f"{r}_edges"] = len(sec["edges"])
            vals["saving_pct"] = repr(float(row["simple_route"]["improvement_pct"]))
            vals["saving_kj"] = repr(float(row["simple_route"]["saving_kj"]))
        w.writerow([vals.get(c, "") for c in cols])
    return buf.getvalue()


@dataclass
class BatchResult:
    """What a batch computed: the JSON document (its ``rows`` one per trip), the GeoJSON features, the
    SUMO vehicles ``(id.route, Route)`` and the trips not routed ``(id, message)``."""

    doc: dict
    features: list[dict]
    vehicles: list[tuple[str, Route]]
    failed: list[tuple[str, str]]


def route_batch(
    args: argparse.Namespace, network, model, source, trips, query: Callable, make_router: Callable
) -> BatchResult:
    """Route every trip (see the module docstring); refused (InputError) when none can be."""
    t0 = time.perf_counter()
    router = None if args.local_radius is not None else make_router(args, network, model, None)[0]
    rows: list[dict] = []
    feats: list[dict] = []
    vehicles: list[tuple[str, Route]] = []
    failed: list[tuple[str, str]] = []
    for trip in trips:
        try:
            q = query(
                args,
                network,
                model,
                source,
                _end(*trip.origin),
                _end(*trip.destination),
                budget_s=trip.time_budget_s if trip.time_budget_s is not None else args.time_budget,
                depart_s=trip.depart_s if trip.depart_s is not None else args.depart,
                router=router,
            )
        except (RouterError, InputError) as exc:
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            rows.append({"id": trip.id, "line": trip.line, "error": msg})
            failed.append((trip.id, msg))
            continue
        rows.append({"id": trip.id, **q.out})
        if args.geojson:
            from gbe_filters.router.geojson import query_features

            feats += query_features(network, q.routes, {"id": trip.id}, q.snaps, edges=False)
        vehicles += [
            (f"{trip.id}.{name}", r) for name, r in q.routes.items() if not name.startswith("pareto-")
        ]
    elapsed = time.perf_counter() - t0
    logger.info("routed %d of %d trips in %.2f s", len(rows) - len(failed), len(rows), elapsed)
    if len(failed) == len(rows):
        raise InputError(f"{args.od}: none of its {len(rows)} trips could be routed ({failed[0][1]})")
    doc = {
        "network": network.name,
        "model": source,
        "od_file": str(args.od),
        "trips": len(rows),
        "routed": len(rows) - len(failed),
        "failed": len(failed),
        "seconds": round(elapsed, 3),
        "rows": rows,
    }
    return BatchResult(doc, feats, vehicles, failed)


def table_lines(rows: list[dict]) -> list[str]:
    """The per-trip text table (eco or budget route, simple, fastest, saving)."""
    out = [
        f"{'id':<16} {'eco kJ':>10} {'+-':>7} {'s':>7} {'km':>7} {'simple kJ':>10} {'fastest kJ':>10} {'saving %':>8}"
    ]
    for r in rows:
        if "error" in r:
            out.append(f"{r['id']:<16} error: {r['error']}")
            continue
        sec = _section(r, "budget") or r
        out.append(
            f"{r['id']:<16} {sec['energy_j'] / 1e3:10.1f} {sec['energy_std_j'] / 1e3:7.1f} {sec['time_s']:7.0f} "
            f"{sec['distance_m'] / 1e3:7.2f} {r['simple_route']['energy_j'] / 1e3:10.1f} "
            f"{r['fastest_route']['energy_j'] / 1e3:10.1f} {r['simple_route']['improvement_pct']:8.2f}"
        )
    return out
