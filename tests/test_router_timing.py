"""Traffic-light clocks and routes timed for a departure (gbe_filters.router.signals / .timing)."""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
import re

import numpy as np
import pytest
from router_helpers import physics_router

from gbe_filters.errors import InputError, RouterError
from gbe_filters.replay.cli import main
from gbe_filters.router import Network
from gbe_filters.router.signals import GREEN, SignalClock, SignalProgram, expected_wait
from gbe_filters.router.timing import CAR_LENGTH_M, drive

FIXED = SignalProgram("j", ("Gr", "yr", "rG", "ry"), (20.0, 3.0, 30.0, 3.0), (20.0, 3.0, 30.0, 3.0))


def test_clock_counts_phases_from_the_offset_as_sumo_does():
    prog = dataclasses.replace(FIXED, offset_s=10.0)
    clock = SignalClock([prog])
    # SUMO (measured with libsumo on a Monaco light): at t = 0 an offset-10 program is 10 s before its cycle's end
    assert clock.phase(0, 0.0)[0] == 2 and clock.phase(0, 0.0)[2] == pytest.approx(7.0)
    assert [clock.state(0, 0, t) for t in (9.9, 10.0, 29.9, 30.0, 33.0)] == ["r", "G", "G", "y", "r"]
    assert clock.state(0, 0, 10.0 + 56.0 * 7) == "G"  # periodic
    assert clock.state(0, 5, 40.0) == "G"  # a link beyond the state string is not controlled


def test_actuated_green_holds_for_the_car_and_shifts_the_cycle():
    prog = SignalProgram(
        "a", ("Gr", "yr", "rG", "ry"), (5.0, 3.0, 5.0, 3.0), (50.0, 3.0, 50.0, 3.0), actuated=True
    )
    clock = SignalClock([prog])
    assert clock.state(0, 0, 4.9) == "G" and clock.state(0, 0, 5.1) == "y"  # no car: minimum durations
    clock.hold(0, 0, 4.0)  # the car passes the detector at 4 s: green until 4 + max-gap
    assert clock.state(0, 0, 6.9) == "G" and clock.state(0, 0, 7.1) == "y"
    assert clock.state(0, 1, 10.5) == "G"  # the rest of the cycle moved by 2 s
    assert clock.state(0, 1, 13.5) == "G" and clock.state(0, 1, 15.5) == "y"  # unshifted: "y" at 13.5
    assert clock.state(0, 0, 16.0 + 2.0 + 0.5) == "G"  # next cycle
    clock.hold(0, 1, 7.5)  # the car's link is red in this phase: no hold
    assert clock.state(0, 0, 7.6) == "y"
    fixed = SignalClock([FIXED])
    fixed.hold(0, 0, 19.0)  # a fixed program never holds
    assert fixed.state(0, 0, 20.5) == "y"


def test_actuated_hold_is_capped_at_the_phase_maximum():
    prog = SignalProgram("a", ("Gr", "rG"), (5.0, 5.0), (6.0, 5.0), actuated=True, max_gap_s=3.0)
    clock = SignalClock([prog])
    clock.hold(0, 0, 4.5)  # would hold to 7.5; the phase may last 6 s
    assert clock.state(0, 0, 5.9) == "G" and clock.state(0, 0, 6.1) == "r"
    again = SignalClock([prog])
    again.hold(0, 0, 4.5)
    again.hold(0, 0, 5.5)  # a second detection during the hold: still at most 6 s
    assert again.state(0, 0, 5.9) == "G" and again.state(0, 0, 6.1) == "r" and again.state(0, 0, 7.9) == "r"


def test_expected_wait_accepts_a_program_or_phase_list():
    phases = [("Gr", 20.0), ("yr", 3.0), ("rG", 30.0), ("ry", 3.0)]
    w = expected_wait(FIXED, 0, 0.0)
    assert w == pytest.approx(36.0**2 / (2 * 56.0))  # yellow 3 + red 30 + red 3 in a 56 s cycle
    assert expected_wait(phases, 0, 0.0) == w and expected_wait(None, 0, 5.0) == 0.0
    assert set("Gg") <= GREEN and "y" not in GREEN and "r" not in GREEN


def _line(lengths=(400.0, 300.0), limit=13.89, internal=10.0) -> Network:
    """Three junctions in a row, two edges one way (a light can sit between them)."""
    x = np.concatenate([[0.0], np.cumsum(lengths)])
    return Network.from_arrays(
        ["a", "b"],
        [0, 1],
        [1, 2],
        list(lengths),
        [limit, limit],
        [(float(v), 0.0) for v in x],
        connections=[("a", "b")],
        internal_length_m=internal,
    )


def _with_light(net: Network, prog: SignalProgram, link: int = 0) -> Network:
    arcs = dataclasses.replace(net.arcs, signal=np.array([0]), signal_link=np.array([link]))
    return dataclasses.replace(net, arcs=arcs, signals=(prog,))


def _drive(net: Network, depart: float = 0.0, v: float = 13.89, **kw):
    return drive(net, np.array([0, 1]), np.array([0]), np.array([v, v]), np.array([v]), depart, **kw)


def test_free_drive_costs_the_start_and_the_stop_at_the_end():
    net = _line()
    td = _drive(net)
    v, a, b = 13.89, 2.6, 4.5
    assert td.cruise_time_s == pytest.approx(710.0 / v)
    # from rest at a, to rest at b (SUMO's departPos="base": the car starts its length into the first edge)
    ideal = (710.0 - CAR_LENGTH_M) / v + v / (2 * a) + v / (2 * b)
    assert td.time_s == pytest.approx(ideal, abs=0.6)
    assert td.distance_m == pytest.approx(710.0 - CAR_LENGTH_M)
    assert td.light_arcs.size == 0 and td.wait_s.size == 0


def test_red_light_wait_is_the_rest_of_the_red():
    # the car reaches the line at ~ 31.6 s; its link is red from 20 s to 56 s
    net = _with_light(_line(), FIXED)
    td = _drive(net, record=True)
    assert td.stopped.tolist() == [True]
    assert 31.0 < td.arrive_s[0] < 34.0
    assert td.wait_s[0] == pytest.approx(56.0 - td.arrive_s[0], abs=1.5)
    prof = td.profile
    line = 400.0
    assert prof[:, 1].max() == pytest.approx(710.0, abs=0.1)
    before = prof[prof[:, 0] < 56.0]
    assert before[:, 1].max() < line  # it does not pass the red light
    # departing 24 s later it meets the next green and does not stop
    late = _drive(net, depart=24.5)
    assert late.stopped.tolist() == [False] and late.wait_s[0] == 0.0
    assert late.time_s < td.time_s - 15.0


def _time_at(td, x: float) -> float:
    p = td.profile
    return float(np.interp(x, p[:, 1], p[:, 0]))


def test_actuated_light_holds_green_for_the_car_at_its_detector():
    v = 10.0
    free = _drive(_with_light(_line(), SignalProgram("g", ("G",), (60.0,), (60.0,))), v=v, record=True)
    t_det = _time_at(free, 400.0 - 2.0 * 13.89)  # detector 2 s at the lane's limit before the line
    phases = (("rG", t_det - 3.0), ("Gr", 3.5), ("yr", 3.0), ("rG", 20.0))  # link 0 green until t_det + 0.5
    states, dur = tuple(p for p, _ in phases), tuple(d for _, d in phases)
    act = SignalProgram("a", states, dur, (dur[0], 50.0, 3.0, 20.0), actuated=True)
    held = _drive(_with_light(_line(), act), v=v)
    fixed = _drive(_with_light(_line(), SignalProgram("f", states, dur, dur)), v=v)
    assert held.stopped.tolist() == [False] and fixed.stopped.tolist() == [True]
    assert fixed.time_s > held.time_s + 10.0


def test_yellow_stops_a_car_that_can_brake_and_not_one_that_cannot():
    free = _drive(_with_light(_line(), SignalProgram("g", ("G",), (60.0,), (60.0,))), record=True)
    t_far, t_near = (
        _time_at(free, 400.0 - 40.0),
        _time_at(free, 400.0 - 8.0),
    )  # stopping distance ~ 21 m + reaction

    def with_yellow_at(t_y: float):
        prog = SignalProgram("y", ("G", "y", "r"), (t_y, 3.0, 40.0), (t_y, 3.0, 40.0))
        return _drive(_with_light(_line(), prog), record=True)

    assert with_yellow_at(t_far).stopped.tolist() == [True]
    assert with_yellow_at(t_near).stopped.tolist() == [False]


def test_a_car_at_the_line_starts_one_step_after_green():
    prog = SignalProgram("r", ("r", "G"), (60.0, 60.0), (60.0, 60.0))  # red until 60 s
    for step in (0.0, 0.2, 0.5):
        td = _drive(_with_light(_line(), prog), record=True, step_s=step)
        p = td.profile
        moving = p[(p[:, 0] > 40.0) & (p[:, 2] > 0.05), 0]
        assert moving[0] == pytest.approx(60.0 + step, abs=0.11)


def test_a_short_first_edge_does_not_run_the_red_light():
    prog = SignalProgram("r", ("r", "G"), (60.0, 60.0), (60.0, 60.0))
    for first in (0.2, 4.0, 6.5):
        td = _drive(_with_light(_line(lengths=(first, 300.0)), prog), record=True)
        assert td.stopped.tolist() == [True] and td.wait_s[0] > 50.0
        assert td.profile[td.profile[:, 0] < 60.0, 1].max() <= first  # it waits at the line


def test_drive_rejects_bad_steps_and_passes_several_junctions_in_one_step():
    net = _with_light(_line(), FIXED)
    for bad in ({"dt": 0.0}, {"dt": -1.0}, {"decel": 0.0}, {"accel": math.nan}, {"step_s": -0.1}):
        with pytest.raises(InputError):
            _drive(net, **bad)
    short = _line(lengths=(100.0, 0.1), internal=0.1)  # the internal lane and the last edge within one step
    td = _drive(_with_light(short, SignalProgram("g", ("G",), (60.0,), (60.0,))), dt=1.0)
    assert np.all(np.isfinite(td.arrive_s))


def test_a_link_that_is_never_green_is_refused():
    net = _with_light(_line(), SignalProgram("x", ("rG",), (30.0,), (30.0,)))
    with pytest.raises(RouterError, match="gives link 0 no green per cycle"):
        _drive(net)


def test_minor_link_slows_the_car_to_see_its_foes():
    base = _line()
    minor = dataclasses.replace(base, arcs=dataclasses.replace(base.arcs, link_state=np.array(["m"])))
    stop = dataclasses.replace(base, arcs=dataclasses.replace(base.arcs, link_state=np.array(["s"])))
    t0, t1, t2 = (_drive(n, record=True) for n in (base, minor, stop))
    assert t0.time_s < t1.time_s < t2.time_s
    near = t1.profile[(t1.profile[:, 1] > 380.0) & (t1.profile[:, 1] < 400.0), 2]
    assert near.size and near.min() < 7.0  # slows to see the foes 4.5 m ahead (free: 13.89 m/s)
    assert (
        t2.profile[(t2.profile[:, 1] > 390.0) & (t2.profile[:, 1] < 401.0), 2].min() < 0.1
    )  # halts at the stop sign


def test_router_timed_route_books_the_device_power_over_the_drive():
    net = _with_light(_line(), FIXED)
    router = physics_router(net, temperature_c=-5.0, mass_kg=1000.0)
    route = router.route("a", "b")
    c = router.costs
    assert route.signal_wait_s == pytest.approx(c.seg_wait_s[net.n_edges])  # the search's expected wait
    timed = router.timed(route, 0.0)
    seg = np.array([0, net.n_edges, 1])
    vs = np.array([route.speeds_ms[0], route.internal_speeds_ms[0], route.speeds_ms[1]])
    p_dev = c.seg_beta[seg, 0] / c.unit_distance_m
    assert np.allclose(p_dev, p_dev[0]) and p_dev[0] > 0  # one temperature: one HVAC power
    booked = float((p_dev * c.seg_length_m[seg] / vs).sum() + p_dev[1] * c.seg_wait_s[net.n_edges])
    assert timed.energy_j - route.energy_j == pytest.approx(p_dev[0] * timed.time_s - booked, rel=1e-3)
    assert timed.signal_wait_s == pytest.approx(float(timed.departure.wait_s.sum()))
    assert timed.edges == route.edges and np.array_equal(timed.speeds_ms, route.speeds_ms)
    # lossless car: only device energy moved, so the non-gravity energy moved by as much; the parts add up
    assert timed.non_gravity_energy_j - route.non_gravity_energy_j == pytest.approx(
        timed.energy_j - route.energy_j
    )
    assert float(timed.edge_energy_j.sum()) + timed.internal_energy_j == pytest.approx(timed.energy_j)
    assert timed.internal_time_s < timed.time_s
    # its std is that of the energy it prints (a prior: parameters and the trip term sqrt(3) x 5 % of it)
    s = math.sqrt(3.0) * 0.05
    for r in (route, timed):
        assert r.energy_std_j == pytest.approx(math.hypot(r.parameter_std_j, s * r.energy_j), rel=1e-12)
    assert timed.energy_std_j > route.energy_std_j
    again = router.timed(timed, 0.0)  # re-timing a timed route is the same as timing it once
    assert again.energy_j == pytest.approx(timed.energy_j) and again.time_s == timed.time_s
    assert router.route("a", "b", depart_s=24.5).time_s < timed.time_s
    # the spread: at 40 s the car meets the green well inside it; at 46 s it arrives as the light turns
    calm, edge = router.timed(route, 40.0), router.timed(route, 46.0)
    assert calm.departure_range[1] - calm.departure_range[0] < 0.5
    lo, hi, e_lo, e_hi, spread, far, knife = edge.departure_range
    assert spread == 1.5 and lo <= edge.time_s <= hi and hi - lo > 30.0 and e_hi > e_lo
    assert far == pytest.approx(1.5 + 0.02 * edge.time_s)  # the pace error grows with the drive
    assert (
        knife and edge.to_dict()["departure"]["knife_edge"] and not calm.to_dict()["departure"]["knife_edge"]
    )
    assert router.timed(route, 46.0, spread_s=0.0, drift=0.0).departure_range is None
    # a light switching within the pace error of a long drive is caught though the departure is exact
    assert router.timed(route, 46.0, spread_s=0.0).departure_range[1] - lo > 30.0
    assert timed.speed_change_energy_j == 0.0 == route.speed_change_energy_j  # the paper's car is lossless
    d = timed.to_dict()["departure"]
    assert d["lights"][0]["tls"] == "j" and d["stops"] == 1 and json.dumps(d)
    for bad in (-1.0, math.nan, math.inf, "soon", 1e9):
        with pytest.raises(InputError):
            router.timed(route, bad)


def _tls_states(path, seconds: int) -> dict[str, list[str]]:
    libsumo = pytest.importorskip("libsumo")
    if libsumo.simulation.isLoaded():
        libsumo.close()
    libsumo.start(["sumo", "-n", str(path), "--step-length", "1", "--no-step-log", "--no-warnings"])
    try:
        ids = libsumo.trafficlight.getIDList()
        out: dict[str, list[str]] = {i: [] for i in ids}
        for _ in range(seconds):
            # a step from t switches the lights due at t first, then moves the cars: the state read after
            # it is what cars saw during it, the clock's state at t
            libsumo.simulationStep()
            for i in ids:
                out[i].append(libsumo.trafficlight.getRedYellowGreenState(i))
        return out
    finally:
        libsumo.close()


def _lights_net(tmp_path) -> tuple[object, list[str]]:
    """The bundled net with every other light actuated (minDur / maxDur) and offsets on all of them."""
    from gbe_filters.drivers.sumo_net import bundled_net_path

    text = gzip.open(bundled_net_path(), "rt").read()
    logic = re.findall(r'<tlLogic id="([^"]+)" type="static" programID="0" offset="0">', text)
    assert len(logic) >= 4
    for k, tls in enumerate(logic):
        head = f'<tlLogic id="{tls}" type="static" programID="0" offset="0">'
        if k % 2:  # actuated: minDur / maxDur on the long phases
            block = text[text.index(head) : text.index("</tlLogic>", text.index(head))]
            new = re.sub(
                r'<phase duration="(2\d)"',
                lambda m, k=k: f'<phase duration="{m.group(1)}" minDur="{5 + k}" maxDur="40"',
                block.replace(head, f'<tlLogic id="{tls}" type="actuated" programID="0" offset="{3 * k}">'),
            )
            text = text.replace(block, new)
        else:
            text = text.replace(head, head.replace('offset="0"', f'offset="{7 * k + 1}"'))
    path = tmp_path / "town_lights.net.xml"
    path.write_text(text)
    return path, logic


def test_clock_matches_sumo_lights_with_offsets_and_actuated_programs(tmp_path):
    """The bundled net's lights, some made actuated and all offset, against libsumo without traffic."""
    path, logic = _lights_net(tmp_path)
    net = Network.from_sumo(path)
    assert {p.tls_id for p in net.signals} == set(logic)
    assert any(p.actuated for p in net.signals) and any(p.offset_s and not p.actuated for p in net.signals)
    sumo = _tls_states(path, 240)
    clock = SignalClock(net.signals)
    for k, prog in enumerate(net.signals):
        got = ["".join(clock.state(k, i, float(t)) for i in range(len(prog.states[0]))) for t in range(240)]
        assert got == sumo[prog.tls_id], prog.tls_id


def test_cli_depart_reports_the_lights_and_rejects_bad_times(capsys):
    rc = main(["route", "--depart", "0", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["departure"]["depart_s"] == 0.0
    assert d["time_s"] == pytest.approx(d["departure"]["time_s"])
    assert d["simple_route"]["departure"]["depart_s"] == 0.0
    assert len(d["departure"]["lights"]) >= 1
    for bad in ("-5", "nan", "1e12", "noon"):
        with pytest.raises(SystemExit) as exc:
            main(["route", "--depart", bad])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--depart" in err


@pytest.mark.parametrize("lights", ["bundled", "actuated-and-offset"])
def test_closed_loop_departs_when_the_plan_says_and_matches_it(tmp_path, lights):
    pytest.importorskip("libsumo")
    from gbe_filters.drivers.sumo_net import bundled_net_path, bundled_routes
    from gbe_filters.replay.closedloop import drive_route

    path = bundled_net_path() if lights == "bundled" else _lights_net(tmp_path)[0]
    od = bundled_routes()["od_pairs"]["diagonal"]
    net = Network.from_sumo(path)
    router = physics_router(net, temperature_c=20.0, mass_kg=1000.0)
    for depart in (0.0, 37.0):
        route = router.route(od["from"], od["to"], depart_s=depart)
        res = drive_route(router, route, path)
        assert res.arrived
        assert route.departure.light_arcs.size >= 2
        assert (
            abs(res.measured_time_s - route.time_s) < 3.0
        )  # the lights' phases were predicted, not averaged
        assert abs(res.energy_error) < 0.01


def test_closed_loop_arrives_on_a_last_edge_shorter_than_one_step():
    """Regression (Braunschweig, found by the 20-trip closed loop): the last edge is 0.2 m long, the ego
    entered and left it within one step and was reported as removed before the end of its route."""
    pytest.importorskip("libsumo")
    import os
    from pathlib import Path

    from gbe_filters.replay.closedloop import drive_route

    nets = (
        os.environ.get("GBE_REALDATA_NETS")
        or Path(__file__).resolve().parents[2] / "shared" / "realdata" / "nets"
    )
    path = Path(nets) / "brunswick.net.xml.gz"
    if not path.exists():
        pytest.skip(f"{path} not found (real networks live in ../shared)")
    net = Network.from_sumo(path, flat=True)
    assert net.length_m[net.index("951227873#2")] < 0.5
    router = physics_router(net, temperature_c=20.0, mass_kg=1000.0)
    route = router.route("511308710#3", "951227873#2", depart_s=0.0)
    res = drive_route(router, route, path)
    assert res.arrived and abs(res.distance_error) < 0.01


def test_speed_changes_cost_what_a_lossy_split_loses():
    from gbe_filters.router.timing import Drivetrain, kinetic_energy_j

    prog = SignalProgram("r", ("r", "G"), (60.0, 60.0), (60.0, 60.0))  # one stop at the light
    td = _drive(_with_light(_line(), prog), record=True)
    none = np.zeros(3)
    assert not kinetic_energy_j(td, none, 1500.0, Drivetrain(), 3).any()  # lossless: free
    train = Drivetrain(eta_t=0.9, eta_r=0.8, mass_factor=1.05)
    kin = kinetic_energy_j(td, none, 1500.0, train, 3)
    half_mv2 = 0.5 * 1.05 * 1500.0 * 13.89**2
    # two starts (depart, green) and two stops (light, end): 2 (1/eta_t - eta_r) of the kinetic energy
    assert kin.sum() == pytest.approx(2 * half_mv2 * (1 / 0.9 - 0.8), rel=0.01)
    assert kin[0] > 0  # charged where the speed changes: the first edge holds a start and a stop
    capped = kinetic_energy_j(td, none, 1500.0, dataclasses.replace(train, regen_max_w=5000.0), 3)
    cut = kinetic_energy_j(td, none, 1500.0, dataclasses.replace(train, regen_min_speed_ms=50.0), 3)
    assert kin.sum() < capped.sum() < cut.sum() == pytest.approx(2 * half_mv2 / 0.9, rel=0.01)


def test_closed_loop_of_a_lossy_car_matches_its_timed_plan():
    """A drivetrain with losses pays for every stop and slow junction; the steady model alone misses it."""
    pytest.importorskip("libsumo")
    from gbe_filters.drivers.sumo_net import bundled_net_path, bundled_routes
    from gbe_filters.fit.training import TrainingConfig, fit_model
    from gbe_filters.model.vehicle_file import load_preset as preset
    from gbe_filters.replay.closedloop import drive_route
    from gbe_filters.router import Environment, Router

    model = fit_model(TrainingConfig(vehicle=preset("leaf-ze1-62"), n_sets=120, n_points=30, seed=1))
    net = Network.from_sumo(bundled_net_path(), flat=True)
    router = Router(net, model, Environment.make(20.0, 1800.0, 0.0, "N"))
    od = bundled_routes()["od_pairs"]["diagonal"]
    expected = router.route(od["from"], od["to"])  # departure-free: expected speed changes (router.kinetic)
    timed = router.timed(expected, 0.0)
    res = drive_route(router, timed, bundled_net_path())
    assert res.arrived and not router.drivetrain().lossless
    assert abs(res.energy_error) < 0.02
    kin0, kin_arcs = router.costs.route_kinetic(
        net, expected.index, expected.arcs, expected.speeds_ms, expected.internal_speeds_ms
    )
    kinetic = kin0 + kin_arcs.sum()
    assert expected.speed_change_energy_j == pytest.approx(kinetic) and timed.speed_change_energy_j > 0
    assert kinetic > 0.05 * expected.energy_j  # what a steady-state plan would leave out
    # the departure-free plan expects the speed changes (no road load while braking, no light phases)
    assert abs(res.measured_energy_j / expected.energy_j - 1) < 0.05
    assert abs(res.measured_energy_j / (expected.energy_j - kinetic) - 1) > 0.10


def test_expected_speed_change_losses_follow_the_limits():
    from gbe_filters.router.kinetic import arc_kinetic_j, end_kinetic_j, unrecovered_j
    from gbe_filters.router.timing import Drivetrain

    v = np.array([14.0])
    free = Drivetrain()
    assert not arc_kinetic_j(free, 1500.0, v, np.array([5.0]), v, np.array([0.3]), np.array([np.inf])).any()
    cut = Drivetrain(regen_min_speed_ms=3.0)
    assert unrecovered_j(cut, 1000.0, v, np.array([0.0]))[0] == pytest.approx(
        0.5 * 1000.0 * 9.0
    )  # below 3 m/s
    assert np.isfinite(unrecovered_j(cut, 1000.0, v, np.array([0.0]))).all()
    cap = Drivetrain(regen_max_w=20e3)  # limit binds above 20 kW / (1000 kg 4.5 m/s^2) = 4.44 m/s
    vc = 20e3 / (1000.0 * 4.5)
    lost = 0.5 * 1000.0 * 14.0**2 - 0.5 * 1000.0 * vc**2 - 20e3 / 4.5 * (14.0 - vc)
    assert unrecovered_j(cap, 1000.0, v, np.array([0.0]))[0] == pytest.approx(lost)
    # the cap is on the battery's power eta_r m a v (as the plant): integrate min(0.8 m a v, 20 kW) over the stop
    cap8 = dataclasses.replace(cap, eta_r=0.8)
    vv = np.linspace(0.0, 14.0, 200_001)
    battery = float(np.sum(np.minimum(0.8 * 1000.0 * 4.5 * vv, 20e3)[:-1] / 4.5 * np.diff(vv)))
    assert end_kinetic_j(cap8, 1000.0, 14.0) == pytest.approx(
        0.8 * 0.5 * 1000.0 * 14.0**2 - battery, rel=1e-4
    )
    lossy = Drivetrain(eta_t=0.9, eta_r=0.8)
    one = arc_kinetic_j(lossy, 1000.0, v, np.array([5.0]), v, np.array([0.0]), np.array([np.inf]))[0]
    assert one == pytest.approx(
        (1 / 0.9 - 0.8) * 0.5 * 1000.0 * (14.0**2 - 5.0**2)
    )  # slow turn, back to speed
    light = arc_kinetic_j(lossy, 1000.0, v, np.array([5.0]), v, np.array([0.5]), np.array([np.inf]))[0]
    assert light == pytest.approx(one + 0.5 * (1 / 0.9 - 0.8) * 0.5 * 1000.0 * 25.0)  # stops half the time
    short = arc_kinetic_j(
        lossy,
        1000.0,
        v,
        np.array([5.0]),
        v,
        np.array([0.0]),
        np.array([np.inf]),
        np.array([10.0]),
        np.array([10.0]),
    )[0]
    assert short < one  # 10 m edges: never at 14 m/s
