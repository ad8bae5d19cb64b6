"""Planned routes as a SUMO route file (``.rou.xml``), to drive them in SUMO's own tools.

One ``<vType>`` (``gbe``: passenger class, the planned mass, no speed
deviation, so that a vehicle keeps to the speeds it is given) and per route
one ``<route>`` with its edges and one ``<vehicle>`` on it, departing at the
plan's departure (0 by default) at rest from the start of its first edge
(``departPos="0"``) and arriving at rest at the end of its last
(``arrivalPos="max"``, ``arrivalSpeed="0"``), as the plan's distance and
kinetic-energy balance count them::

    <routes>
      <vType id="gbe" vClass="passenger" mass="1000" speedDev="0" .../>
      <route id="eco" edges="-29718951#3 -29718951#2 ..."/>
      <vehicle id="eco" type="gbe" route="eco" depart="0.00" departPos="0" ...>
        <param key="gbe.speeds_ms" value="13.8889 12.5 ..."/>
      </vehicle>
    </routes>

A SUMO route file has no per-edge speed for a vehicle: SUMO drives each edge
at its limit (times the vType's ``speedFactor``, 1 here) unless a TraCI
client slows it.  The planned speeds therefore ride along as parameters
(``gbe.speeds_ms`` per edge, ``gbe.internal_speeds_ms`` per junction
passage, with ``gbe.energy_j``, ``gbe.time_s``, ``gbe.distance_m``), which a
TraCI script applies with ``vehicle.setMaxSpeed`` on entering each edge -- as
``gbe route --closed-loop`` does (:mod:`gbe_filters.replay.closedloop`).
All the file's vehicles depart at the plan's departure from the start of the same first edge: where
their routes share edges SUMO inserts them one after another (a few seconds apart) and they follow
each other.  A timed plan's arrivals at the lights are its own only for the first vehicle (the planned
route is written first); to check the others, drive one route at a time (``--closed-loop``).
The file loads in sumolib (``sumolib.xml.parse``) and in ``sumo -r``
(``tests/test_route_batch.py`` drives it in libsumo: every planned edge
followed, the driven length equal to the plan's distance).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

from gbe_filters.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from gbe_filters.router.router import Route

VTYPE_ID = "gbe"


def _num(x: float) -> str:
    return repr(round(float(x), 4))


BAD_ID_CHARS = frozenset(" \t|\\'\";,<>&")
"""Characters SUMO refuses in a vehicle or route id."""


def bad_id_chars(vid: str) -> list[str]:
    """The characters of ``vid`` SUMO would refuse in a vehicle id (those of :data:`BAD_ID_CHARS`, control
    characters), sorted; empty for a good id."""
    return sorted({c for c in vid if c in BAD_ID_CHARS or not c.isprintable()})


def _comment(text: str) -> str:
    """``text`` safe inside an XML comment: printable ASCII (others escaped), no ``--``, no trailing ``-``."""
    t = text.encode("ascii", "backslashreplace").decode("ascii")
    t = "".join(c if c.isprintable() else " " for c in t)
    while "--" in t:
        t = t.replace("--", "-")
    return t.rstrip("-")


def routes_xml(
    routes: Sequence[tuple[str, Route]],
    *,
    mass_kg: float,
    depart_s: float = 0.0,
    comment: str = "",
) -> str:
    """The route file of the module docstring for ``(vehicle id, route)`` pairs (ids unique)."""
    ids = [vid for vid, _ in routes]
    if len(set(ids)) != len(ids):
        dup = next(v for v in ids if ids.count(v) > 1)
        raise InputError(f"vehicle id {dup!r} given twice")
    for vid in ids:
        if not vid or bad_id_chars(vid):
            raise InputError(f"{vid!r} is no SUMO vehicle id (no spaces, control characters or |\\'\";,<>&)")
    lines = ['<?xml version="1.0" encoding="UTF-8"?>']
    if comment:
        lines.append("<!-- " + _comment(comment) + " -->")
    lines += [
        '<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        'xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">',
        f'    <vType id="{VTYPE_ID}" vClass="passenger" mass={quoteattr(_num(mass_kg))} '
        'speedFactor="1" speedDev="0" sigma="0"/>',
    ]

    def depart_of(r: Route) -> float:
        return float(r.departure.depart_s) if r.departure is not None else float(depart_s)

    for vid, r in sorted(routes, key=lambda vr: depart_of(vr[1])):  # SUMO reads vehicles in departure order
        rid = quoteattr(vid)
        depart = depart_of(r)
        lines.append(f"    <route id={rid} edges={quoteattr(' '.join(r.edges))}/>")
        lines.append(
            f'    <vehicle id={rid} type="{VTYPE_ID}" route={rid} depart="{float(depart):.2f}" '
            'departLane="best" departPos="0" departSpeed="0" arrivalPos="max" arrivalSpeed="0">'
        )
        params = {
            "gbe.speeds_ms": " ".join(_num(v) for v in r.speeds_ms),
            "gbe.internal_speeds_ms": " ".join(_num(v) for v in r.internal_speeds_ms),
            "gbe.energy_j": _num(r.energy_j),
            "gbe.energy_std_j": _num(r.energy_std_j),
            "gbe.time_s": _num(r.time_s),
            "gbe.distance_m": _num(r.distance_m),
        }
        lines += [f"        <param key={quoteattr(k)} value={quoteattr(v)}/>" for k, v in params.items()]
        lines.append("    </vehicle>")
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def write_routes(path: str | os.PathLike, routes: Sequence[tuple[str, Route]], **kwargs) -> None:
    """Write :func:`routes_xml` to ``path`` atomically."""
    from gbe_filters.files.atomic import write_atomic

    write_atomic(path, routes_xml(routes, **kwargs))
