"""The road network as arrays: SUMO edges a vehicle class may use, their successors in CSR.

Vertices of the routing graph are SUMO *edges* and arcs are SUMO
*connections* (edge -> edge) that the vehicle class may use, so turn
restrictions are respected the way SUMO's own routers do.  A route is a list of
edges; its cost is the sum of its edges' costs, from and to edge included (as
``sumolib``'s ``getShortestPath`` with ``includeFromToCost=True``), plus the
cost of the *internal junction lanes* it drives between them.

Per edge the network keeps length, speed limit, the mean unit tangent of its
shape (for the wind component), mid point (for local fields), and the grade
from the junction elevations (see :mod:`~gbe_filters.router.elevation`).  Per arc it keeps the
internal lane chain SUMO drives through the junction (``via`` lanes of the
connection; of several lane-to-lane connections the shortest chain, as
sumolib's ``getInternalPath``): its length, speed limit and mean tangent.
Internal lanes lie inside one junction, so they carry no rise.  An arc through
a traffic light also keeps its light (:attr:`Network.signals`, the programs
as :mod:`.signals` reads them), the connection's link index and the
*expected signal wait* of a car arriving at a random time
(:func:`.signals.expected_wait`); with the HVAC power that wait costs energy
(:mod:`.cost`).

Every edge open to the vehicle class is kept, whatever strongly connected
component it is in (a one-way entry can start a trip, an exit end one); a query
between edges with no path says so (:mod:`~gbe_filters.router.router`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from functools import cached_property

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components

from gbe_filters.checks import number
from gbe_filters.errors import InputError, NetworkError, NoPassengerEdgesError, UnknownEdgeError
from gbe_filters.router.elevation import (
    DEFAULT_MAX_GRADE,
    ElevationReport,
    condition_elevation,
    edge_grade_deg,
)
from gbe_filters.router.geo import GeoRef, georef_of
from gbe_filters.router.signals import SignalProgram, expected_wait, program_of

PASSENGER = "passenger"


@dataclass(frozen=True)
class NetworkReport:
    """How the routing network was derived from its source."""

    source: str
    vclass: str
    edges_in_source: int
    edges_not_for_vclass: int
    edges_kept: int
    connections_kept: int
    connections_with_internal_lanes: int
    components: int
    largest_component_edges: int
    elevation: ElevationReport | None = None

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ArcGeometry:
    """Internal junction lanes per arc, in CSR order (arrays of shape (n_connections,))."""

    length_m: np.ndarray
    speed_limit_ms: np.ndarray
    direction: np.ndarray  # (m, 2) mean unit tangent (zero when there is no internal lane)
    midpoint_xy: np.ndarray  # (m, 2)
    via: tuple[tuple[str, ...], ...]  # internal edge ids driven, in order
    signal_wait_s: np.ndarray  # expected wait at a traffic light (0 elsewhere)
    signal: np.ndarray  # index into Network.signals of the arc's traffic light, -1 for none
    signal_link: np.ndarray  # the connection's link index in that program, -1 for none
    link_state: (
        np.ndarray
    )  # SUMO's link state letter of the connection ("M" major, "m" minor, "=" equal, "s" stop ...)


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
    arcs : :class:`ArcGeometry` of the internal lanes of each arc (CSR order)
    shapes : tuple of (k, 2) arrays (plotting, snapping, GeoJSON)
    geo : :class:`~.geo.GeoRef` of nets with a projection, else None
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
    arcs: ArcGeometry
    shapes: tuple[np.ndarray, ...]
    report: NetworkReport
    name: str = "network"
    geo: GeoRef | None = None
    excluded: dict[str, str] = field(default_factory=dict, repr=False)
    signals: tuple[SignalProgram, ...] = ()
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
    def _arc_keys(self) -> np.ndarray:
        return self.arc_tail * self.n_edges + self.succ_indices  # sorted: CSR rows, heads sorted in a row

    def arc_index(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Arc index of each connection a[i] -> b[i] (all must exist)."""
        key = np.asarray(a, dtype=np.int64) * self.n_edges + np.asarray(b, dtype=np.int64)
        k = np.searchsorted(self._arc_keys, key)
        ok = (k < self.n_connections) & (self._arc_keys[np.minimum(k, self.n_connections - 1)] == key)
        if not np.all(ok):
            i = int(np.flatnonzero(~ok)[0])
            raise NetworkError(
                f"no connection {self.edge_ids[int(np.atleast_1d(a)[i])]} -> "
                f"{self.edge_ids[int(np.atleast_1d(b)[i])]}"
            )
        return k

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
        """Index of an edge id; raises :class:`~gbe_filters.errors.UnknownEdgeError`."""
        if isinstance(edge, int | np.integer) and not isinstance(edge, bool):
            if 0 <= int(edge) < self.n_edges:
                return int(edge)
            raise UnknownEdgeError(f"edge index {edge} out of range (network has {self.n_edges} edges)")
        k = self._index.get(str(edge))
        if k is not None:
            return k
        why = self.excluded.get(str(edge))
        if why is not None:
            raise UnknownEdgeError(f"edge {edge!r} of {self.name} is {why}")
        raise UnknownEdgeError(f"unknown edge {edge!r} (not in {self.name})")

    def csr(self, data: np.ndarray | None = None) -> csr_matrix:
        """The successor graph as a scipy CSR matrix (arc weights ``data``, default 1)."""
        d = np.ones(self.n_connections) if data is None else data
        return csr_matrix((d, self.succ_indices, self.succ_indptr), shape=(self.n_edges, self.n_edges))

    @cached_property
    def _reverse_csr(self) -> csr_matrix:
        return self.csr().T.tocsr()

    def reachable_from(self, src: int) -> np.ndarray:
        """Indices of the edges a route from edge ``src`` can reach (``src`` included)."""
        return np.sort(breadth_first_order(self.csr(), int(src), directed=True, return_predecessors=False))

    def reaching(self, dst: int) -> np.ndarray:
        """Indices of the edges from which a route reaches edge ``dst`` (``dst`` included)."""
        return np.sort(
            breadth_first_order(self._reverse_csr, int(dst), directed=True, return_predecessors=False)
        )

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
        internal_length_m: Sequence[float] | float = 0.0,
        geo: GeoRef | None = None,
    ) -> Network:
        """A network from plain arrays (straight edges between junctions).

        ``connections`` are (from edge, to edge) pairs by index or id; the
        default allows every turn ``head[a] == tail[b]`` (U-turns included).
        Each connection must join the two edges at a common junction.
        ``internal_length_m`` is the length of the junction lane of each
        connection (one value for all, or one per connection in the order
        given); its speed limit is the smaller of the two edges' limits.
        """
        max_grade = _max_grade(max_grade)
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
        il = np.broadcast_to(np.asarray(internal_length_m, dtype=float), (len(pairs),))
        if not np.all(np.isfinite(il) & (il >= 0)):
            raise NetworkError("internal lane lengths must be finite and >= 0")
        arcs = [
            _Arc(a, b, float(lz), float(min(speed[a], speed[b])), xy[h[a]][None, :].repeat(2, 0), ())
            for (a, b), lz in zip(pairs, il, strict=True)
        ]
        shapes = [np.stack([xy[t[i]], xy[h[i]]]) for i in range(n)]
        return _assemble(
            ids, t, h, length, speed, xy, z, arcs, shapes, max_grade, name, n, {}, geo, PASSENGER
        )

    @classmethod
    def from_sumo(
        cls,
        path: str | os.PathLike,
        vclass: str = PASSENGER,
        max_grade: float = DEFAULT_MAX_GRADE,
        flat: bool = False,
    ) -> Network:
        """Read a SUMO ``.net.xml`` / ``.net.xml.gz`` with sumolib.

        Keeps the non-internal edges with a lane that allows ``vclass``, the
        connections between them that ``vclass`` may use (sumolib's
        ``getAllowedOutgoing``) and their internal lanes.  ``flat=True``
        ignores elevations (grade 0 everywhere, as in the paper's case study).
        """
        from sumolib.net.lane import SUMO_VEHICLE_CLASSES, is_vehicle_class

        max_grade = _max_grade(max_grade)
        if not is_vehicle_class(vclass):
            raise InputError(f"unknown vClass {vclass!r} (SUMO's: {', '.join(sorted(SUMO_VEHICLE_CLASSES))})")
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

        programs: dict = {}
        t = np.array([node(e.getFromNode()) for e in edges], dtype=np.int64)
        h = np.array([node(e.getToNode()) for e in edges], dtype=np.int64)
        xyz = np.array(coords, dtype=float)
        arcs = [
            _internal_arc(net, i, idx[e2.getID()], conns, xyz[h[i], :2], programs)
            for i, e in enumerate(edges)
            for e2, conns in e.getAllowedOutgoing(vclass).items()
            if e2.getID() in idx
        ]
        z = np.zeros(len(coords)) if flat else xyz[:, 2]
        shapes = [np.asarray(e.getShape(True), dtype=float).reshape(-1, 2) for e in edges]
        return _assemble(
            tuple(idx),
            t,
            h,
            np.array([e.getLength() for e in edges], dtype=float),
            np.array([e.getSpeed() for e in edges], dtype=float),
            xyz[:, :2],
            z,
            arcs,
            shapes,
            max_grade,
            str(path),
            len(all_edges),
            {e.getID(): f"not open to vClass {vclass!r}" for e in all_edges if e.getID() not in idx},
            georef_of(net),
            vclass,
            tuple(p for k, p in sorted(programs.values(), key=lambda kp: kp[0]) if k >= 0),
        )


@dataclass(frozen=True)
class _Arc:
    a: int
    b: int
    length_m: float
    speed_ms: float
    shape: np.ndarray  # (k, 2)
    via: tuple[str, ...]
    wait_s: float = 0.0
    signal: int = -1
    link: int = -1
    state: str = "M"


def _internal_arc(net, a: int, b: int, conns, junction_xy: np.ndarray, programs: dict) -> _Arc:
    """The shortest internal lane chain of the lane-to-lane connections of one edge pair.

    ``programs`` maps traffic-light ids to (index, :class:`~.signals.SignalProgram`), filled as met.
    """
    best: _Arc | None = None
    for c in conns:
        lane_id = c.getViaLaneID()
        length, speed, pts, via = 0.0, np.inf, [], []
        while lane_id:
            lane = net.getLane(lane_id)
            length += lane.getLength()
            speed = min(speed, lane.getSpeed())
            pts.extend(lane.getShape())
            via.append(lane.getEdge().getID())
            out = lane.getOutgoing()
            lane_id = out[0].getViaLaneID() if out else ""
        if not via:
            continue
        if best is None or length < best.length_m:
            k, link, wait = _signal(net, c, speed, programs)
            best = _Arc(
                a,
                b,
                length,
                speed,
                np.asarray(pts, dtype=float).reshape(-1, 2),
                tuple(via),
                wait,
                k,
                link,
                str(c.getState() or "M")[:1],
            )
    if best is None:  # no internal lane (nets built without them): the junction costs nothing
        best = _Arc(a, b, 0.0, float(conns[0].getFrom().getSpeed()), junction_xy[None, :].repeat(2, 0), ())
    return best


def _signal(net, conn, speed: float, programs: dict) -> tuple[int, int, float]:
    """(program index, link index, expected wait) of a connection; (-1, -1, 0) without a traffic light."""
    tls = conn.getTLSID()
    if not tls:
        return -1, -1, 0.0
    if tls not in programs:
        prog = program_of(net, tls)
        programs[tls] = (sum(k >= 0 for k, _ in programs.values()), prog) if prog is not None else (-1, None)
    k, prog = programs[tls]
    if k < 0:
        return -1, -1, 0.0
    link = int(conn.getTLLinkIndex())
    return k, link, expected_wait(prog, link, speed)


def _read_sumolib(path: str | os.PathLike):
    import sumolib

    p = os.fspath(path)
    if not os.path.isfile(p):
        raise NetworkError(f"no such network file: {p}")
    try:
        return sumolib.net.readNet(p, withInternal=True, withPrograms=True)
    except Exception as exc:  # sumolib raises SAX, gzip, KeyError ... on bad files
        raise NetworkError(f"{p}: cannot read SUMO network ({type(exc).__name__}: {exc})") from None


def direction_and_mid(shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean unit tangent (chord / shape length) and the point half way along a polyline (k, 2)."""
    seg = np.diff(shape, axis=0)
    seglen = np.hypot(seg[:, 0], seg[:, 1])
    total = float(seglen.sum())
    if total <= 0.0:
        return np.zeros(2), shape[0].copy()
    cum = np.concatenate([[0.0], np.cumsum(seglen)])
    mid = np.array([np.interp(total / 2, cum, shape[:, 0]), np.interp(total / 2, cum, shape[:, 1])])
    return (shape[-1] - shape[0]) / total, mid


def _arc_geometry(arcs: list[_Arc]) -> ArcGeometry:
    geo = [direction_and_mid(a.shape) for a in arcs]
    m = len(arcs)
    return ArcGeometry(
        length_m=np.array([a.length_m for a in arcs], dtype=float),
        speed_limit_ms=np.array([a.speed_ms for a in arcs], dtype=float),
        direction=np.array([d for d, _ in geo], dtype=float).reshape(m, 2),
        midpoint_xy=np.array([p for _, p in geo], dtype=float).reshape(m, 2),
        via=tuple(a.via for a in arcs),
        signal_wait_s=np.array([a.wait_s for a in arcs], dtype=float),
        signal=np.array([a.signal for a in arcs], dtype=np.int64),
        signal_link=np.array([a.link for a in arcs], dtype=np.int64),
        link_state=np.array([a.state for a in arcs], dtype="<U1"),
    )


def _max_grade(x: float) -> float:
    """The steepest grade kept (``|dz / L|``, a fraction in (0, 1]; 0 or less would flatten every edge)."""
    return number(x, "max_grade", lo=0.0, hi=1.0, lo_open=True, must="a grade |dz/L| in (0, 1] (0.15 = 15 %)")


def _assemble(
    ids: tuple[str, ...],
    t: np.ndarray,
    h: np.ndarray,
    length: np.ndarray,
    speed: np.ndarray,
    xy: np.ndarray,
    z: np.ndarray,
    arcs: list[_Arc],
    shapes: list[np.ndarray],
    max_grade: float,
    name: str,
    n_source: int,
    excluded: dict[str, str],
    geo: GeoRef | None,
    vclass: str,
    signals: tuple[SignalProgram, ...] = (),
) -> Network:
    """CSR successors with their internal lanes, components, elevation conditioning, geometry."""
    n = len(ids)
    uniq: dict[tuple[int, int], _Arc] = {}
    for arc in arcs:
        uniq.setdefault((arc.a, arc.b), arc)
    arcs = [uniq[k] for k in sorted(uniq)]  # CSR order: by tail, then head
    pr = np.array([(a.a, a.b) for a in arcs], dtype=np.int64).reshape(-1, 2)
    if pr.size and np.any(h[pr[:, 0]] != t[pr[:, 1]]):
        a, b = pr[np.flatnonzero(h[pr[:, 0]] != t[pr[:, 1]])[0]]
        raise NetworkError(f"connection {ids[a]} -> {ids[b]} does not join the edges at a common junction")
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.add.at(indptr, pr[:, 0] + 1, 1)
    indptr = np.cumsum(indptr)
    g = csr_matrix((np.ones(len(pr)), pr[:, 1], indptr), shape=(n, n))
    ncomp, label = connected_components(g, directed=True, connection="strong")
    span = np.maximum(length, np.hypot(*(xy[h] - xy[t]).T))  # junction centre to centre
    zc, erep = condition_elevation(z, t, h, span, max_grade)
    shapes_t = tuple(s if len(s) >= 2 else np.stack([xy[t[k]], xy[h[k]]]) for k, s in enumerate(shapes))
    g2 = [direction_and_mid(s) for s in shapes_t]
    ageo = _arc_geometry(arcs)
    report = NetworkReport(
        source=name,
        vclass=vclass,
        edges_in_source=n_source or n,
        edges_not_for_vclass=len(excluded),
        edges_kept=int(n),
        connections_kept=int(pr.shape[0]),
        connections_with_internal_lanes=int(np.count_nonzero(ageo.length_m > 0)),
        components=int(ncomp),
        largest_component_edges=int(np.bincount(label).max()),
        elevation=erep,
    )
    return Network(
        edge_ids=ids,
        tail=t,
        head=h,
        length_m=length,
        speed_limit_ms=speed,
        direction=np.array([d for d, _ in g2]).reshape(n, 2),
        midpoint_xy=np.array([p for _, p in g2]).reshape(n, 2),
        node_xy=xy,
        node_z=zc,
        grade_deg=edge_grade_deg(zc, t, h, length),
        succ_indptr=indptr,
        succ_indices=pr[:, 1].copy(),
        arcs=ageo,
        shapes=shapes_t,
        report=report,
        name=os.path.basename(name),
        geo=geo,
        excluded=excluded,
        signals=signals,
    )
