"""gbe route as route engineers use it: OD batches, the compiled network cache, SUMO route files,
every route on the map, snapping to edges with a path, ``gbe net info``."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os

import numpy as np
import pytest
from cli_run import gbe
from router_helpers import physics_router

from gbe_filters.drivers.sumo_net import bundled_net_path
from gbe_filters.router import Network, Place
from gbe_filters.router.netcache import load_network
from gbe_filters.router.places import snap, snap_ends

TOWN = str(bundled_net_path())


def _assert_same_network(a: Network, b: Network) -> None:
    for f in dataclasses.fields(Network):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y), f.name
        elif f.name == "arcs":
            for g in dataclasses.fields(x):
                u, v = getattr(x, g.name), getattr(y, g.name)
                if isinstance(u, np.ndarray):
                    assert u.dtype == v.dtype and np.array_equal(u, v), g.name
                else:
                    assert u == v, g.name
        elif f.name == "shapes":
            assert len(x) == len(y) and all(np.array_equal(s, q) for s, q in zip(x, y, strict=True))
        else:
            assert x == y, f.name


@pytest.fixture
def cache(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("GBE_CACHE_DIR", str(d))
    return d


# -- the compiled network cache -------------------------------------------------------------------


def test_a_cached_network_equals_the_one_read_from_sumo_and_is_read_without_sumolib(cache, monkeypatch):
    ref = Network.from_sumo(TOWN)
    first = load_network(TOWN)
    entries = list((cache / "nets").glob("*.npz"))
    assert len(entries) == 1
    _assert_same_network(ref, first)

    def no_sumolib(*a, **k):
        raise AssertionError("the net was read again")

    monkeypatch.setattr(Network, "from_sumo", no_sumolib)
    second = load_network(TOWN)
    _assert_same_network(ref, second)
    r1, r2 = physics_router(ref), physics_router(second)
    a, b = r1.compare("a0b0", "f5e5"), r2.compare("a0b0", "f5e5")
    assert a.greybox.edges == b.greybox.edges and a.greybox.energy_j == b.greybox.energy_j


def test_the_cache_key_follows_the_content_and_the_options_and_a_damaged_entry_is_rebuilt(cache, tmp_path):
    import gzip

    load_network(TOWN)
    (town_entry,) = (cache / "nets").glob("*.npz")
    load_network(TOWN, flat=True)
    assert len(list((cache / "nets").glob("*.npz"))) == 2  # another option, another entry
    xml = gzip.decompress(open(TOWN, "rb").read()).decode()
    edited = tmp_path / "town.net.xml"
    edited.write_text(xml.replace('speed="13.89"', 'speed="8.33"', 1))
    assert 'speed="13.89"' in xml
    net = load_network(edited)
    assert len(list((cache / "nets").glob("*.npz"))) == 3
    assert net.speed_limit_ms.min() == pytest.approx(8.33)
    for e in (cache / "nets").glob("*.npz"):
        e.write_bytes(e.read_bytes()[:100])  # truncated entries
    _assert_same_network(Network.from_sumo(TOWN), load_network(TOWN))
    assert town_entry.stat().st_size > 1000  # rewritten whole
    _assert_same_network(Network.from_sumo(TOWN), load_network(TOWN))


def test_the_cache_can_be_turned_off(tmp_path, monkeypatch):
    from gbe_filters.router import netcache

    def no_write(*a, **k):
        raise AssertionError("a cache entry was written")

    monkeypatch.setattr(netcache, "write_atomic", no_write)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("GBE_CACHE_DIR", "off")
    _assert_same_network(Network.from_sumo(TOWN), load_network(TOWN))
    monkeypatch.setenv("GBE_CACHE_DIR", str(tmp_path / "c"))
    load_network(TOWN, use_cache=False)
    assert list(tmp_path.iterdir()) == []  # neither an "off" folder nor the cache folder


# -- OD batches -------------------------------------------------------------------------------------


def _pairs(n: int) -> list[tuple[str, str]]:
    ids = Network.from_sumo(TOWN).edge_ids
    rng = np.random.default_rng(3)
    return [tuple(ids[k] for k in rng.choice(len(ids), 2, replace=False)) for _ in range(n)]


def test_a_batch_gives_each_trip_exactly_what_a_single_query_gives(tmp_path, capsys, cache):
    pairs = _pairs(6)
    od = tmp_path / "od.csv"
    lines = ["id,from,to,from_x,from_y,to_x,to_y,time_budget_s"]
    lines += [f"p{k},{a},{b},,,,," for k, (a, b) in enumerate(pairs[:4])]
    lines += [f"place,,,{410.0},{20.0},{2600.0},{1990.0},"]
    lines += [f"budget,{pairs[4][0]},{pairs[4][1]},,,,,900"]
    od.write_text("\n".join(lines) + "\n")
    code, out, err = gbe(capsys, "route", "--od", od, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert (doc["trips"], doc["routed"], doc["failed"]) == (6, 6, 0)
    rows = {r["id"]: r for r in doc["rows"]}
    singles = {f"p{k}": ["--from", a, "--to", b] for k, (a, b) in enumerate(pairs[:4])}
    singles["place"] = ["--from-xy", "410,20", "--to-xy", "2600,1990"]
    singles["budget"] = ["--from", pairs[4][0], "--to", pairs[4][1], "--time-budget", "900"]
    for rid, argv in singles.items():
        code, out, err = gbe(capsys, "route", "--net", TOWN, *argv, "--json")
        assert code == 0, err
        single = json.loads(out)
        row = dict(rows[rid])
        assert row.pop("id") == rid
        assert row == single, rid
    assert "budget" in rows["budget"] and "from_snap" in rows["place"]


def test_a_batch_counts_and_keeps_the_trips_it_cannot_route_and_writes_csv(tmp_path, capsys, cache):
    (a, b), (c, d) = _pairs(2)
    od = tmp_path / "od.csv"
    od.write_text(
        f"id,from,to,to_x,to_y\nok1,{a},{b},,\nnowhere,{c},,90000,90000\nbad-edge,{c},nosuchedge,,\nok2,{c},{d},,\n"
    )
    out_csv = tmp_path / "out.csv"
    code, out, err = gbe(capsys, "route", "--od", od, "--out", out_csv)
    assert code == 0
    assert "2 of 4 trips not routed" in err and "nowhere" in err
    table = list(csv.DictReader(io.StringIO(out_csv.read_text())))
    assert [r["id"] for r in table] == ["ok1", "nowhere", "bad-edge", "ok2"]
    assert [r["status"] for r in table] == ["ok", "error", "error", "ok"]
    assert "outside" in table[1]["error"] and "nosuchedge" in table[2]["error"]
    code, out, err = gbe(capsys, "route", "--from", c, "--to", d, "--json")
    single = json.loads(out)
    assert float(table[3]["eco_energy_j"]) == single["energy_j"]
    assert float(table[3]["fastest_time_s"]) == single["fastest_route"]["time_s"]
    assert float(table[3]["saving_pct"]) == single["simple_route"]["improvement_pct"]
    assert table[3]["budget_energy_j"] == ""
    od.write_text(f"id,from,to\nx,{a},nosuchedge\n")
    code, out, err = gbe(capsys, "route", "--od", od)
    assert code == 2 and "none of its 1 trips could be routed" in err


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("id,from,too\n1,a0b0,b0c0\n", "unknown column 'too'"),
        ("id,from,to,from_x,from_y\n1,a0b0,b0c0,1,2\n", "more than one 'from' end"),
        ("id,from,to\n1,,b0c0\n", "no 'from' end"),
        ("id,from_x,from_y,to\n1,1,,b0c0\n", "from_y is empty"),
        ("id,from_x,from_y,to\n1,1,abc,b0c0\n", "from_y is not a number"),
        ("id,from,to\n1,a0b0,b0c0\n1,b0c0,a0b0\n", "id '1' given twice"),
        ("id,from,to\n", "a header but no trips"),
        ("id,from,to,time_budget_s\n1,a0b0,b0c0,-5\n", "time_budget_s must be"),
        ("", "no header line"),
    ],
)
def test_a_bad_od_file_is_one_line_with_its_line_number(tmp_path, capsys, text, message, cache):
    od = tmp_path / "od.csv"
    od.write_text(text)
    code, out, err = gbe(capsys, "route", "--od", od)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


def test_single_query_options_are_refused_with_a_batch(tmp_path, capsys, cache):
    od = tmp_path / "od.csv"
    od.write_text("from,to\na0b0,b0c0\n")
    code, _, err = gbe(capsys, "route", "--od", od, "--from", "a0b0")
    assert code == 2 and "--from is for one query" in err
    code, _, err = gbe(capsys, "route", "--od", od, "--plot", tmp_path / "x.png")
    assert code == 2 and "--plot is for one query" in err
    code, _, err = gbe(capsys, "route", "--out", tmp_path / "x.csv")
    assert code == 2 and "--out writes the table of an --od batch" in err


# -- SUMO route files -------------------------------------------------------------------------------


def test_the_route_file_loads_in_sumolib_and_sumo_drives_the_planned_edges_and_length(
    tmp_path, capsys, cache
):
    import libsumo
    import sumolib

    rou = tmp_path / "plan.rou.xml"
    code, out, err = gbe(capsys, "route", "--rou", rou, "--json")
    assert code == 0, err
    plan = json.loads(out)
    vehicles = {v.id: v for v in sumolib.xml.parse(str(rou), "vehicle")}
    routes = {r.id: r.edges.split() for r in sumolib.xml.parse(str(rou), "route")}
    assert set(vehicles) == {"eco", "simple", "fastest"} and routes["eco"] == plan["edges"]
    params = {p.key: p.value for p in vehicles["eco"].param}
    assert [float(v) for v in params["gbe.speeds_ms"].split()] == pytest.approx(plan["speeds_ms"], abs=1e-4)
    tripinfo = tmp_path / "tripinfo.xml"
    libsumo.start(
        [
            "sumo",
            "-n",
            TOWN,
            "-r",
            str(rou),
            "--tripinfo-output",
            str(tripinfo),
            "--no-step-log",
            "--no-warnings",
        ]
    )
    try:
        followed = {v: True for v in vehicles}
        for _ in range(20000):
            if libsumo.simulation.getMinExpectedNumber() == 0:
                break
            libsumo.simulationStep()
            for v in libsumo.vehicle.getIDList():
                followed[v] &= list(libsumo.vehicle.getRoute(v)) == routes[v]
                followed[v] &= (
                    libsumo.vehicle.getRoadID(v).startswith(":") or libsumo.vehicle.getRoadID(v) in routes[v]
                )
    finally:
        libsumo.close()
    trips = {t.id: t for t in sumolib.xml.parse(str(tripinfo), "tripinfo")}
    assert set(trips) == set(vehicles) and all(followed.values())
    distances = {
        "eco": plan["distance_m"],
        "simple": plan["simple_route"]["distance_m"],
        "fastest": plan["fastest_route"]["distance_m"],
    }
    for vid, t in trips.items():
        assert float(t.routeLength) == pytest.approx(distances[vid], rel=2e-3), vid
        assert t.vaporized == "" or t.vaporized is None


# -- maps ---------------------------------------------------------------------------------------------


def test_the_plot_zooms_to_the_routes_and_marks_both_ends(cache):
    from gbe_filters.router.plot import route_figure

    net = Network.from_sumo(TOWN)
    r = physics_router(net).compare("a0b0", "b0c0")
    fig = route_figure(net, {"eco": r.greybox, "simple": r.simple})
    ax = fig.axes[0]
    xy = np.concatenate(net.shapes)
    assert np.ptp(ax.get_xlim()) < 0.5 * np.ptp(xy[:, 0])  # a 1 km route on a 3 km map
    labels = ax.get_legend_handles_labels()[1]
    assert any("A: origin" in s for s in labels) and any("B: destination" in s for s in labels)
    full = route_figure(net, {"eco": r.greybox}, zoom=False).axes[0]
    assert np.ptp(full.get_xlim()) >= np.ptp(xy[:, 0])


def test_a_batch_geojson_holds_every_trip_and_its_ends(tmp_path, capsys, dash_net_path, cache):
    od = tmp_path / "od.csv"
    od.write_text("id,from,to,to_lon,to_lat\nup,-7#1,7#1,,\ndown,7#1,,9.0,52.3507\n")
    gj = tmp_path / "all.geojson"
    code, out, err = gbe(capsys, "route", "--net", dash_net_path, "--od", od, "--geojson", gj, "--json")
    assert code == 0, err
    doc = json.loads(gj.read_text())
    kinds = [
        (f["properties"]["id"], f["properties"].get("route") or f["properties"]["end"])
        for f in doc["features"]
    ]
    assert kinds == [
        ("up", "eco"), ("up", "simple"), ("up", "fastest"), ("up", "origin"), ("up", "destination"),
        ("down", "eco"), ("down", "simple"), ("down", "fastest"), ("down", "origin"), ("down", "destination"),
    ]  # fmt: skip
    down_dest = doc["features"][-1]
    assert down_dest["geometry"]["coordinates"] == pytest.approx([9.0, 52.3507], abs=1e-6)  # the place itself
    assert (
        down_dest["properties"]["edge"] in ("7#1", "-7#1")
        and down_dest["properties"]["snap_distance_m"] < 1e-6
    )


@pytest.fixture
def dash_net_path(tmp_path):
    import gzip

    from test_router_trips import _dash_net_xml

    p = tmp_path / "dash.net.xml.gz"
    p.write_bytes(gzip.compress(_dash_net_xml().encode()))
    return p


# -- snapping to edges with a path ------------------------------------------------------------------


def test_a_place_next_to_a_dead_end_snaps_to_the_nearest_edge_that_leads_to_the_destination():
    # A street 0 -> 1 -> 2 and, 5 m from the start, an unconnected one-way stub 3 -> 4
    xy = [(0.0, 0.0), (100.0, 0.0), (200.0, 0.0), (0.0, 5.0), (50.0, 5.0)]
    net = Network.from_arrays(
        ["a", "b", "stub"],
        [0, 1, 3],
        [1, 2, 4],
        [100.0, 100.0, 50.0],
        [13.9, 13.9, 13.9],
        xy,
        connections=[("a", "b")],
    )
    place = Place.xy(10.0, 4.0)
    assert snap(net, place).edge_id == "stub"  # the nearest edge, which leads nowhere
    s, t, snaps = snap_ends(net, place, net.index("b"))
    assert net.edge_ids[s] == "a" and snaps["from"].nearer_edges_skipped == 1
    assert snaps["from"].distance_m == pytest.approx(4.0)
    r = physics_router(net).route(place, "b")
    assert r.edges == ("a", "b")
    s, t, snaps = snap_ends(net, Place.xy(10.0, 4.0), Place.xy(150.0, 1.0))
    assert (net.edge_ids[s], net.edge_ids[t]) == ("a", "b") and snaps["to"].nearer_edges_skipped == 0


# -- gbe net info -------------------------------------------------------------------------------------


def test_net_info_gives_the_extent_counts_and_the_largest_connected_part(capsys, dash_net_path, cache):
    code, out, err = gbe(capsys, "net", "info", TOWN, "--json")
    assert code == 0, err
    info = json.loads(out)
    net = Network.from_sumo(TOWN)
    assert (info["edges"], info["junctions"], info["connections"]) == (
        net.n_edges,
        len(net.node_xy),
        net.n_connections,
    )
    assert info["strongly_connected_parts"] == 1 and info["largest_part_share"] == 1.0
    xy = np.concatenate(net.shapes)
    assert info["extent_xy_m"]["x"] == [float(xy[:, 0].min()), float(xy[:, 0].max())]
    assert "extent_lonlat_deg" not in info and info["largest_part_central_edge"]["edge"] in net.edge_ids
    code, out, err = gbe(capsys, "net", "info", dash_net_path, "--json")
    info = json.loads(out)
    assert info["extent_lonlat_deg"]["lon"] == pytest.approx([9.0, 9.0], abs=1e-6)
    code, out, err = gbe(capsys, "net", "info", dash_net_path)
    assert code == 0 and "extent lon 9.000000" in out
    code, out, err = gbe(capsys, "net", "info", os.devnull)
    assert code == 2 and "Traceback" not in err


def test_a_command_run_builds_only_its_own_parser_and_help_lists_them_all():
    from gbe_filters.replay.cli import _command_of, build_parser

    assert _command_of(["-vv", "route", "--from", "a"]) == "route"
    assert _command_of(["--help"]) is None and _command_of(["nosuch", "x"]) is None
    only = build_parser("route")
    names = only._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    assert set(names) == {"route"}
    assert {"route", "net", "replay", "fleet"} <= set(build_parser()._subparsers._group_actions[0].choices)  # type: ignore[union-attr]


def test_geojson_on_a_net_without_projection_is_refused_before_routing(tmp_path, capsys, cache):
    od = tmp_path / "od.csv"
    od.write_text("from,to\na0b0,b0c0\n")
    for argv in (["--od", od], ["--from", "a0b0", "--to", "b0c0"]):
        code, _, err = gbe(capsys, "route", *argv, "--geojson", tmp_path / "x.geojson")
        assert code == 2 and "has no geo projection" in err and not (tmp_path / "x.geojson").exists()


def test_budget_rows_keep_their_eco_columns_and_odd_ids_are_refused(tmp_path, capsys, cache):
    (a, b), (c, d) = _pairs(2)
    od = tmp_path / "od.csv"
    od.write_text(f"id,from,to,time_budget_s,\nx,{a},{b},2000,\ny,{c},{d},,\n")  # a trailing comma too
    out = tmp_path / "o.csv"
    code, _, err = gbe(capsys, "route", "--od", od, "--out", out)
    assert code == 0, err
    x, y = list(csv.DictReader(io.StringIO(out.read_text())))
    code, js, _ = gbe(capsys, "route", "--from", a, "--to", b, "--time-budget", "2000", "--json")
    single = json.loads(js)
    assert (
        float(x["eco_energy_j"])
        == single["unconstrained_energy_j"]
        == single["unconstrained_route"]["energy_j"]
    )
    assert float(x["budget_energy_j"]) == single["energy_j"] and y["budget_energy_j"] == ""
    for rid in ('"a b"', '"x;y"', '"q\x01r"'):
        od.write_text(f"id,from,to\n{rid},{a},{b}\n")
        code, _, err = gbe(capsys, "route", "--od", od, "--rou", tmp_path / "r.rou.xml")
        assert code == 2 and f"{od}:2: id" in err and not (tmp_path / "r.rou.xml").exists()
    code, _, err = gbe(capsys, "route", "--timing-drift", "0.01")
    assert code == 2 and "give --depart too" in err


def test_route_file_comments_stay_well_formed_xml(tmp_path):
    import xml.dom.minidom

    from gbe_filters.router.rou import routes_xml

    r = physics_router(Network.from_sumo(TOWN)).route("a0b0", "f5e5")
    text = routes_xml([("eco", r)], mass_kg=1000.0, comment="trips---v2.csv \x01 t\udcff.csv --")
    xml.dom.minidom.parseString(text.encode())
    assert "--" not in text.split("<!--", 1)[1].split("-->", 1)[0]


def test_a_net_rewritten_while_it_is_read_is_not_cached(tmp_path, cache, monkeypatch):
    import shutil

    net = tmp_path / "town.net.xml.gz"
    shutil.copy(TOWN, net)
    read = Network.from_sumo.__func__  # type: ignore[attr-defined]

    def rewrite_during_read(cls, path, **kw):
        out = read(cls, path, **kw)
        with open(path, "ab") as fh:  # netconvert writing the file meanwhile
            fh.write(b"\0")
        return out

    monkeypatch.setattr(Network, "from_sumo", classmethod(rewrite_during_read))
    load_network(net)
    assert not list((cache / "nets").glob("*.npz"))
