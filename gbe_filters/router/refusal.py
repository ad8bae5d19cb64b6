"""What a refused query says: no path from A to B, and the nearest trip that does exist.

A route is refused only when the routing graph (edges open to the vehicle
class, SUMO connections it may use) has no path from the origin edge to the
destination edge.  The message says so and names, when there is one,

* the reachable edge nearest to the destination (mid point to mid point), and
* the edge nearest to the origin from which the destination can be reached.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from gbe_filters.router.network import Network


def _nearest(network: Network, candidates: np.ndarray, to: int, exclude: int) -> tuple[int, float] | None:
    cand = candidates[candidates != exclude]
    if cand.size == 0:
        return None
    d = np.hypot(*(network.midpoint_xy[cand] - network.midpoint_xy[to]).T)
    k = int(np.argmin(d))
    return int(cand[k]), float(d[k])


def no_path_message(network: Network, src: int, dst: int, reached: np.ndarray | None = None) -> str:
    """One line: no path from src to dst in the network, with the nearest alternatives."""
    ids = network.edge_ids
    reach = np.flatnonzero(reached) if reached is not None else network.reachable_from(src)
    msg = f"no path from edge {ids[src]} to edge {ids[dst]} in {network.name} for vClass {network.report.vclass!r}"
    hints = []
    alt = _nearest(network, reach, dst, src)
    if alt is not None:
        hints.append(f"nearest reachable destination: {ids[alt[0]]} ({alt[1]:.0f} m from {ids[dst]})")
    else:
        hints.append(f"edge {ids[src]} leads nowhere (no connection out of it)")
    orig = _nearest(network, network.reaching(dst), src, dst)
    if orig is not None:
        hints.append(
            f"nearest origin with a path to {ids[dst]}: {ids[orig[0]]} ({orig[1]:.0f} m from {ids[src]})"
        )
    else:
        hints.append(f"no edge leads into {ids[dst]}")
    return f"{msg}; " + "; ".join(hints)
