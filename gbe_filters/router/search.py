"""Shortest paths on edge weights that may be negative (regeneration downhill).

Dijkstra needs non-negative arc weights, but a downhill edge can have a
negative energy.  We use *potentials* (Johnson's reweighting): for any
function pi on the vertices, the reduced weight of arc a -> b

    c'(a, b) = c_b + pi(a) - pi(b)

changes the cost of every route from s to t by the same ``pi(s) - pi(t)``, so
the optimal route is unchanged -- for *any* pi; the only requirement is
c' >= 0.

* First choice, the gravity potential ``pi(e) = kappa z(head of e)``: the
  model's gravity term of edge b is ``kappa_b dz_b`` (see :mod:`.cost`), and
  z(head a) = z(tail b) on a connection, so
  ``c'(a, b) = c_b - kappa dz_b`` is the edge's energy without gravity --
  rolling, aero, HVAC -- non-negative for any sensible model.  Exact when
  every edge has the same kappa (one wind regime, or equal b_03 in both).
* If some reduced weight is still negative (edges in two regimes with
  different b_03, a strange fitted model), a Bellman-Ford pass from a virtual
  source on the reduced weights gives the correction potential (Johnson);
  a cycle of negative total energy is reported as
  :class:`~.errors.NegativeCycleError`.

Internal junction lanes: the arc a -> b costs ``c_b + i_ab`` where i_ab is
the energy of the internal lanes of the connection (they lie inside one
junction, rise 0, so the potentials need no change).

Weights are never clipped: after Johnson, only round-off (``|c'|`` below 1e-9 of
the largest weight) is set to zero; anything larger is an error.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import dijkstra

from gbe_filters.errors import NegativeCycleError, UnreachableError
from gbe_filters.router.network import Network
from gbe_filters.router.refusal import no_path_message


def bellman_ford_potential(network: Network, arc_weight: np.ndarray) -> np.ndarray:
    """Johnson potential h <= 0 (distances from a virtual source joined to all vertices).

    ``arc_weight + h[arc_tail] - h[arc_head] >= 0`` afterwards.  Vectorised
    sweeps over all arcs; raises :class:`~gbe_filters.errors.NegativeCycleError` when the weights
    have a negative cycle.
    """
    n = network.n_edges
    heads = network.succ_indices
    order = np.argsort(heads, kind="stable")
    h_sorted, t_sorted, w_sorted = heads[order], network.arc_tail[order], arc_weight[order]
    starts = np.flatnonzero(np.r_[True, h_sorted[1:] != h_sorted[:-1]])
    targets = h_sorted[starts]
    h = np.zeros(n)
    tol = 1e-12 * max(1.0, float(np.abs(arc_weight).max(initial=0.0)))
    for _ in range(n + 1):
        best = np.minimum.reduceat(h[t_sorted] + w_sorted, starts)
        improved = best < h[targets] - tol
        if not improved.any():
            return h
        h[targets[improved]] = best[improved]
    bad = network.edge_ids[int(targets[np.flatnonzero(improved)[0]])]
    raise NegativeCycleError(
        f"the edge energies have a cycle of negative total energy (through edge {bad}); "
        "the model generates energy on a closed loop -- check its coefficients"
    )


def reduced_arc_weights(
    network: Network, edge_cost: np.ndarray, potential: np.ndarray | None, arc_cost: np.ndarray | None = None
) -> np.ndarray:
    """Non-negative arc weights equivalent to ``edge_cost`` (+ ``arc_cost``), see the module docstring."""
    heads, tails = network.succ_indices, network.arc_tail
    w = edge_cost[heads]
    if arc_cost is not None:
        w = w + arc_cost
    if potential is not None:
        w = w + potential[tails] - potential[heads]
    if w.size and w.min() < 0.0:
        h = bellman_ford_potential(network, w)
        w = w + h[tails] - h[heads]
        tol = 1e-9 * float(np.abs(w).max())
        if w.min() < -tol:  # pragma: no cover - guarded by the Bellman-Ford above
            raise RuntimeError(f"reduced weights still negative after Johnson ({w.min():g})")
        w = np.maximum(w, 0.0)  # round-off only (checked above)
    return w


def _graph(network: Network, w: np.ndarray):
    """The network's CSR matrix with arc weights ``w`` (structure built once per network)."""
    g = network.__dict__.get("_search_csr")
    if g is None:
        g = network.__dict__["_search_csr"] = network.csr()
        g.has_sorted_indices = True
    g.data = w
    return g


def shortest_path(
    network: Network,
    edge_cost: np.ndarray,
    src: int,
    dst: int,
    potential: np.ndarray | None = None,
    arc_cost: np.ndarray | None = None,
) -> np.ndarray:
    """Edge indices of the route src -> dst minimising ``sum(edge_cost)`` (+ arc costs), src and dst included.

    ``potential`` (per edge, e.g. ``kappa * z[head]``) only speeds things up by
    making fewer weights negative; the result does not depend on it.  Raises
    :class:`~gbe_filters.errors.UnreachableError` naming the nearest reachable alternative when
    there is no path.
    """
    if src == dst:
        return np.array([src], dtype=np.int64)
    return dijkstra_path(network, reduced_arc_weights(network, edge_cost, potential, arc_cost), src, dst)


def dijkstra_path(network: Network, w: np.ndarray, src: int, dst: int) -> np.ndarray:
    """Edge indices of the least-cost route src -> dst on non-negative arc weights ``w`` (CSR order).

    ``w`` as :func:`reduced_arc_weights` returns them (a router keeps them
    from one re-weight to the next, :meth:`~.router.Router.route`).  Raises
    :class:`~gbe_filters.errors.UnreachableError` naming the nearest reachable alternative when
    there is no path.
    """
    if src == dst:
        return np.array([src], dtype=np.int64)
    dist, pred = dijkstra(_graph(network, w), directed=True, indices=src, return_predecessors=True)
    if not dist[dst] < np.inf:
        raise UnreachableError(no_path_message(network, src, dst, np.isfinite(dist)))
    path = [dst]
    step = pred.item
    while path[-1] != src:
        path.append(step(path[-1]))
    return np.array(path[::-1], dtype=np.int64)
