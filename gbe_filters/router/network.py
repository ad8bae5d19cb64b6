"""The road network as arrays: SUMO edges a passenger car may use, their successors in CSR.

Vertices of the routing graph are SUMO *edges* and arcs are SUMO
*connections* (edge -> edge), so turn restrictions are respected the way
SUMO's own routers do.  A route is a list of edges; its cost is the sum of its
edges' costs, from and to edge included (as ``sumolib``'s
``getShortestPath`` with ``includeFromToCost=True``).

Per edge the network keeps length, speed limit, the mean unit tangent of its
shape (for the wind component), mid point (for local fields), and the grade
from the junction elevations (see :mod:`.elevation`).  Only the largest
strongly connected component is kept, so every edge can reach every other
one; what was dropped is in :attr:`Network.report`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from functools import cached_property

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from .elevation import DEFAULT_MAX_GRADE, ElevationReport, condition_elevation, edge_grade_deg
from .errors import NetworkError, NoPassengerEdgesError, UnknownEdgeError, UnreachableError

PASSENGER = "passenger"
SCC_DROPPED = "outside the largest strongly connected component"


@dataclass(frozen=True)
class NetworkReport:
    """How the routing network was derived from its source."""

    source: str
    edges_in_source: int
    edges_not_for_vclass: int
    edges_outside_largest_scc: int
    components: int
    edges_kept: int
    connections_kept: int
    dropped_examples: tuple[str, ...] = ()
    elevation: ElevationReport | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["dropped_examples"] = list(self.dropped_examples)
        return d


@dataclass(eq=False)
class Network:
    """Routing graph in arrays (build with :meth:`from_sumo` or :meth:`from_arrays`).

    Attributes
    ----------
    edge_ids : tuple of str
    tail, head : (n,) int, junction index at the start / end of each edge
    length_m, speed_limit_ms : (n,) float
    direction : (n, 2) mean unit tangent (x east, y north) = chord / 2-D shape length
    midpoint_xy : (n, 2) point half way along the shape
    node_xy : (n_nodes, 2); node_z : (n_nodes,) conditioned junction elevation, m
    grade_deg : (n,) asin(dz / L) for display; the model uses :attr:`grade_sine`
    succ_indptr, succ_indices : CSR of the successor edges of each edge
    shapes : tuple of (k, 2) arrays (for plotting)
    """

    edge_ids: tuple[str, ...]
    tail: np.ndarray
    head: np.ndarray
    length_m: np.ndarray
    speed_limit_ms: np.ndarray
    direction: np.ndarray
    midpoint_xy: np.ndarray
    node_xy: np.ndarray
    node_z: np.ndarray
    grade_deg: np.ndarray
    succ_indptr: np.ndarray
    succ_indices: np.ndarray
    shapes: tuple[np.ndarray, ...]
    report: NetworkReport
    name: str = "network"
    excluded: dict[str, str] = field(default_factory=dict, repr=False)
    _index: dict[str, int] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self._index = {e: i for i, e in enumerate(self.edge_ids)}

    # -- basic views -------------------------------------------------------
    @property
    def n_edges(self) -> int:
        return len(self.edge_ids)

    @property
    def n_connections(self) -> int:
        return int(self.succ_indices.shape[0])

    @cached_property
    def arc_tail(self) -> np.ndarray:
        """Source edge of every arc (row index of the CSR), shape (n_connections,)."""
        return np.repeat(np.arange(self.n_edges), np.diff(self.succ_indptr))

    @cached_property
    def dz(self) -> np.ndarray:
        """Rise of each edge, z(head) - z(tail), m."""
        return self.node_z[self.head] - self.node_z[self.tail]

    @cached_property
    def grade_sine(self) -> np.ndarray:
        """dz / L per edge: the ``sin(theta)`` the model sees (may exceed 1 on very short edges).

        The model is linear in sin(theta) (eq 12), so ``m b_03 (dz / L) L / d_u``
        is the exact gravity work ``m b_03 dz / d_u`` even where dz / L is not
        the sine of a real angle (a 0.1 m edge carrying a junction's rise).
        """
        return self.dz / self.length_m

    @cached_property
    def heading_deg(self) -> np.ndarray:
        """Compass heading of each edge (degrees clockwise from north)."""
        return np.rad2deg(np.arctan2(self.direction[:, 0], self.direction[:, 1])) % 360.0

    def index(self, edge: str | int) -> int:
        """Index of an edge id; raises :class:`UnknownEdgeError`."""
        if isinstance(edge, int | np.integer) and not isinstance(edge, bool):
            if 0 <= int(edge) < self.n_edges:
                return int(edge)
            raise UnknownEdgeError(f"edge index {edge} out of range (network has {self.n_edges} edges)")
        k = self._index.get(str(edge))
        if k is not None:
            return k
        why = self.excluded.get(str(edge))
        if why == SCC_DROPPED:
            raise UnreachableError(
                f"edge {edge!r} is outside the largest strongly connected component of {self.name}: "
                "no route to or from the rest of the network"
            )
        if why is not None:
            raise UnknownEdgeError(f"edge {edge!r} of {self.name} is {why}")
        raise UnknownEdgeError(f"unknown edge {edge!r} (not in {self.name})")

    def csr(self, data: np.ndarray | None = None) -> csr_matrix:
        """The successor graph as a scipy CSR matrix (arc weights ``data``, default 1)."""
        d = np.ones(self.n_connections) if data is None else data
        return csr_matrix((d, self.succ_indices, self.succ_indptr), shape=(self.n_edges, self.n_edges))

    # -- construction ------------------------------------------------------
    @classmethod
    def from_arrays(
        cls,
        edge_ids: Sequence[str],
        tail: Sequence[int],
        head: Sequence[int],
        length_m: Sequence[float],
        speed_limit_ms: Sequence[float],
        node_xy: Sequence[Sequence[float]],
        node_z: Sequence[float] | None = None,
        connections: Iterable[tuple[int | str, int | str]] | None = None,
        max_grade: float = DEFAULT_MAX_GRADE,
        name: str = "arrays",
    ) -> Network:
        """A network from plain arrays (straight edges between junctions).

        ``connections`` are (from edge, to edge) pairs by index or id; the
        default allows every turn ``head[a] == tail[b]`` (U-turns included).
        Each connection must join the two edges at a common junction.
        """
        ids = tuple(str(e) for e in edge_ids)
        if len(set(ids)) != len(ids):
            raise NetworkError("edge ids are not unique")
        t = np.asarray(tail, dtype=np.int64)
        h = np.asarray(head, dtype=np.int64)
        length = np.asarray(length_m, dtype=float)
        speed = np.asarray(speed_limit_ms, dtype=float)
        xy = np.asarray(node_xy, dtype=float).reshape(-1, 2)
        n = len(ids)
        if not n:
            raise NoPassengerEdgesError(f"{name}: no edges")
        if any(a.shape != (n,) for a in (t, h, length, speed)):
            raise NetworkError("tail, head, length_m and speed_limit_ms must all have one entry per edge")
        if t.min() < 0 or h.min() < 0 or max(t.max(), h.max()) >= xy.shape[0]:
            raise NetworkError("tail/head junction index outside node_xy")
        if not (np.all(length > 0) and np.all(speed > 0) and np.all(np.isfinite(length * speed))):
            raise NetworkError("edge lengths and speed limits must be finite and > 0")
        z = np.zeros(xy.shape[0]) if node_z is None else np.asarray(node_z, dtype=float)
        if z.shape != (xy.shape[0],) or not np.all(np.isfinite(z)):
            raise NetworkError("node_z must hold one finite elevation per junction")
        idx = {e: i for i, e in enumerate(ids)}

        def ref(e: int | str) -> int:
            k = idx.get(e) if isinstance(e, str) else int(e)
            if k is None or not 0 <= k < n:
                raise NetworkError(f"connection names an unknown edge {e!r}")
            return k

        if connections is None:
            pairs = [(a, int(b)) for a in range(n) for b in np.flatnonzero(t == h[a])]
        else:
            pairs = [(ref(a), ref(b)) for a, b in connections]
        shapes = [np.stack([xy[t[i]], xy[h[i]]]) for i in range(n)]
        return _assemble(ids, t, h, length, speed, xy, z, pairs, shapes, max_grade, name, n, {})

    @classmethod
    def from_sumo(
        cls,
        path: str | os.PathLike,
        vclass: str = PASSENGER,
        max_grade: float = DEFAULT_MAX_GRADE,
        flat: bool = False,
    ) -> Network:
        """Read a SUMO ``.net.xml`` / ``.net.xml.gz`` with sumolib.

        Keeps the non-internal edges with a lane that allows ``vclass`` and the
        connections between them that ``vclass`` may use, then the largest
        strongly connected component.  ``flat=True`` ignores elevations
        (grade 0 everywhere, as in the paper's case study).
        """
        net = _read_sumolib(path)
        all_edges = [e for e in net.getEdges(withInternal=False) if e.getFunction() == ""]
        edges = [e for e in all_edges if e.allows(vclass)]
        if not edges:
            raise NoPassengerEdgesError(f"{path}: no edge allows vClass {vclass!r}")
        idx = {e.getID(): i for i, e in enumerate(edges)}
        nodes: dict[str, int] = {}
        coords: list[tuple[float, float, float]] = []

        def node(nd) -> int:
            k = nodes.get(nd.getID())
            if k is None:
                k = nodes[nd.getID()] = len(coords)
                c = tuple(nd.getCoord3D()) if hasattr(nd, "getCoord3D") else (*nd.getCoord(), 0.0)
                coords.append((float(c[0]), float(c[1]), float(c[2]) if len(c) > 2 else 0.0))
            return k

        t = np.array([node(e.getFromNode()) for e in edges], dtype=np.int64)
        h = np.array([node(e.getToNode()) for e in edges], dtype=np.int64)
        pairs = [
            (i, idx[e2.getID()])
            for i, e in enumerate(edges)
            for e2 in e.getAllowedOutgoing(vclass)
            if e2.getID() in idx
        ]
        xyz = np.array(coords, dtype=float)
        z = np.zeros(len(coords)) if flat else xyz[:, 2]
        shapes = [np.asarray(e.getShape(True), dtype=float).reshape(-1, 2) for e in edges]
        return _assemble(
            tuple(idx), t, h,
            np.array([e.getLength() for e in edges], dtype=float),
            np.array([e.getSpeed() for e in edges], dtype=float),
            xyz[:, :2], z, pairs, shapes, max_grade, str(path), len(all_edges),
            {e.getID(): f"not open to vClass {vclass!r}" for e in all_edges if e.getID() not in idx},
        )  # fmt: skip


def _read_sumolib(path: str | os.PathLike):
    import sumolib

    p = os.fspath(path)
    if not os.path.isfile(p):
        raise NetworkError(f"no such network file: {p}")
    try:
        return sumolib.net.readNet(p)
    except Exception as exc:  # sumolib raises SAX, gzip, KeyError ... on bad files
        raise NetworkError(f"{p}: cannot read SUMO network ({type(exc).__name__}: {exc})") from None


def _direction_and_mid(shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    seg = np.diff(shape, axis=0)
    seglen = np.hypot(seg[:, 0], seg[:, 1])
    total = float(seglen.sum())
    if total <= 0.0:
        return np.zeros(2), shape[0].copy()
    cum = np.concatenate([[0.0], np.cumsum(seglen)])
    mid = np.array([np.interp(total / 2, cum, shape[:, 0]), np.interp(total / 2, cum, shape[:, 1])])
    return (shape[-1] - shape[0]) / total, mid


def _assemble(
    ids: tuple[str, ...],
    t: np.ndarray,
    h: np.ndarray,
    length: np.ndarray,
    speed: np.ndarray,
    xy: np.ndarray,
    z: np.ndarray,
    pairs: list[tuple[int, int]],
    shapes: list[np.ndarray],
    max_grade: float,
    name: str,
    n_source: int,
    excluded: dict[str, str],
) -> Network:
    """Largest SCC, CSR successors, elevation conditioning, per-edge geometry."""
    n = len(ids)
    pr = np.array(sorted(set(pairs)), dtype=np.int64).reshape(-1, 2)
    if pr.size and np.any(h[pr[:, 0]] != t[pr[:, 1]]):
        a, b = pr[np.flatnonzero(h[pr[:, 0]] != t[pr[:, 1]])[0]]
        raise NetworkError(f"connection {ids[a]} -> {ids[b]} does not join the edges at a common junction")
    g = csr_matrix((np.ones(len(pr)), (pr[:, 0], pr[:, 1])), shape=(n, n))
    ncomp, label = connected_components(g, directed=True, connection="strong")
    big = np.argmax(np.bincount(label))
    keep = np.flatnonzero(label == big)
    dropped = [ids[i] for i in np.flatnonzero(label != big)]
    remap = -np.ones(n, dtype=np.int64)
    remap[keep] = np.arange(keep.size)
    pr = remap[pr]
    pr = pr[(pr >= 0).all(axis=1)]
    order = np.lexsort((pr[:, 1], pr[:, 0]))
    pr = pr[order]
    m = keep.size
    indptr = np.zeros(m + 1, dtype=np.int64)
    np.add.at(indptr, pr[:, 0] + 1, 1)
    indptr = np.cumsum(indptr)
    t, h, length, speed = t[keep], h[keep], length[keep], speed[keep]
    # junctions: renumber the ones still in use
    used = np.unique(np.concatenate([t, h]))
    nmap = -np.ones(xy.shape[0], dtype=np.int64)
    nmap[used] = np.arange(used.size)
    t, h, xy, z = nmap[t], nmap[h], xy[used], z[used]
    span = np.maximum(length, np.hypot(*(xy[h] - xy[t]).T))  # junction centre to centre
    zc, erep = condition_elevation(z, t, h, span, max_grade)
    kept_shapes = tuple(shapes[i] if len(shapes[i]) >= 2 else np.stack([xy[t[k]], xy[h[k]]])
                        for k, i in enumerate(keep))  # fmt: skip
    geo = [_direction_and_mid(s) for s in kept_shapes]
    report = NetworkReport(
        source=name,
        edges_in_source=n_source or n,
        edges_not_for_vclass=len(excluded),
        edges_outside_largest_scc=len(dropped),
        components=int(ncomp),
        edges_kept=int(m),
        connections_kept=int(pr.shape[0]),
        dropped_examples=tuple(dropped[:10]),
        elevation=erep,
    )
    return Network(
        edge_ids=tuple(ids[i] for i in keep),
        tail=t,
        head=h,
        length_m=length,
        speed_limit_ms=speed,
        direction=np.array([d for d, _ in geo]).reshape(m, 2),
        midpoint_xy=np.array([p for _, p in geo]).reshape(m, 2),
        node_xy=xy,
        node_z=zc,
        grade_deg=edge_grade_deg(zc, t, h, length),
        succ_indptr=indptr,
        succ_indices=pr[:, 1].copy(),
        shapes=kept_shapes,
        report=report,
        name=os.path.basename(name),
        excluded={**excluded, **dict.fromkeys(dropped, SCC_DROPPED)},
    )
