"""A route as GeoJSON (RFC 7946) in lon/lat, for map tools.

A FeatureCollection: first the whole route as one LineString (properties:
totals, edge ids and the per-edge speed and energy arrays), then one
LineString per edge (properties: edge id, length, speed limit, planned speed,
energy).  Coordinates are WGS84 longitude, latitude (degrees), converted with
the network's projection (:mod:`.geo`); a network without one is refused.
"""

from __future__ import annotations

import json
import os
from typing import TYPE_CHECKING

import numpy as np

from gbe_filters.errors import PlaceError

if TYPE_CHECKING:  # pragma: no cover
    from gbe_filters.router.network import Network
    from gbe_filters.router.router import Route


def _lonlat(network: Network, xy: np.ndarray) -> list[list[float]]:
    assert network.geo is not None  # route_geojson() has checked
    lon, lat = network.geo.to_lonlat(xy[:, 0], xy[:, 1])
    return [
        [round(float(a), 7), round(float(b), 7)]
        for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat), strict=True)
    ]


def route_geojson(network: Network, route: Route, properties: dict | None = None) -> dict:
    """The FeatureCollection of the module docstring."""
    if network.geo is None:
        raise PlaceError(f"{network.name} has no geo projection: GeoJSON needs lon/lat")
    shapes = [network.shapes[i] for i in route.index]
    line = np.concatenate(
        [s if k == 0 else s[1:] if np.allclose(s[0], shapes[k - 1][-1]) else s for k, s in enumerate(shapes)]
    )
    props = {
        "label": route.label,
        "energy_j": route.energy_j,
        "time_s": route.time_s,
        "distance_m": route.distance_m,
        "internal_distance_m": route.internal_distance_m,
        "edges": list(route.edges),
        "speeds_ms": [round(float(v), 4) for v in route.speeds_ms],
        "edge_energy_j": [round(float(e), 2) for e in route.edge_energy_j],
        **(properties or {}),
    }
    feats = [
        {
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": _lonlat(network, line)},
            "properties": props,
        }
    ]
    for k, i in enumerate(route.index):
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": _lonlat(network, network.shapes[i])},
                "properties": {
                    "edge": network.edge_ids[i],
                    "order": k,
                    "length_m": float(network.length_m[i]),
                    "speed_limit_ms": float(network.speed_limit_ms[i]),
                    "speed_ms": round(float(route.speeds_ms[k]), 4),
                    "energy_j": round(float(route.edge_energy_j[k]), 2),
                },
            }
        )
    return {"type": "FeatureCollection", "features": feats}


def write_geojson(
    path: str | os.PathLike, network: Network, route: Route, properties: dict | None = None
) -> None:
    """Write :func:`route_geojson` to ``path``, atomically (a full disk leaves the old file, not half a new one)."""
    from gbe_filters.files.atomic import write_atomic

    write_atomic(path, json.dumps(route_geojson(network, route, properties)), compress=False)
