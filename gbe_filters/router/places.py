"""Places instead of edge ids: a point in network x/y or lon/lat, snapped to the nearest edge.

The nearest edge is the one whose shape passes closest to the point (point to
polyline distance over every shape segment, vectorised); every edge of a
:class:`~.network.Network` already allows its vehicle class.  A point farther
than ``max_distance_m`` from every edge is refused (:class:`~gbe_filters.errors.PlaceError`), so a
typo in a coordinate does not silently route from the far side of the map; a point outside the
box of the network's edges grown by :data:`OUTSIDE_MARGIN_M` (or the radius, if larger), or not
finite (a projection that overflowed), is refused before any distance is computed, so no distance
is ever NaN.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gbe_filters.errors import PlaceError

if TYPE_CHECKING:  # pragma: no cover
    from gbe_filters.router.network import Network

DEFAULT_SNAP_RADIUS_M = 200.0
"""Largest distance from a place to its edge."""


@dataclass(frozen=True)
class Place:
    """A point: network coordinates (``kind="xy"``, m) or WGS84 (``kind="lonlat"``, degrees)."""

    a: float
    b: float
    kind: str = "xy"

    @classmethod
    def xy(cls, x: float, y: float) -> Place:
        return cls(float(x), float(y), "xy")

    @classmethod
    def lonlat(cls, lon: float, lat: float) -> Place:
        return cls(float(lon), float(lat), "lonlat")

    def __post_init__(self) -> None:
        if self.kind not in ("xy", "lonlat"):
            raise PlaceError(f"unknown place kind {self.kind!r} (use 'xy' or 'lonlat')")
        if not (np.isfinite(self.a) and np.isfinite(self.b)):
            raise PlaceError(f"place coordinates must be finite, got {self.a}, {self.b}")
        if self.kind == "lonlat" and not (-180 <= self.a <= 180 and -90 <= self.b <= 90):
            raise PlaceError(f"lon/lat out of range: {self.a}, {self.b} (give LON,LAT in degrees)")

    def __str__(self) -> str:
        return f"{self.kind} {self.a:g},{self.b:g}"


@dataclass(frozen=True)
class Snap:
    """Where a place landed: edge index and id, distance (m), the nearest point on the edge."""

    place: Place
    edge: int
    edge_id: str
    distance_m: float
    x: float
    y: float

    def to_dict(self) -> dict:
        return {
            "place": str(self.place),
            "edge": self.edge_id,
            "distance_m": round(self.distance_m, 2),
            "x": round(self.x, 2),
            "y": round(self.y, 2),
        }


def _segments(network: Network) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cached = network.__dict__.get("_snap_segments")
    if cached is None:
        p0 = np.concatenate([s[:-1] for s in network.shapes])
        p1 = np.concatenate([s[1:] for s in network.shapes])
        owner = np.concatenate([np.full(len(s) - 1, i) for i, s in enumerate(network.shapes)])
        cached = network.__dict__["_snap_segments"] = (p0, p1, owner)
    return cached


OUTSIDE_MARGIN_M = 10_000.0
"""How far beyond the box of a network's edges a place is still looked at (and then refused by the radius)."""


def place_xy(network: Network, place: Place) -> tuple[float, float]:
    """Network x, y of a place (lon/lat needs a network with a projection)."""
    if place.kind == "xy":
        return place.a, place.b
    if network.geo is None:
        raise PlaceError(
            f"{network.name} has no geo projection: give places as x,y (--from-xy) instead of lon/lat"
        )
    x, y = network.geo.to_xy(place.a, place.b)
    return float(x), float(y)


def snap(network: Network, place: Place, max_distance_m: float = DEFAULT_SNAP_RADIUS_M) -> Snap:
    """The edge nearest to ``place`` (see the module docstring)."""
    x, y = place_xy(network, place)
    p0, p1, owner = _segments(network)
    margin = max(max_distance_m, OUTSIDE_MARGIN_M)
    lo = np.minimum(p0.min(axis=0), p1.min(axis=0))
    hi = np.maximum(p0.max(axis=0), p1.max(axis=0))
    inside = lo[0] - margin <= x <= hi[0] + margin and lo[1] - margin <= y <= hi[1] + margin
    if not (np.isfinite(x) and np.isfinite(y) and inside):
        raise PlaceError(  # before any arithmetic that could overflow into a NaN distance
            f"{place} lies outside {network.name}: its edges span x {lo[0]:.0f}..{hi[0]:.0f} m, "
            f"y {lo[1]:.0f}..{hi[1]:.0f} m (a place may lie {margin / 1000:g} km beyond)"
        )
    d = p1 - p0
    dd = np.einsum("ij,ij->i", d, d)
    q = np.array([x, y])
    t = np.clip(np.einsum("ij,ij->i", q - p0, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    foot = p0 + t[:, None] * d
    dist = np.hypot(foot[:, 0] - x, foot[:, 1] - y)
    k = int(np.argmin(dist))
    if dist[k] > max_distance_m:
        e = network.edge_ids[int(owner[k])]
        raise PlaceError(
            f"{place} is {dist[k]:.0f} m from the nearest edge open to vClass {network.report.vclass!r} "
            f"({e}), more than the snap radius {max_distance_m:g} m"
        )
    i = int(owner[k])
    return Snap(place, i, network.edge_ids[i], float(dist[k]), float(foot[k, 0]), float(foot[k, 1]))
