"""Router network: SUMO reading, passenger filter, every component kept, internal lanes, elevations -> grades."""

from __future__ import annotations

import gzip

import numpy as np
import pytest
from router_helpers import physics_router, two_way

from gbe_filters.drivers.sumo_net import bundled_net_path
from gbe_filters.errors import InputError
from gbe_filters.router import (
    Network,
    NetworkError,
    NoPassengerEdgesError,
    UnknownEdgeError,
    UnreachableError,
)
from gbe_filters.router.elevation import condition_elevation


def _sumo_net(allow: str) -> str:
    """A hand-written two-way street A(0,0) - B(0,100) (north-south) with U-turns."""
    lanes = {
        "ab": ("0.00,0.00,0.00 0.00,100.00,5.00", 100.0),
        "ba": ("0.00,100.00,5.00 0.00,0.00,0.00", 100.0),
    }
    edges = "".join(
        f'<edge id="{e}" from="{e[0].upper()}" to="{e[1].upper()}" priority="1">'
        f'<lane id="{e}_0" index="0" allow="{allow}" speed="13.89" length="{L}" shape="{s}"/></edge>'
        for e, (s, L) in lanes.items()
    )
    junctions = (
        '<junction id="A" type="dead_end" x="0.00" y="0.00" z="0.00" incLanes="ba_0" intLanes="" shape="0,0"/>'
        '<junction id="B" type="dead_end" x="0.00" y="100.00" z="5.00" incLanes="ab_0" intLanes="" shape="0,100"/>'
    )
    conns = (
        '<connection from="ab" to="ba" fromLane="0" toLane="0" dir="t" state="M"/>'
        '<connection from="ba" to="ab" fromLane="0" toLane="0" dir="t" state="M"/>'
    )
    return (
        '<?xml version="1.0"?><net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50">'
        '<location netOffset="0.00,0.00" convBoundary="0.00,0.00,0.00,100.00" '
        'origBoundary="0.00,0.00,0.00,100.00" projParameter="!"/>'
        f"{edges}{junctions}{conns}</net>"
    )


def test_handwritten_sumo_net_is_read_with_length_speed_heading_grade(tmp_path):
    p = tmp_path / "street.net.xml.gz"
    p.write_bytes(gzip.compress(_sumo_net("passenger").encode()))
    net = Network.from_sumo(p)
    assert net.edge_ids == ("ab", "ba")
    assert net.length_m.tolist() == [100.0, 100.0]
    assert net.speed_limit_ms.tolist() == pytest.approx([13.89, 13.89])
    assert net.heading_deg.tolist() == pytest.approx([0.0, 180.0])  # ab drives north
    assert net.grade_sine.tolist() == pytest.approx([0.05, -0.05])  # 5 m over 100 m
    flat = Network.from_sumo(p, flat=True)
    assert np.all(flat.grade_sine == 0.0)


def test_net_without_passenger_edges_is_a_specific_error(tmp_path):
    p = tmp_path / "footpath.net.xml"
    p.write_text(_sumo_net("pedestrian"))
    with pytest.raises(NoPassengerEdgesError, match="no edge allows vClass 'passenger'"):
        Network.from_sumo(p)


def test_unreadable_and_missing_files_are_network_errors(tmp_path):
    bad = tmp_path / "bad.net.xml.gz"
    bad.write_bytes(gzip.compress(b"<net><edge id="))
    with pytest.raises(NetworkError, match="cannot read SUMO network"):
        Network.from_sumo(bad)
    with pytest.raises(NetworkError, match="no such network file"):
        Network.from_sumo(tmp_path / "missing.net.xml")


def _square_with_spur(spur_in: bool = False) -> Network:
    """Square 0-1-2-3 of two-way streets plus a one-way spur 3 -> 4 (or 4 -> 3): not strongly connected."""
    xy = [(0, 0), (500, 0), (500, 500), (0, 500), (-300, 500)]
    base = two_way(xy, [(0, 1, 13.9), (1, 2, 13.9), (2, 3, 13.9), (3, 0, 13.9)])
    spur = ("4-3", 4, 3) if spur_in else ("3-4", 3, 4)
    ids = [*base.edge_ids, spur[0]]
    tail = [*base.tail.tolist(), spur[1]]
    head = [*base.head.tolist(), spur[2]]
    length = [*base.length_m.tolist(), 300.0]
    speed = [*base.speed_limit_ms.tolist(), 13.9]
    return Network.from_arrays(ids, tail, head, length, speed, xy)


def test_every_component_is_kept_and_a_one_way_exit_is_routable():
    net = _square_with_spur()
    assert net.n_edges == 9  # the dead-end spur is kept: a trip may end there
    assert net.report.components == 2 and net.report.largest_component_edges == 8
    r = physics_router(net)
    route = r.route("0-1", "3-4")
    assert route.edges[0] == "0-1" and route.edges[-1] == "3-4"
    assert set(zip(route.edges[:-1], route.edges[1:], strict=True)) <= {
        (net.edge_ids[a], net.edge_ids[b]) for a, b in zip(net.arc_tail, net.succ_indices, strict=True)
    }
    with pytest.raises(UnknownEdgeError, match="unknown edge 'nope'"):
        net.index("nope")


def test_refusal_says_there_is_no_path_and_names_the_nearest_alternatives():
    net = _square_with_spur()
    r = physics_router(net)
    with pytest.raises(UnreachableError) as exc:
        r.route("3-4", "0-1")  # the spur is a dead end: nothing can be reached from it
    msg = str(exc.value)
    assert msg.startswith("no path from edge 3-4 to edge 0-1")
    assert "3-4 leads nowhere" in msg
    # 3-0 (and 0-3) have the mid point (0, 250), the nearest to 3-4's (-150, 500) of the edges reaching 0-1
    assert "nearest origin with a path to 0-1: 3-0 (292 m from 3-4)" in msg
    net_in = _square_with_spur(spur_in=True)
    with pytest.raises(UnreachableError) as exc:
        physics_router(net_in).route("0-1", "4-3")  # an entry: nothing leads into it
    msg = str(exc.value)
    assert "nearest reachable destination: 3-0 (292 m from 4-3)" in msg
    assert "no edge leads into 4-3" in msg


def test_connection_must_join_edges_at_a_junction():
    with pytest.raises(NetworkError, match="common junction"):
        Network.from_arrays(
            ["a", "b"],
            [0, 2],
            [1, 3],
            [10.0, 10.0],
            [10.0, 10.0],
            [(0, 0), (10, 0), (20, 0), (30, 0)],
            connections=[("a", "b")],
        )


def test_elevation_spike_removed_grades_limited_and_rises_telescope():
    # a chain 0-1-2-3-4 of 100 m edges; junction 2 is a +40 m OSM spike, 3-4 is a 30 % drop
    z = np.array([0.0, 2.0, 42.0, 4.0, -26.0])
    tail = np.array([0, 1, 2, 3, 1, 2, 3, 4])
    head = np.array([1, 2, 3, 4, 0, 1, 2, 3])
    span = np.full(8, 100.0)
    zc, rep = condition_elevation(z, tail, head, span, max_grade=0.15)
    assert rep.spikes_removed == 1
    assert zc[2] == pytest.approx(3.0)  # median of the neighbours 2 and 4
    grade = np.abs(zc[head] - zc[tail]) / span
    assert grade.max() <= 0.15 + 1e-5
    assert rep.raw_max_abs_grade == pytest.approx(0.40)
    # grades come from junction elevations, so a route's rises sum to its end-to-end rise
    net = Network.from_arrays(
        [f"e{i}" for i in range(8)],
        tail,
        head,
        span,
        np.full(8, 10.0),
        [(100.0 * i, 0.0) for i in range(5)],
        z,
    )
    route = [0, 1, 2, 3]
    rise = float((net.grade_sine[route] * net.length_m[route]).sum())
    assert rise == pytest.approx(net.node_z[4] - net.node_z[0], abs=1e-9)


def test_bundled_network_loads_whole_with_hill_edges():
    net = Network.from_sumo(bundled_net_path())
    assert net.report.components == 1
    assert net.report.edges_not_for_vclass == 0
    # every connection of the bundled net has its internal junction lane
    assert net.report.connections_with_internal_lanes == net.n_connections
    assert np.all(net.arcs.length_m > 0)
    assert np.abs(net.grade_sine).max() > 0.01  # the hill road goes up and down
    assert np.abs(net.grade_sine).max() < 0.05
    assert net.speed_limit_ms.min() == pytest.approx(30 / 3.6, abs=0.01)


def test_an_unknown_vclass_is_named_as_such():
    """``vclass="foo"`` said "no edge allows vClass 'foo'", as if the net lacked it; it is not one of SUMO's."""
    from gbe_filters.drivers.sumo_net import bundled_net_path
    from gbe_filters.errors import InputError
    from gbe_filters.router import Network

    with pytest.raises(InputError, match="unknown vClass 'foo'.*passenger"):
        Network.from_sumo(bundled_net_path(), vclass="foo")
    assert Network.from_sumo(bundled_net_path(), vclass="delivery").n_edges > 0  # a class SUMO knows


@pytest.mark.parametrize("bad", [-1, 0, 1.5, float("nan"), "x"])
def test_a_max_grade_that_would_flatten_or_mean_nothing_is_refused(bad):
    # max_grade=-1 flattened every edge's grade without a word
    with pytest.raises(InputError, match="max_grade must be a grade"):
        Network.from_sumo(bundled_net_path(), max_grade=bad)
    with pytest.raises(InputError, match="max_grade must be a grade"):
        Network.from_arrays(["a"], [0], [1], [100.0], [10.0], [(0.0, 0.0), (100.0, 0.0)], max_grade=bad)
