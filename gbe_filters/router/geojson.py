"""Routes as GeoJSON (RFC 7946) in lon/lat, for map tools.

One FeatureCollection holds every route a query computed, so that they can be
compared on a map:

* per route one LineString (``properties.route``: ``eco``, ``simple``,
  ``fastest``, ``budget``, ``pareto-1`` ...; the totals ``energy_j``,
  ``energy_std_j``, ``parameter_std_j``, ``time_s``, ``distance_m``, and the
  per-edge arrays ``edges``, ``speeds_ms``, ``edge_energy_j``; in a batch
  also the row's ``id``);
* the ``origin`` and ``destination`` as Points (``properties.end``; a
  place snapped to an edge is the place itself, with the edge and the distance);
* the first route's edges one LineString each (``properties.edge``, ``order``,
  length, speed limit, planned speed, energy), for styling an eco route by speed.

Coordinates are WGS84 longitude, latitude (degrees), converted with the
network's projection (:mod:`.geo`); a network without one is refused.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from gbe_filters.errors import PlaceError
from gbe_filters.router.places import place_xy

if TYPE_CHECKING:  # pragma: no cover
    from gbe_filters.router.network import Network
    from gbe_filters.router.router import Route


def _check(network: Network) -> None:
    if network.geo is None:
        raise PlaceError(f"{network.name} has no geo projection: GeoJSON needs lon/lat")


def _lonlat(network: Network, xy: np.ndarray) -> list[list[float]]:
    assert network.geo is not None  # _check() has run
    lon, lat = network.geo.to_lonlat(xy[:, 0], xy[:, 1])
    return [
        [round(float(a), 7), round(float(b), 7)]
        for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat), strict=True)
    ]


def route_line_xy(network: Network, route: Route) -> np.ndarray:
    """The route's polyline in network x, y (its edges' shapes, joints not repeated)."""
    shapes = [network.shapes[i] for i in route.index]
    return np.concatenate(
        [s if k == 0 else s[1:] if np.allclose(s[0], shapes[k - 1][-1]) else s for k, s in enumerate(shapes)]
    )


def route_feature(network: Network, route: Route, properties: Mapping | None = None) -> dict:
    """The whole route as one LineString Feature (totals and per-edge arrays as properties)."""
    _check(network)
    props = {
        "label": route.label,
        "energy_j": float(route.energy_j),
        "energy_std_j": float(route.energy_std_j),
        "parameter_std_j": float(route.parameter_std_j),
        "time_s": float(route.time_s),
        "distance_m": float(route.distance_m),
        "internal_distance_m": float(route.internal_distance_m),
        "edges": list(route.edges),
        "speeds_ms": [round(float(v), 4) for v in route.speeds_ms],
        "edge_energy_j": [round(float(e), 2) for e in route.edge_energy_j],
        **(properties or {}),
    }
    return {
        "type": "Feature",
        "geometry": {"type": "LineString", "coordinates": _lonlat(network, route_line_xy(network, route))},
        "properties": props,
    }


def edge_features(network: Network, route: Route, properties: Mapping | None = None) -> list[dict]:
    """One LineString Feature per edge of ``route`` (edge id, order, length, limit, speed, energy)."""
    _check(network)
    return [
        {
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": _lonlat(network, network.shapes[i])},
            "properties": {
                **(properties or {}),
                "edge": network.edge_ids[i],
                "order": k,
                "length_m": float(network.length_m[i]),
                "speed_limit_ms": float(network.speed_limit_ms[i]),
                "speed_ms": round(float(route.speeds_ms[k]), 4),
                "energy_j": round(float(route.edge_energy_j[k]), 2),
            },
        }
        for k, i in enumerate(route.index)
    ]


def point_feature(network: Network, xy: Sequence[float], properties: Mapping | None = None) -> dict:
    """A Point Feature at network ``xy``."""
    _check(network)
    (lonlat,) = _lonlat(network, np.asarray([xy], dtype=float))
    return {
        "type": "Feature",
        "geometry": {"type": "Point", "coordinates": lonlat},
        "properties": dict(properties or {}),
    }


def end_points(
    network: Network, route: Route, snaps: Mapping | None = None
) -> dict[str, tuple[float, float]]:
    """Network x, y of the route's ``origin`` and ``destination``: a snapped place where given, else the
    start of the first edge and the end of the last."""
    snaps = snaps or {}
    ends = {"origin": network.shapes[route.index[0]][0], "destination": network.shapes[route.index[-1]][-1]}
    for end, key in (("origin", "from"), ("destination", "to")):
        s = snaps.get(key)
        if s is not None:
            ends[end] = place_xy(network, s.place)
    return {k: (float(v[0]), float(v[1])) for k, v in ends.items()}


def routes_geojson(
    network: Network,
    routes: Mapping[str, Route],
    properties: Mapping | None = None,
    snaps: Mapping | None = None,
    edges: bool = True,
) -> dict:
    """The FeatureCollection of the module docstring for one query's routes (``edges``: the first
    route's per-edge features too)."""
    return {
        "type": "FeatureCollection",
        "features": query_features(network, routes, properties, snaps, edges),
    }


def query_features(
    network: Network,
    routes: Mapping[str, Route],
    properties: Mapping | None = None,
    snaps: Mapping | None = None,
    edges: bool = True,
) -> list[dict]:
    """The features of :func:`routes_geojson` (a batch concatenates them, ``properties`` holding the row id)."""
    _check(network)
    if not routes:
        return []
    props = dict(properties or {})
    feats = [route_feature(network, r, {**props, "route": name}) for name, r in routes.items()]
    first_name, first = next(iter(routes.items()))
    for end, xy in end_points(network, first, snaps).items():
        extra = {}
        s = (snaps or {}).get("from" if end == "origin" else "to")
        if s is not None:
            extra = {"edge": s.edge_id, "snap_distance_m": float(s.distance_m)}
        else:
            extra = {"edge": first.edges[0] if end == "origin" else first.edges[-1]}
        feats.append(point_feature(network, xy, {**props, "end": end, **extra}))
    if edges:
        feats += edge_features(network, first, {**props, "route": first_name})
    return feats


def write_geojson(path: str | os.PathLike, doc: Mapping) -> None:
    """Write a GeoJSON document to ``path``, atomically (a full disk leaves the old file, not half a new one)."""
    from gbe_filters.files.atomic import write_atomic

    write_atomic(path, json.dumps(doc, allow_nan=False), compress=False)
