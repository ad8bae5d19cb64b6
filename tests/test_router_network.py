"""Router network: SUMO reading, passenger filter, largest SCC, elevations -> grades."""

from __future__ import annotations

import gzip

import numpy as np
import pytest
from router_helpers import two_way

from gbe_filters.drivers.sumo_net import bundled_net_path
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


def test_largest_scc_kept_and_dropped_edges_reported():
    # square 0-1-2-3 of two-way streets plus a one-way spur 3 -> 4 (a dead end: not strongly connected)
    xy = [(0, 0), (500, 0), (500, 500), (0, 500), (-300, 500)]
    base = two_way(xy, [(0, 1, 13.9), (1, 2, 13.9), (2, 3, 13.9), (3, 0, 13.9)])
    ids = [*base.edge_ids, "3-4"]
    tail = [*base.tail.tolist(), 3]
    head = [*base.head.tolist(), 4]
    length = [*base.length_m.tolist(), 300.0]
    speed = [*base.speed_limit_ms.tolist(), 13.9]
    net = Network.from_arrays(ids, tail, head, length, speed, xy)
    assert net.n_edges == 8
    assert net.report.edges_outside_largest_scc == 1
    assert net.report.dropped_examples == ("3-4",)
    assert net.report.components == 2
    with pytest.raises(UnreachableError, match="outside the largest strongly connected component"):
        net.index("3-4")
    with pytest.raises(UnknownEdgeError, match="unknown edge 'nope'"):
        net.index("nope")


def test_connection_must_join_edges_at_a_junction():
    with pytest.raises(NetworkError, match="common junction"):
        Network.from_arrays(["a", "b"], [0, 2], [1, 3], [10.0, 10.0], [10.0, 10.0],
                            [(0, 0), (10, 0), (20, 0), (30, 0)], connections=[("a", "b")])  # fmt: skip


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
    net = Network.from_arrays([f"e{i}" for i in range(8)], tail, head, span, np.full(8, 10.0),
                              [(100.0 * i, 0.0) for i in range(5)], z)  # fmt: skip
    route = [0, 1, 2, 3]
    rise = float((net.grade_sine[route] * net.length_m[route]).sum())
    assert rise == pytest.approx(net.node_z[4] - net.node_z[0], abs=1e-9)


def test_bundled_network_loads_whole_with_hill_edges():
    net = Network.from_sumo(bundled_net_path())
    assert net.report.edges_outside_largest_scc == 0
    assert net.report.edges_not_for_vclass == 0
    assert np.abs(net.grade_sine).max() > 0.01  # the hill road goes up and down
    assert np.abs(net.grade_sine).max() < 0.05
    assert net.speed_limit_ms.min() == pytest.approx(30 / 3.6, abs=0.01)
