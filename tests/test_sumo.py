"""SUMO co-simulation: bundled network, both plants, wind, CAN encoding round trip, faults.

Bundled data only; every run is a few simulated minutes at most (< 1 s each).
libsumo is one simulation per process: the fixture checks every test leaves it closed.
"""

from __future__ import annotations

import gzip
import json

import can
import cantools
import libsumo
import numpy as np
import pytest
import sumolib

from gbe_filters.drivers.can_encode import PackModel, TelemetryEncoder, gbe_sim_dbc_path, send_frames
from gbe_filters.drivers.candump import CandumpWriter
from gbe_filters.drivers.sumo import EGO_ID, SumoConfig, SumoCosim, run_cosim
from gbe_filters.drivers.sumo_net import bundled_net_path, bundled_route, check_net_file, parse_edge_list
from gbe_filters.drivers.sumo_plants import SUMO_AIR_DENSITY, physics_power, sumo_energy_params
from gbe_filters.errors import CanEncodeError, GbeError, InputError, SumoError, SumoNetError
from gbe_filters.model.environment import Environment
from gbe_filters.model.greybox import PARAM_NAMES
from gbe_filters.model.physics import PAPER_VEHICLE, baseline_energy, drag_force, hvac_power
from gbe_filters.model.wind import headwind, parse_direction

EAST_ROUTE = ["a0b0", "b0c0", "c0d0", "d0e0"]  # ring road, heading east, flat, 100 km/h


@pytest.fixture(autouse=True)
def _libsumo_closed():
    yield
    loaded = libsumo.simulation.isLoaded()
    if loaded:
        libsumo.close()
    assert not loaded, "a test left libsumo open"


# -- bundled network ------------------------------------------------------------


def test_bundled_network_is_small_varied_and_its_default_route_is_long_enough():
    path = check_net_file(bundled_net_path())
    assert path.stat().st_size < 1_000_000
    net = sumolib.net.readNet(str(path))
    edges = net.getEdges()
    assert 50 <= len(edges) <= 400
    limits_kmh = {round(e.getSpeed() * 3.6) for e in edges}
    assert min(limits_kmh) <= 30 and max(limits_kmh) >= 100 and len(limits_kmh) >= 5
    assert len(net.getTrafficLights()) >= 4
    assert all(e.allows("passenger") for e in edges)
    grades = [
        (e.getToNode().getCoord3D()[2] - e.getFromNode().getCoord3D()[2]) / e.getLength() for e in edges
    ]
    assert min(grades) < -0.02 and max(grades) > 0.02  # the hill road
    route = bundled_route()
    assert sum(net.getEdge(e).getLength() for e in route) >= 40 * 500.0
    for a, b in zip(route[:-1], route[1:], strict=True):
        assert net.getEdge(b) in net.getEdge(a).getOutgoing()
    assert all(abs(g) < 1e-9 for e in route for g in [grades[edges.index(net.getEdge(e))]])  # flat loop


# -- plants -----------------------------------------------------------------------


def test_sumo_plant_is_configured_from_the_paper_preset_and_matches_the_battery():
    env = Environment(temperature_c=5.0, mass_kg=1100.0)
    charge = []

    def battery(sim, t):
        charge.append(float(libsumo.vehicle.getParameter(EGO_ID, "device.battery.chargeLevel")))

    cfg = SumoConfig(route=EAST_ROUTE, plant="sumo", env=env, step_s=0.5, driver_sigma=0.0)
    tel, tr, stats = run_cosim(cfg, hooks=[battery])
    assert stats["arrived"] and not stats["stopped_at_step_limit"]
    # telemetry power is SUMO's electricity consumption; its integral is the battery's charge drop
    used_wh = np.sum(tel.power_w[1:]) * 0.5 / 3600.0
    assert used_wh == pytest.approx(charge[0] - charge[-1], rel=1e-3, abs=0.02)
    # cruising (a = 0) on the flat ring: road load with the paper's m, A, C_D, c1(1 - c3 T), HVAC
    ep = sumo_energy_params(env)
    assert (
        ep["constantPowerIntake"] == pytest.approx(float(hvac_power(env.temperature_c)))
        and ep["mass"] == 1100.0
    )
    cruise = (np.abs(tr.accel_ms2) < 1e-9) & (tr.speed_ms > 20.0)
    assert cruise.sum() > 20
    v = tr.speed_ms[cruise]
    road = (
        ep["rollDragCoefficient"] * 9.81 * 1100.0 * v
        + 0.5 * SUMO_AIR_DENSITY * PAPER_VEHICLE.area * PAPER_VEHICLE.cd * v**3
        + ep["constantPowerIntake"]
    )
    eff = road / tr.sumo_w[cruise]  # SUMO's propulsion efficiency, the part the estimator must learn
    assert np.allclose(eff, eff.mean(), rtol=2e-3) and 0.8 < eff.mean() < 1.0


def test_physics_plant_is_eq5_force_form_plus_kinetic_energy():
    env = Environment(temperature_c=-5.0, mass_kg=1000.0)
    cfg = SumoConfig(route=EAST_ROUTE, plant="physics", env=env, noise_w=0.0)
    tel, tr, _ = run_cosim(cfg)
    dt = 0.2
    # distance integrated from telemetry speed = SUMO's odometer
    assert np.sum(tel.speed_ms) * dt == pytest.approx(tr.odometer_m[-1], rel=1e-6)
    # energy over the drive minus the kinetic-energy change = eq (5) integrated over distance
    ke = 0.5 * env.mass_kg * (tel.speed_ms[-1] ** 2 - 0.0)
    ds = tel.speed_ms * dt
    moving = tel.speed_ms > 0
    e5 = np.sum(
        baseline_energy(
            tel.speed_ms[moving],
            -5.0,
            1000.0,
            tel.grade_deg[moving],
            tel.wind_ms[moving],
            distance=ds[moving],
        )
    )
    e5 += np.sum(~moving) * dt * float(hvac_power(env.temperature_c))
    assert np.sum(tel.power_w) * dt - ke == pytest.approx(e5, rel=1e-9)
    assert np.all(tel.hvac_w == pytest.approx(float(hvac_power(env.temperature_c))))


def test_physics_plant_noise_is_zero_mean_and_ageing_raises_consumption():
    quiet, _, _ = run_cosim(SumoConfig(route=EAST_ROUTE, noise_w=0.0, seed=3))
    noisy, _, _ = run_cosim(SumoConfig(route=EAST_ROUTE, noise_w=500.0, seed=3))
    aged, _, _ = run_cosim(SumoConfig(route=EAST_ROUTE, noise_w=0.0, seed=3, ageing_per_km=0.05))
    assert np.array_equal(quiet.speed_ms, noisy.speed_ms)  # same seed, same drive
    resid = noisy.power_w - quiet.power_w
    assert resid.std() == pytest.approx(500.0, rel=0.1)
    assert abs(resid.mean()) < 4 * 500.0 / np.sqrt(resid.size)
    assert np.all(aged.power_w >= quiet.power_w - 1e-9) and aged.power_w.sum() > 1.01 * quiet.power_w.sum()


def test_regen_efficiency_scales_negative_power_only():
    v = np.array([10.0, 10.0, 5.0])
    env = Environment()
    full = physics_power(v, np.array([8.0, 10.0, 10.0]), 0.0, 0.0, env, 1.0)
    half = physics_power(v, np.array([8.0, 10.0, 10.0]), 0.0, 0.0, env, 1.0, regen_efficiency=0.5)
    assert full[2] < 0 and half[2] == pytest.approx(0.5 * full[2])
    assert np.array_equal(full[:2], half[:2])


# -- wind -------------------------------------------------------------------------


def test_wind_component_along_heading():
    assert parse_direction("N") == 0.0 and parse_direction("ene") == 67.5 and parse_direction("270") == 270.0
    with pytest.raises(InputError):
        parse_direction("up")
    # driving north into a north wind is a headwind; east and south headings see 0 and -W
    assert headwind(10.0, parse_direction("N"), [0.0, 90.0, 180.0]) == pytest.approx([10.0, 0.0, -10.0])
    assert headwind(10.0, 45.0, 0.0) == pytest.approx(10.0 / np.sqrt(2))


def test_wind_enters_the_drive_along_the_vehicles_heading():
    calm, tr0, _ = run_cosim(SumoConfig(route=EAST_ROUTE, noise_w=0.0, seed=1))
    env = Environment(wind_speed_ms=10.0, wind_from_deg=parse_direction("E"))
    head, tr, _ = run_cosim(SumoConfig(route=EAST_ROUTE, noise_w=0.0, seed=1, env=env))
    east = np.abs(tr.heading_deg - 90.0) < 1.0
    assert east.mean() > 0.9
    assert np.allclose(head.wind_ms[east], 10.0)
    extra = np.sum((drag_force(calm.speed_ms, head.wind_ms) - drag_force(calm.speed_ms, 0.0)) * calm.speed_ms)
    assert head.power_w.sum() - calm.power_w.sum() == pytest.approx(extra, rel=1e-9)
    assert head.power_w.sum() > 1.1 * calm.power_w.sum()
    env_tail = Environment(wind_speed_ms=10.0, wind_from_deg=parse_direction("W"))
    tail, _, _ = run_cosim(SumoConfig(route=EAST_ROUTE, noise_w=0.0, seed=1, env=env_tail))
    assert np.allclose(tail.wind_ms[east], -10.0) and tail.power_w.sum() < calm.power_w.sum()
    # the SUMO plant gets the wind's extra drag too
    s0, _, _ = run_cosim(SumoConfig(route=EAST_ROUTE, plant="sumo", seed=1))
    s1, _, _ = run_cosim(SumoConfig(route=EAST_ROUTE, plant="sumo", seed=1, env=env))
    assert s1.power_w.sum() > 1.05 * s0.power_w.sum()


# -- CAN ---------------------------------------------------------------------------


def test_can_log_round_trip_decodes_to_the_telemetry(tmp_path):
    out = tmp_path / "drive.log.gz"
    enc = TelemetryEncoder()
    with SumoCosim(SumoConfig(route=EAST_ROUTE, plant="sumo", step_s=0.1, max_steps=600)) as sim:
        with CandumpWriter(out) as w:
            for tel in sim.telemetry():
                tr = sim.trace
                n = len(tel)
                w.write_frames(enc.encode(tel, tr.accel_ms2[-n:], tr.heading_deg[-n:], tr.odometer_m[-n:]))
        trace = sim.trace
    assert sim.stats["stopped_at_step_limit"] and len(trace) == 600
    db = cantools.database.load_file(str(gbe_sim_dbc_path()))
    got: dict[str, list] = {}
    stamps = []
    for line in gzip.open(out, "rt"):
        stamp, chan, frame = line.split()
        assert chan == "vcan0" and stamp[0] == "(" and stamp[-1] == ")"
        stamps.append(float(stamp[1:-1]))
        ident, data = frame.split("#")
        msg = db.get_message_by_frame_id(int(ident, 16))
        got.setdefault(msg.name, []).append(msg.decode(bytes.fromhex(data)))
    assert w.frames_written == len(stamps) and np.all(np.diff(stamps) > 0)
    drive, bat = got["GBE_Drive"], got["GBE_Battery"]
    assert len(drive) == len(bat) == 600 and len(got["GBE_Environment"]) == len(got["GBE_Vehicle"]) == 60
    speed = np.array([d["VehicleSpeed"] for d in drive]) / 3.6
    assert np.abs(speed - trace.speed_ms).max() < 0.01 / 3.6
    power = np.array([b["PackVoltage"] * b["PackCurrent"] for b in bat])
    assert np.abs(power - trace.sumo_w).max() < 25.0  # 0.01 V x 0.05 A quantisation
    assert np.array([d["DriveCounter"] for d in drive])[:300].tolist() == [k % 256 for k in range(300)]
    envf = got["GBE_Environment"][5]
    assert envf["AmbientTemperature"] == pytest.approx(15.0) and envf["HvacPower"] == pytest.approx(
        hvac_power(Environment().temperature_c), abs=1.0
    )
    odo = sum(v["OdometerDelta"] for v in got["GBE_Vehicle"])
    assert odo == pytest.approx(trace.odometer_m[590], abs=0.5)


@pytest.mark.filterwarnings("ignore:cantools.database.diagnostics.Database is deprecated")
def test_encoder_refuses_a_diagnostics_database_with_a_one_line_error(tmp_path):
    # cantools loads a .cdd as a diagnostics database, which has no CAN messages (was an AttributeError)
    cdd = tmp_path / "ecu.cdd"
    cdd.write_text(
        '<?xml version="1.0" encoding="utf-8"?>\n<CANDELA><ECUDOC><ECU><VAR><DIAGINST></DIAGINST></VAR>'
        "</ECU><DATATYPES></DATATYPES></ECUDOC></CANDELA>"
    )
    with pytest.raises(CanEncodeError, match=r"ecu\.cdd: DBC lacks message\(s\) GBE_Drive, GBE_Battery"):
        TelemetryEncoder(dbc=cdd)


def test_pack_model_split_multiplies_back_to_the_power():
    p = np.array([-40e3, 0.0, 1e3, 80e3])
    v, i = PackModel().split(p)
    assert np.allclose(v * i, p) and np.all(v < 400) and i[0] < 0 < i[3]


def test_frames_go_onto_a_python_can_bus():
    enc = TelemetryEncoder()
    with SumoCosim(SumoConfig(route=EAST_ROUTE, max_steps=50)) as sim:
        frames = [enc.encode(t) for t in sim.telemetry()]
    with (
        can.Bus(interface="virtual", channel="gbe_sumo_test", receive_own_messages=False) as rx,
        can.Bus(interface="virtual", channel="gbe_sumo_test") as tx,
    ):
        sent = sum(send_frames(f, tx) for f in frames)
        got = []
        while (m := rx.recv(timeout=0.2)) is not None:
            got.append(m)
    assert sent == len(got) == sum(len(f) for f in frames)
    assert bytes(got[1].data) == bytes(frames[0].data[1, : frames[0].dlc[1]])


def test_candump_writer_leaves_no_file_on_failure(tmp_path):
    out = tmp_path / "x.log"
    with pytest.raises(RuntimeError), CandumpWriter(out) as w:
        w.write_frames(TelemetryEncoder().encode(run_cosim(SumoConfig(route=EAST_ROUTE, max_steps=5))[0]))
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


# -- faults -----------------------------------------------------------------------


def test_missing_malformed_and_foreign_networks_are_one_line_errors(tmp_path):
    with pytest.raises(SumoNetError, match="no such SUMO network"):
        SumoCosim(SumoConfig(net=tmp_path / "nope.net.xml", route=["a"])).start()
    text = gzip.open(bundled_net_path(), "rt").read()
    cut = tmp_path / "cut.net.xml"
    cut.write_text(text[: len(text) // 2])  # libsumo itself would segfault on this
    with pytest.raises(SumoNetError, match="not a well-formed"):
        SumoCosim(SumoConfig(net=cut, route=["a0b0"])).start()
    gz = tmp_path / "cut.net.xml.gz"
    gz.write_bytes(bundled_net_path().read_bytes()[:5000])
    with pytest.raises(SumoNetError):
        SumoCosim(SumoConfig(net=gz, route=["a0b0"])).start()
    other = tmp_path / "routes.xml"
    other.write_text('<routes><vehicle id="x" depart="0"/></routes>')
    with pytest.raises(SumoNetError, match="not a SUMO network"):
        SumoCosim(SumoConfig(net=other, route=["a0b0"])).start()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"route": ["a0b0", "nope"]}, "unknown edge 'nope'"),
        ({"route": ["a0b0", "c0d0"]}, "not connected"),
        ({"from_edge": "a0b0", "to_edge": "zz"}, "unknown edge 'zz'"),
        ({"net": bundled_net_path()}, "give a route"),
    ],
)
def test_bad_routes_are_one_line_errors(kwargs, match):
    with pytest.raises(SumoNetError, match=match), SumoCosim(SumoConfig(**kwargs)):
        pass


def test_an_edge_no_car_may_use_is_a_one_line_error(tmp_path):
    text = gzip.open(bundled_net_path(), "rt").read()
    for lane in ("a0b0_0", "a0b0_1"):  # the ring road's first edge as a tram track
        text = text.replace(f'<lane id="{lane}" index=', f'<lane id="{lane}" allow="tram" index=')
    net = tmp_path / "tram.net.xml"
    net.write_text(text)
    for kwargs in (
        {"from_edge": "a0b0", "to_edge": "d0e0"},
        {"from_edge": "d0e0", "to_edge": "a0b0"},
        {"route": EAST_ROUTE},
    ):
        with pytest.raises(SumoNetError, match="'a0b0' .*not open to passenger cars"):
            SumoCosim(SumoConfig(net=net, **kwargs)).start()
    with pytest.raises(SumoNetError, match="':b0_5' .*a junction's internal edge"):
        SumoCosim(SumoConfig(net=net, from_edge=":b0_5", to_edge="d0e0")).start()


def test_bad_settings_are_one_line_errors():
    for kw in (
        {"plant": "magic"},
        {"step_s": 0.0},
        {"max_steps": 0},
        {"route": ["a0b0"], "from_edge": "a0b0"},
        {"from_edge": "a0b0"},
    ):
        with pytest.raises(GbeError):
            SumoConfig(**kw)
    with pytest.raises(InputError):
        Environment(mass_kg=-1.0)
    assert parse_edge_list("a0b0, b0c0 c0d0") == ["a0b0", "b0c0", "c0d0"]


def _close_edge(edge):
    for i in range(libsumo.edge.getLaneNumber(edge)):
        libsumo.lane.setDisallowed(f"{edge}_{i}", ["passenger"])


@pytest.mark.parametrize(
    ("hook", "extra", "match"),
    [
        (
            lambda s, t: t > 5 and libsumo.vehicle.setSpeed(EGO_ID, 0.0),
            {"time_to_teleport": 3.0},
            "teleported",
        ),
        (lambda s, t: t > 5 and libsumo.vehicle.remove(EGO_ID), {}, "removed"),
        (lambda s, t: 2 < t < 2.3 and _close_edge("c0d0"), {}, "route became invalid"),
        (lambda s, t: 30 < t < 30.3 and _close_edge("c0d0"), {}, "route became invalid"),
    ],
    ids=["teleport", "removed", "closed-ahead", "closed-next"],
)
def test_sumo_faults_mid_run_are_errors_and_free_libsumo(hook, extra, match):
    with pytest.raises(SumoError, match=match):
        run_cosim(SumoConfig(route=EAST_ROUTE, **extra), hooks=[hook])
    assert not libsumo.simulation.isLoaded()
    tel, _, stats = run_cosim(SumoConfig(route=EAST_ROUTE[:1]))  # the next run works
    assert stats["arrived"] and len(tel) > 10


def test_only_one_cosim_at_a_time():
    with SumoCosim(SumoConfig(route=EAST_ROUTE)):
        with pytest.raises(SumoError, match="single-instance"):
            SumoCosim(SumoConfig(route=EAST_ROUTE)).start()
    assert not libsumo.simulation.isLoaded()


def test_background_traffic_and_from_to_routing():
    tel, tr, stats = run_cosim(SumoConfig(from_edge="a0b0", to_edge="f5e5", background_vph=3600.0, seed=2))
    assert stats["arrived"] and stats["background_inserted"] > 20
    assert tr.odometer_m[-1] > 4500.0


# -- gbe sumo ---------------------------------------------------------------------


def _gbe(capsys, *argv):
    from gbe_filters.replay.cli import main

    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_gbe_sumo_default_run_learns_the_sumo_plant(capsys, tmp_path):
    """The issue's figure: paper prior -> SUMO's vehicle, <= 5% after 20 segments, default route >= 40 segments."""
    out_csv = tmp_path / "est.csv"
    code, out, err = _gbe(capsys, "sumo", "--plant", "sumo", "--json", "--out", str(out_csv))
    assert code == 0 and err == ""
    s = json.loads(out)
    assert s["segments"] >= 40 and s["arrived"] and s["distance_m"] > 20e3
    assert s["saturation"] is None and s["segments_after_warmup"] >= 10
    assert s["mean_abs_rel_error_after_warmup"] <= 0.05
    assert set(s["theta"]) == set(PARAM_NAMES) and s["energy_out_j"] > 0 and s["regen_j"] > 0
    rows = out_csv.read_text().splitlines()
    assert len(rows) == s["segments"] + 1 and rows[0].startswith("segment,")


def test_gbe_sumo_can_log_closes_the_loop(capsys, tmp_path):
    log = tmp_path / "drive.log"
    code, out, _ = _gbe(capsys, "sumo", "--steps", "1500", "--can-log", str(log), "--via-can", "--json")
    assert code == 0
    via = json.loads(out)
    code, out, _ = _gbe(capsys, "sumo", "--steps", "1500", "--json")
    direct = json.loads(out)
    assert via["stopped_at_step_limit"] and via["can_frames"] == len(log.read_text().splitlines())
    assert via["segments"] == direct["segments"] >= 4
    assert via["distance_m"] == pytest.approx(direct["distance_m"], rel=1e-5)
    assert via["energy_out_j"] == pytest.approx(direct["energy_out_j"], rel=1e-4)
    code, out, _ = _gbe(capsys, "replay", str(log), "--profile", "gbe-sim", "--json")
    rep = json.loads(out)
    assert code == 0 and rep["frames"] == via["can_frames"] and rep["bad_lines"]["total"] == 0
    assert rep["distance_m"] == pytest.approx(via["distance_m"], rel=1e-9)


def test_bundled_sample_log_is_a_sumo_drive():
    from importlib import resources

    data = resources.files("gbe_filters.data").joinpath("sample_drive.log.gz").read_bytes()
    assert len(data) <= 5_000_000
    lines = gzip.decompress(data).decode("ascii").splitlines()
    db = cantools.database.load_file(str(gbe_sim_dbc_path()))
    ids = {int(ln.split()[2].split("#")[0], 16) for ln in lines}
    assert ids == {m.frame_id for m in db.messages}
    t = [float(ln.split()[0][1:-1]) for ln in lines]
    assert 180.0 <= t[-1] - t[0] <= 1800.0 and all(b > a for a, b in zip(t, t[1:], strict=False))


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--net", "missing.net.xml", "--route", "a"], "no such SUMO network"),
        (["--route", "a0b0,zz"], "unknown edge 'zz'"),
        (["--from", "a0b0"], "--from and --to"),
        (["--wind", "5", "--wind-from", "up"], "wind direction"),
        (["--plant", "sumo", "--temp", "-60"], "temperature"),
    ],
)
def test_gbe_sumo_bad_input_is_one_line_exit_2_and_no_outputs(capsys, tmp_path, argv, match):
    log, csv = tmp_path / "x.log", tmp_path / "x.csv"
    code, out, err = _gbe(capsys, "sumo", *argv, "--can-log", str(log), "--out", str(csv), "--json")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and match in err
    assert list(tmp_path.iterdir()) == []


def test_gbe_sumo_fault_mid_run_leaves_no_outputs(capsys, tmp_path, monkeypatch):
    from gbe_filters.drivers import sumo

    real = sumo.SumoCosim._step

    def failing(self, rows, state, max_time):
        if self.stats["steps"] >= 900:  # after some CAN frames were already written
            raise SumoError("the ego vehicle was teleported by SUMO at t=180.0 s (test)")
        return real(self, rows, state, max_time)

    monkeypatch.setattr(sumo.SumoCosim, "_step", failing)
    log, csv = tmp_path / "x.log.gz", tmp_path / "x.csv"
    code, out, err = _gbe(capsys, "sumo", "--can-log", str(log), "--out", str(csv))
    assert code == 2 and "teleported" in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == [] and not libsumo.simulation.isLoaded()


def test_gbe_sumo_sends_its_frames_onto_a_virtual_bus(capsys):
    with can.Bus(interface="virtual", channel="gbe_sumo_cli") as rx:
        code, out, _ = _gbe(
            capsys,
            "sumo",
            "--steps",
            "200",
            "--can-interface",
            "virtual",
            "--can-channel",
            "gbe_sumo_cli",
            "--json",
        )
        got = 0
        while rx.recv(timeout=0.1) is not None:
            got += 1
    assert code == 0 and got == json.loads(out)["can_frames"] > 400
    code, _, err = _gbe(capsys, "sumo", "--steps", "10", "--can-interface", "nosuch")
    assert code == 2 and "cannot open CAN bus" in err and len(err.strip().splitlines()) == 1


def test_the_sumo_plant_drag_follows_the_vehicles_air_density_law():
    """SUMO's air is constant: a vType of an ideal-gas vehicle carries C_D x rho(T) / rho(15 C), so its drag at
    -10 C is 9.5 % above the 15 C one (and a constant-air vehicle's is the file's C_D)."""
    from gbe_filters.model.physics import air_density_ratio
    from gbe_filters.model.vehicle_file import load_preset

    i3 = load_preset("bmw-i3-60ah")
    assert i3.air_density_law == "ideal-gas"
    cold, ref = (
        sumo_energy_params(Environment(temperature_c=t, mass_kg=1400.0), spec=i3)["airDragCoefficient"]
        for t in (-10.0, 15.0)
    )
    assert ref == pytest.approx(i3.cd, rel=1e-12)
    assert cold == pytest.approx(i3.cd * float(air_density_ratio(-10.0, "ideal-gas")), rel=1e-12)
    assert cold / ref == pytest.approx(288.15 / 263.15, rel=1e-12)
    flat = i3.with_changes(air_density_law="constant")
    assert sumo_energy_params(Environment(temperature_c=-10.0, mass_kg=1400.0), spec=flat)[
        "airDragCoefficient"
    ] == pytest.approx(i3.cd, rel=1e-12)
