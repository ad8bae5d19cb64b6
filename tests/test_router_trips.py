"""Router for real trips: '-' ids after a space, places, GeoJSON, internal lanes, regen limits, speed floor."""

from __future__ import annotations

import argparse
import gzip
import json
import math

import numpy as np
import pytest
from router_helpers import physics_router, two_way

from gbe_filters.model.environment import Environment
from gbe_filters.replay.argtypes import accept_dash_values, edge_id, join_dash_values
from gbe_filters.replay.cli import main
from gbe_filters.router import Network, Place, PlaceError, RegenLimits, Router
from gbe_filters.router.cost import coefficients
from gbe_filters.router.defaults import physics_model
from gbe_filters.router.environment import headwind, headwind_reference
from gbe_filters.router.geo import GeoRef
from gbe_filters.router.signals import expected_wait as signal_wait
from gbe_filters.router.speed import _convex_min, _cubic_min

UTM32 = "+proj=utm +zone=32 +ellps=WGS84 +datum=WGS84 +units=m +no_defs"


def _dash_net_xml() -> str:
    """Two-way street A(0,0) - B(0,100) whose edges are named like OSM reverse ways ('-7#1')."""
    lanes = {"7#1": ("A", "B", "0.00,0.00 0.00,100.00"), "-7#1": ("B", "A", "0.00,100.00 0.00,0.00")}
    edges = "".join(
        f'<edge id="{e}" from="{a}" to="{b}" priority="1">'
        f'<lane id="{e}_0" index="0" speed="13.89" length="100.00" shape="{s}"/></edge>'
        for e, (a, b, s) in lanes.items()
    )
    junctions = (
        '<junction id="A" type="dead_end" x="0.00" y="0.00" incLanes="-7#1_0" intLanes="" shape="0,0"/>'
        '<junction id="B" type="dead_end" x="0.00" y="100.00" incLanes="7#1_0" intLanes="" shape="0,100"/>'
    )
    conns = (
        '<connection from="7#1" to="-7#1" fromLane="0" toLane="0" dir="t" state="M"/>'
        '<connection from="-7#1" to="7#1" fromLane="0" toLane="0" dir="t" state="M"/>'
    )
    return (
        '<?xml version="1.0"?><net version="1.20">'
        '<location netOffset="-500000.00,-5800000.00" convBoundary="0.00,0.00,0.00,100.00" '
        f'origBoundary="10,52,10,52" projParameter="{UTM32}"/>{edges}{junctions}{conns}</net>'
    )


@pytest.fixture
def dash_net(tmp_path):
    p = tmp_path / "dash.net.xml.gz"
    p.write_bytes(gzip.compress(_dash_net_xml().encode()))
    return p


def test_join_dash_values_only_for_marked_options_and_not_for_flags():
    argv = ["--from", "-7#1", "--to", "--json", "--temp", "-5", "--", "--from", "-x"]
    got = join_dash_values(argv, {"--from", "--to"}, {"--from", "--to", "--json", "--temp"})
    assert got == ["--from=-7#1", "--to", "--json", "--temp", "-5", "--", "--from", "-x"]
    p = accept_dash_values(argparse.ArgumentParser())
    p.add_argument("--from", type=edge_id)
    p.add_argument("--temp", type=float)
    ns = p.parse_args(["--from", "-29718951#3", "--temp", "-5"])
    assert ns.__dict__ == {"from": "-29718951#3", "temp": -5.0}


def test_route_cli_takes_dash_ids_after_a_space_and_writes_lonlat_geojson(dash_net, tmp_path, capsys):
    gj = tmp_path / "route.geojson"
    rc = main(
        ["route", "--net", str(dash_net), "--from", "-7#1", "--to", "7#1", "--geojson", str(gj), "--json"]
    )
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["edges"] == ["-7#1", "7#1"] and d["from"] == "-7#1"
    doc = json.loads(gj.read_text())
    assert doc["type"] == "FeatureCollection"
    lines = {f["properties"]["route"]: f for f in doc["features"] if "edges" in f["properties"]}
    assert list(lines) == ["eco", "simple", "fastest"]  # every route the query computed
    line = lines["eco"]
    assert line["geometry"]["type"] == "LineString" and line["properties"]["energy_j"] == pytest.approx(
        d["energy_j"]
    )
    assert line["properties"]["energy_std_j"] == pytest.approx(d["energy_std_j"])
    assert lines["fastest"]["properties"]["time_s"] == pytest.approx(d["fastest_route"]["time_s"])
    lon, lat = line["geometry"]["coordinates"][0]
    # x = 0 is 500 km east of the UTM 32 false origin minus 500 km: the central meridian 9 E; y = 5800 km north
    assert lon == pytest.approx(9.0, abs=1e-6) and lat == pytest.approx(52.351, abs=0.001)
    ends = {f["properties"]["end"]: f for f in doc["features"] if f["geometry"]["type"] == "Point"}
    assert (
        ends["origin"]["properties"]["edge"] == "-7#1" and ends["destination"]["properties"]["edge"] == "7#1"
    )
    assert ends["origin"]["geometry"]["coordinates"] == line["geometry"]["coordinates"][0]
    per_edge = [f for f in doc["features"] if "order" in f["properties"]]
    assert [f["properties"]["edge"] for f in per_edge] == ["-7#1", "7#1"]
    assert per_edge[0]["properties"]["speed_ms"] == pytest.approx(d["speeds_ms"][0])
    assert per_edge[1]["properties"]["energy_j"] == pytest.approx(d["edge_energy_j"][1], abs=0.01)


def test_sumo_cli_parses_dash_ids_after_a_space():
    from gbe_filters.replay.cli import build_parser

    ns = build_parser().parse_args(["sumo", "--from", "-7#1", "--to", "-8", "--route", "-1,2"])
    assert (ns.from_edge, ns.to_edge, ns.route) == ("-7#1", "-8", "-1,2")


def test_places_snap_to_the_nearest_edge_in_xy_and_lonlat_and_far_ones_are_refused(dash_net, capsys):
    net = Network.from_sumo(dash_net)
    r = physics_router(net)
    s = r.snap(Place.xy(3.0, 40.0))
    assert s.distance_m == pytest.approx(3.0) and (s.x, s.y) == pytest.approx((0.0, 40.0))
    lon, lat = net.geo.to_lonlat(0.0, 60.0)
    s2 = r.snap(Place.lonlat(float(lon), float(lat)))
    assert s2.distance_m == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(PlaceError, match="more than the snap radius 200 m"):
        r.snap(Place.xy(500.0, 50.0))
    route = r.route(Place.xy(1.0, 10.0), Place.xy(-1.0, 90.0))
    assert route.edges[0] in ("7#1", "-7#1")
    rc = main(
        [
            "route",
            "--net",
            str(dash_net),
            "--from-xy",
            "-2,5",
            "--to-lonlat",
            f"{float(lon)},{float(lat)}",
            "--json",
        ]
    )
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["from_snap"]["distance_m"] == pytest.approx(2.0) and d["to_snap"]["distance_m"] < 0.01
    rc = main(["route", "--net", str(dash_net), "--from-xy", "900,0", "--to", "7#1"])
    err = capsys.readouterr().err
    assert rc == 2 and "snap radius" in err and err.count("\n") == 1


def test_lonlat_needs_a_projection():
    net = two_way([(0, 0), (100, 0)], [(0, 1, 13.9)])
    with pytest.raises(PlaceError, match="no geo projection"):
        physics_router(net).snap(Place.lonlat(9.0, 52.0))
    geo = GeoRef(UTM32, (-500000.0, -5800000.0))
    x, y = geo.to_xy(*geo.to_lonlat(123.0, 456.0))
    assert (float(x), float(y)) == pytest.approx((123.0, 456.0), abs=1e-6)


def test_internal_lanes_count_in_distance_time_and_energy():
    xy = [(0, 0), (500, 0), (1000, 0)]
    kw = dict(
        edge_ids=["a", "b"],
        tail=[0, 1],
        head=[1, 2],
        length_m=[500.0, 500.0],
        speed_limit_ms=[13.9, 13.9],
        node_xy=xy,
        connections=[("a", "b")],
    )
    bare = physics_router(Network.from_arrays(**kw)).route("a", "b")
    with_lane = physics_router(Network.from_arrays(**kw, internal_length_m=20.0)).route("a", "b")
    assert with_lane.internal_distance_m == 20.0
    assert with_lane.distance_m == pytest.approx(bare.distance_m + 20.0)
    assert with_lane.energy_j == pytest.approx(bare.energy_j + with_lane.internal_energy_j)
    assert with_lane.internal_energy_j == pytest.approx(bare.energy_j / 1000.0 * 20.0, rel=1e-9)  # same speed
    assert with_lane.time_s == pytest.approx(bare.time_s * 1.02)


def test_regen_limits_bound_negative_edges_and_keep_the_search_exact():
    # a 10 % downhill street: the lossless model regenerates on it
    net = two_way([(0, 0), (1000, 0), (2000, 0)], [(0, 1, 13.9), (1, 2, 13.9)], node_z=[0.0, -100.0, -100.0])
    lossless = physics_router(net)
    down = net.index("0-1")
    e0 = lossless.costs.energy_j[down]
    assert e0 < 0
    half = Router(net, physics_model(), Environment(), regen=RegenLimits(efficiency=0.5))
    v = half.costs.speed_ms[down]
    dev = float(
        half.costs.device_energy(np.array([v]), np.array([down]))[0]
    )  # HVAC: drawn whatever the link does
    road = float(half.costs.model_energy(np.array([v]), np.array([down]))[0]) - dev
    assert dev > 0 and road < 0
    assert half.costs.energy_j[down] == pytest.approx(
        dev + 0.5 * road
    )  # the link halves the road-load part only
    assert (
        half.costs.energy_j[net.index("1-0")] == lossless.costs.energy_j[net.index("1-0")]
    )  # uphill unchanged
    capped = Router(net, physics_model(), Environment(), regen=RegenLimits(max_power_w=5000.0))
    t = capped.costs.time_s[down]
    v_c = capped.costs.speed_ms[down]
    dev_c = float(capped.costs.device_energy(np.array([v_c]), np.array([down]))[0])
    assert capped.costs.energy_j[down] >= dev_c - 5000.0 * t - 1e-6
    # with a power cap the best speed is slower (more time to recover): it beats v* of the lossless model
    assert capped.costs.speed_ms[down] < lossless.costs.speed_ms[down]
    cut = Router(net, physics_model(), Environment(), regen=RegenLimits(cutoff_speed_ms=20.0))
    v_k = cut.costs.speed_ms[down]  # the street's speeds are all below the cut-off: only the devices draw
    assert cut.costs.energy_j[down] == pytest.approx(
        cut.costs.device_energy(np.array([v_k]), np.array([down]))[0]
    )
    r = half.route("0-1", "1-2")
    assert r.energy_j == pytest.approx(r.edge_energy_j.sum() + r.internal_energy_j)

    def at(k, edge):  # an edge's battery energy at the route's speed on it
        return float(half.costs.energy_at(r.speeds_ms[k : k + 1], np.array([net.index(edge)]))[0])

    assert r.edge_energy_j[1] == pytest.approx(at(1, "1-2"))
    # the lossy link also loses on speed changes (router.kinetic): the start from rest costs (1 - 0.5) of 0.5 m v^2
    start = r.edge_energy_j[0] - at(0, "0-1")
    assert start == pytest.approx(0.5 * 0.5 * half.costs.mass_kg * r.speeds_ms[0] ** 2)
    with pytest.raises(Exception, match="regen efficiency"):
        RegenLimits(efficiency=1.5)
    assert RegenLimits().lossless and RegenLimits().to_dict()["max_power_w"] is None


def test_speeds_below_the_model_floor_are_clamped_or_marked():
    net = two_way([(0, 0), (300, 0), (600, 0)], [(0, 1, 7.0), (1, 2, 4.0)])  # 0.6 x 7 = 4.2 < 5; limit 4 < 5
    r = physics_router(net, temperature_c=30.0)  # warm: the optimum is slow, at the lower bound
    v = r.costs.speed_ms
    assert v[net.index("0-1")] >= 5.0 - 1e-9  # raised to the model's floor, under the limit
    assert v[net.index("1-2")] == pytest.approx(4.0)  # limit below the floor: driven at the limit, marked
    route = r.route("0-1", "1-2")
    assert route.below_model_speed == ("1-2",)
    assert route.to_dict()["edges_below_model_speed"] == ["1-2"]


def test_saving_basis_cannot_vanish_on_a_downhill_trip():
    net = two_way(
        [(0, 0), (1000, 0), (2000, 0), (1000, 800)],
        [(0, 1, 13.9), (1, 2, 13.9), (0, 3, 22.2), (3, 2, 22.2)],
        node_z=[100.0, 0.0, 0.0, 0.0],
    )
    cmp = physics_router(net).compare("0-1", "1-2")
    assert cmp.simple.non_gravity_energy_j > 0
    assert cmp.simple.non_gravity_energy_j > abs(cmp.simple.energy_j)  # net energy is near zero or negative
    assert cmp.improvement_pct == pytest.approx(100 * cmp.saving_j / cmp.simple.non_gravity_energy_j)


def test_budget_binding_only_when_active_and_simple_route_under_the_same_budget():
    rng = np.random.default_rng(5)
    from router_helpers import random_network

    net = random_network(rng, n_nodes=8, n_streets=14)
    r = physics_router(net, temperature_c=0.0)
    free = r.route(0, 9)
    loose = r.route_with_budget(0, 9, free.time_s * 1.5)
    assert loose.unconstrained and not loose.binding
    t_min = r.fastest_time(0, 9)
    tight = r.route_with_budget(0, 9, 0.5 * (t_min + free.time_s))
    assert tight.binding and tight.route.time_s <= tight.budget_s * (1 + 1e-9)
    assert tight.to_dict()["gap_upper_bound_j"] >= 0
    sb = r.simple_route_with_budget(0, 9, 0.5 * (t_min + free.time_s))
    assert sb.over_budget or sb.route.time_s <= 0.5 * (t_min + free.time_s) * (1 + 1e-9)


def test_closed_form_speed_and_fast_coefficients_equal_the_reference():
    rng = np.random.default_rng(11)
    n = 5000
    a, b1, b2 = rng.uniform(100, 5e5, n), rng.uniform(-50, 200, n), rng.uniform(0.1, 1.0, n)
    lo = rng.uniform(1, 20, n)
    hi = lo * rng.uniform(1, 3, n)
    ref = _convex_min(a, b1, b2, np.zeros(n), np.zeros(n), lo, hi)
    assert np.abs(_cubic_min(a, b1, b2, lo, hi) - ref).max() <= 1e-9 * hi.max()
    m = physics_model()
    t, w = rng.uniform(-20, 40, n), rng.uniform(-15, 15, n)
    assert np.allclose(
        coefficients(m, t, 1300.0, w), m.coefficients(t, 1300.0, 0.0, w), rtol=1e-12, atol=1e-9
    )
    m.vehicle = m.vehicle.with_changes(air_density_law="ideal-gas")  # the drag's terms at the air's density
    assert np.allclose(
        coefficients(m, t, 1300.0, w), m.coefficients(t, 1300.0, 0.0, w), rtol=1e-12, atol=1e-9
    )
    d = rng.normal(size=(n, 2)) / rng.uniform(1, 2, (n, 1))
    env = Environment.make(10.0, 1000.0, 7.0, 123.0)
    assert np.allclose(headwind(d, env), headwind_reference(d, env), atol=1e-12)


def test_expected_signal_wait_from_the_program():
    # 60 s cycle: green 30 s, yellow 3 s, red 27 s for link 0; a random arrival meets 30 s of non-green
    phases = [("Gr", 30.0), ("yr", 3.0), ("rG", 27.0)]
    w = signal_wait(phases, 0, 0.0)
    assert w == pytest.approx(30.0**2 / (2 * 60.0))
    assert signal_wait(phases, 0, 10.0) == pytest.approx(w + 0.5 * 10.0 * (0.5 / 4.5 + 0.5 / 2.6))
    assert signal_wait([("GG", 10.0)], 1, 10.0) == 0.0 and math.isclose(signal_wait(phases, -1, 5.0), 0.0)


def test_a_vehicle_models_router_takes_its_regeneration_link():
    """A Leaf model routes with its own link (eta_t * eta_r, limit, cut-off) unless told otherwise."""
    from gbe_filters.fit.training import TrainingConfig, fit_model
    from gbe_filters.model.vehicle_file import load_preset

    veh = load_preset("leaf-ze1-62")
    leaf = fit_model(TrainingConfig(vehicle=veh, n_sets=80, n_points=30))
    net = two_way([(0, 0), (1000, 0), (2000, 0)], [(0, 1, 13.9), (1, 2, 13.9)], node_z=[0.0, -60.0, -60.0])
    env = Environment(20.0, veh.mass_range_kg[0])
    r = Router(net, leaf, env)
    assert r.regen == leaf.regen and not r.regen.lossless
    assert r.regen.efficiency == pytest.approx(veh.eta_traction * veh.eta_regen)
    free = Router(net, leaf, env, regen=RegenLimits())
    down = net.index("0-1")
    assert (
        free.costs.energy_j[down] < r.costs.energy_j[down] < 0.0
    )  # less comes back than the lossless model says
    assert r.costs.energy_j[net.index("1-0")] == pytest.approx(free.costs.energy_j[net.index("1-0")])
    r.set_regen(RegenLimits())
    assert r.regen.lossless
    r.set_regen(None)
    assert r.regen == leaf.regen


def _lossy_line() -> tuple[Network, Router]:
    """Three streets (down, level, up; three speed limits) and a router with a lossy regeneration link."""
    net = two_way(
        [(0, 0), (400, 0), (700, 0), (1500, 0)],
        [(0, 1, 13.9), (1, 2, 8.3), (2, 3, 22.2)],
        node_z=[0.0, -30.0, -30.0, -10.0],
    )
    regen = RegenLimits(efficiency=0.6, max_power_w=20e3, cutoff_speed_ms=2.0)
    return net, Router(net, physics_model(), Environment(), regen=regen)


def test_a_lossy_drivetrain_gets_the_path_speeds_that_cost_least_together():
    """Per-segment v* ignores the speed changes between segments; the route's speeds are chosen together
    (Router.chain_speeds): exactly the best of every combination of the grid's speeds, never more than v*."""
    import itertools

    net, lossy = _lossy_line()
    path = np.array([net.index(e) for e in ("0-1", "1-2", "2-3")])
    k = 3
    ve, vl = lossy.chain_speeds(path, k=k)
    chained = lossy.score(path, ve, internal_speeds=vl).energy_j
    c = lossy.costs
    arcs = net.arc_index(path[:-1], path[1:])

    def grid(seg):
        lo, hi = c.seg_lo_ms[seg], c.seg_hi_ms[seg]
        return [list(np.linspace(lo, hi, k)) + [c.seg_speed_ms[seg]] for lo, hi, seg in zip(lo, hi, seg)]

    ge, gl = grid(path), grid(net.n_edges + arcs)
    brute = min(
        lossy.score(path, np.array(e), internal_speeds=np.array(i)).energy_j
        for e in itertools.product(*ge)
        for i in itertools.product(*gl)
    )
    assert chained == pytest.approx(brute, rel=1e-12)
    route = lossy.route("0-1", "2-3")
    ve24, vl24 = lossy.chain_speeds(path)
    along = lossy.score(path, ve24, internal_speeds=vl24).energy_j
    assert along < lossy.score(path).energy_j  # here v* costs more than speeds chosen together
    assert route.energy_j == pytest.approx(along, rel=1e-12)
    lossless = physics_router(net)
    assert lossless.chain_speeds(path) is None  # v* is then the optimum: nothing couples the segments


def test_a_lossy_drivetrain_keeps_its_chosen_speeds_under_a_budget_and_on_the_front():
    """The budget, the Pareto front and the comparison drive a route at speeds chosen together, as route() does;
    no Lagrangian bound is claimed for them (it prices the speed changes per segment)."""
    net, lossy = _lossy_line()
    free = lossy.route("0-1", "2-3")
    fastest = lossy.fastest_time("0-1", "2-3")
    budget = 0.5 * (free.time_s + fastest)
    res = lossy.route_with_budget("0-1", "2-3", budget)
    assert res.route.time_s <= budget * (1 + 1e-9) and res.route.energy_j > free.energy_j
    assert res.lower_bound_j is None and res.gap_j is None and res.to_dict()["gap_meaning"].startswith("none")
    from gbe_filters.router.budget import route_speeds_for_budget

    v, vi, mu = route_speeds_for_budget(lossy, res.route.index, budget)
    assert lossy.score(res.route.index, v, internal_speeds=vi).energy_j == pytest.approx(res.route.energy_j)
    v_own, vi_own, _ = lossy.priced_speeds(res.route.index, mu)  # the per-segment speeds at that price
    own = lossy.score(res.route.index, v_own, internal_speeds=vi_own)
    assert res.route.energy_j + mu * res.route.time_s <= own.energy_j + mu * own.time_s + 1e-6 * abs(
        own.energy_j
    )
    front = lossy.pareto_front("0-1", "2-3", n_points=12)
    assert front[-1].energy_j == pytest.approx(free.energy_j)  # the energy-optimal plan ends the front
    cmp = lossy.compare("0-1", "2-3")
    assert cmp.simple.edges == cmp.greybox.edges  # one road here: at eco speeds it is the eco plan
    assert cmp.simple_at_eco_speeds.energy_j == pytest.approx(cmp.greybox.energy_j)
