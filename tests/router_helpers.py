"""Small constructed networks and reference searches for the router tests."""

from __future__ import annotations

import numpy as np

from gbe_filters.router import Environment, Network, Router
from gbe_filters.router.defaults import physics_model


def physics_router(network: Network, **env) -> Router:
    """A Router with the exact-physics model (fast, no training)."""
    return Router(network, physics_model(), Environment.make(**env))


def two_way(
    node_xy: list[tuple[float, float]],
    streets: list[tuple[int, int, float]],
    node_z: list[float] | None = None,
    stretch: list[float] | None = None,
) -> Network:
    """Network with a two-way street (edge ids 'i-j' and 'j-i') per (i, j, speed limit)."""
    ids, tail, head, length, speed = [], [], [], [], []
    xy = np.asarray(node_xy, dtype=float)
    for k, (i, j, v) in enumerate(streets):
        d = float(np.hypot(*(xy[j] - xy[i]))) * (1.0 if stretch is None else stretch[k])
        for a, b in ((i, j), (j, i)):
            ids.append(f"{a}-{b}")
            tail.append(a)
            head.append(b)
            length.append(d)
            speed.append(v)
    return Network.from_arrays(ids, tail, head, length, speed, xy, node_z)


def random_network(
    rng: np.random.Generator, n_nodes: int = 7, n_streets: int = 11, max_rise: float = 0.12
) -> Network:
    """Random connected two-way network with hills (edges up to ``max_rise`` grade) and mixed limits."""
    xy = rng.uniform(0.0, 2000.0, size=(n_nodes, 2))
    streets = {(i, i + 1) for i in range(n_nodes - 1)}  # a spanning chain keeps it connected
    while len(streets) < n_streets:
        i, j = sorted(int(x) for x in rng.choice(n_nodes, 2, replace=False))
        streets.add((i, j))
    limits = np.array([8.33, 13.89, 22.22, 27.78])
    sts = [(i, j, float(rng.choice(limits))) for i, j in sorted(streets)]
    stretch = list(rng.uniform(1.0, 1.4, len(sts)))
    z = rng.normal(0.0, 60.0, n_nodes)  # random elevations, scaled so no edge exceeds max_rise
    lengths = [np.hypot(*(xy[j] - xy[i])) * s for (i, j, _), s in zip(sts, stretch, strict=True)]
    z *= min(1.0, max_rise / max(abs(z[j] - z[i]) / L for (i, j, _), L in zip(sts, lengths, strict=True)))
    return two_way([tuple(p) for p in xy], sts, list(z), stretch)


def reference_energy(network: Network, edge_cost: np.ndarray, src: int, dst: int) -> float:
    """Bellman-Ford on the edge graph in plain Python (negative weights allowed, no potentials)."""
    n = network.n_edges
    dist = [np.inf] * n
    dist[src] = float(edge_cost[src])
    arcs = [
        (a, int(b))
        for a in range(n)
        for b in network.succ_indices[network.succ_indptr[a] : network.succ_indptr[a + 1]]
    ]
    for _ in range(n):
        changed = False
        for a, b in arcs:
            if dist[a] + edge_cost[b] < dist[b] - 1e-9:
                dist[b] = dist[a] + float(edge_cost[b])
                changed = True
        if not changed:
            break
    return dist[dst]


def simple_paths(network: Network, src: int, dst: int, max_len: int = 10) -> list[list[int]]:
    """All routes src -> dst using each edge at most once (brute force; U-turns allowed)."""
    out: list[list[int]] = []

    def dfs(path: list[int], used: set[int]) -> None:
        e = path[-1]
        if e == dst:
            out.append(list(path))
            return
        if len(path) >= max_len:
            return
        for b in network.succ_indices[network.succ_indptr[e] : network.succ_indptr[e + 1]]:
            if int(b) not in used:
                used.add(int(b))
                path.append(int(b))
                dfs(path, used)
                path.pop()
                used.discard(int(b))

    dfs([src], {src})
    return out
