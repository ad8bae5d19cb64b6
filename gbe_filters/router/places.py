"""Places instead of edge ids: a point in network x/y or lon/lat, snapped to the nearest edge.

The nearest edge is the one whose shape passes closest to the point (point to
polyline distance over every shape segment, vectorised); every edge of a
:class:`~.network.Network` already allows its vehicle class.  A point farther
than ``max_distance_m`` from every edge is refused (:class:`~gbe_filters.errors.PlaceError`), so a
typo in a coordinate does not silently route from the far side of the map; a point outside the
box of the network's edges grown by :data:`OUTSIDE_MARGIN_M` (or the radius, if larger), or not
finite (a projection that overflowed), is refused before any distance is computed, so no distance
is ever NaN.

When both ends of a trip are known, :func:`snap_ends` snaps them together: of the
edges within the radius of each place (nearest :data:`MAX_SNAP_CANDIDATES`)
it takes the pair with the smallest summed distance *between which a route
exists*, so that a place next to a dead-end or one-way exit edge snaps to the
nearest edge that leads to the destination (the :class:`Snap` then counts the
nearer edges it passed over, ``nearer_edges_skipped``: no route to the other
end, or a pair with a smaller summed distance).
"""

from __future__ import annotations

import dataclasses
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
    nearer_edges_skipped: int = 0

    def to_dict(self) -> dict:
        return {
            "place": str(self.place),
            "edge": self.edge_id,
            "distance_m": round(self.distance_m, 2),
            "x": round(self.x, 2),
            "y": round(self.y, 2),
            "nearer_edges_skipped": self.nearer_edges_skipped,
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


def _distances(network: Network, place: Place, max_distance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Per shape segment: distance from the place and the nearest point (after the outside-box refusal)."""
    x, y = place_xy(network, place)
    p0, p1, _ = _segments(network)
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
    return np.hypot(foot[:, 0] - x, foot[:, 1] - y), foot


def _too_far(network: Network, place: Place, dist: np.ndarray, max_distance_m: float) -> PlaceError:
    _, _, owner = _segments(network)
    k = int(np.argmin(dist))
    return PlaceError(
        f"{place} is {dist[k]:.{0 if dist[k] >= 10 else 2}f} m from the nearest edge open to vClass "
        f"{network.report.vclass!r} "
        f"({network.edge_ids[int(owner[k])]}), more than the snap radius {max_distance_m:g} m"
    )


def snap(network: Network, place: Place, max_distance_m: float = DEFAULT_SNAP_RADIUS_M) -> Snap:
    """The edge nearest to ``place`` (see the module docstring)."""
    dist, foot = _distances(network, place, max_distance_m)
    k = int(np.argmin(dist))
    if dist[k] > max_distance_m:
        raise _too_far(network, place, dist, max_distance_m)
    i = int(_segments(network)[2][k])
    return Snap(place, i, network.edge_ids[i], float(dist[k]), float(foot[k, 0]), float(foot[k, 1]))


MAX_SNAP_CANDIDATES = 32
"""How many of the nearest edges within the radius :func:`snap_ends` considers per place."""


def snap_candidates(
    network: Network, place: Place, max_distance_m: float = DEFAULT_SNAP_RADIUS_M
) -> list[Snap]:
    """The edges within ``max_distance_m`` of ``place``, nearest first (at most :data:`MAX_SNAP_CANDIDATES`)."""
    dist, foot = _distances(network, place, max_distance_m)
    owner = _segments(network)[2]
    order = np.lexsort((dist, owner))  # by edge, then distance: the first of each edge is its nearest point
    first = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
    near = first[dist[first] <= max_distance_m]
    if near.size == 0:
        raise _too_far(network, place, dist, max_distance_m)
    near = near[np.argsort(dist[near], kind="stable")][:MAX_SNAP_CANDIDATES]
    return [
        Snap(
            place,
            int(owner[k]),
            network.edge_ids[int(owner[k])],
            float(dist[k]),
            float(foot[k, 0]),
            float(foot[k, 1]),
        )
        for k in near
    ]


def snap_ends(
    network: Network,
    origin: Place | int,
    destination: Place | int,
    max_distance_m: float = DEFAULT_SNAP_RADIUS_M,
) -> tuple[int, int, dict[str, Snap]]:
    """Edge indices of a trip's ends (places snapped together, see the module docstring) and the snaps.

    An end given as an edge index stays that edge.  Of the candidate pairs with a route between them
    the one with the smallest summed snap distance is taken; with no such pair the nearest edges are
    returned (the search then refuses the trip and names the nearest alternatives).
    """
    oc = snap_candidates(network, origin, max_distance_m) if isinstance(origin, Place) else None
    dc = snap_candidates(network, destination, max_distance_m) if isinstance(destination, Place) else None
    o_list = [(s.distance_m, s.edge, s) for s in oc] if oc is not None else [(0.0, int(origin), None)]  # type: ignore[arg-type]
    d_list = [(s.distance_m, s.edge, s) for s in dc] if dc is not None else [(0.0, int(destination), None)]  # type: ignore[arg-type]
    best: tuple[float, int, int] | None = None  # (summed distance, origin candidate, destination candidate)
    d_min = d_list[0][0]
    for i, (do, o, _) in enumerate(o_list):
        if best is not None and do + d_min >= best[0]:
            break
        reach = np.zeros(network.n_edges, dtype=bool)
        reach[network.reachable_from(o)] = True
        for j, (dd, t, _) in enumerate(d_list):
            if best is not None and do + dd >= best[0]:
                break
            if reach[t]:
                best = (do + dd, i, j)
                break
    i, j = (0, 0) if best is None else best[1:]
    snaps: dict[str, Snap] = {}
    for key, lst, k in (("from", o_list, i), ("to", d_list, j)):
        s = lst[k][2]
        if s is not None:
            snaps[key] = dataclasses.replace(s, nearer_edges_skipped=int(k))
    return int(o_list[i][1]), int(d_list[j][1]), snaps
