"""Device power as its own law (gbe_filters.model.device): the law, its fit, warm-up, and the trace's use of it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import VehicleError
from gbe_filters.filters.online import OnlineModel
from gbe_filters.model.device import DeviceLaw, WarmUp, fit_device_law
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.hvac import HvacLaw
from gbe_filters.model.trace import KNOWN, TraceModel
from gbe_filters.model.vehicle import Vehicle
from gbe_filters.model.vehicle_file import vehicle_from_toml_dict

LAW = DeviceLaw(
    setpoint_c=22.0,
    smoothing_k=0.5,
    temperature_coeffs=(73.0, 0.1, 0.0, 1.4),
    speed_shape=(0.19, 0.36, 0.54, 0.81, 1.0, 1.19, 1.33, 1.47),
    standstill_shape=1.82,
)


def law_vehicle(**changes) -> Vehicle:
    base = Vehicle(
        name="law-car",
        kerb_mass_kg=1600.0,
        payload_kg=(0.0, 300.0),
        eta_traction=0.92,
        eta_regen=0.9,
        aux_w=250.0,
        hvac=HvacLaw("none"),
        device=LAW,
        warmup=WarmUp(70e3, 12e3),
    )
    return base.with_changes(**changes)


def law_model() -> GreyBoxModel:
    """A model whose sub-parameters are a plain road load (no b_-1i), with the device law beside them."""
    theta = np.zeros(21)
    theta[6] = 9.81 * 0.008 * 500.0  # b0_1 m: rolling
    theta[17] = 0.5 * 0.3 * 1.2 * 2.7 * 500.0  # b2_3: drag
    cov = np.eye(21) * 1e-12
    return GreyBoxModel({"main": theta, "tail": theta}, {"main": cov, "tail": cov}, vehicle=law_vehicle())


def test_law_has_its_own_standstill_value_and_grows_with_forced_convection():
    p = LAW.power(-5.0, np.array([0.0, 0.5, 1.0, 8.0, 28.0, 40.0]))
    g = 73.0 * 27.0 + 0.1 * 27.0**2
    assert p[0] == pytest.approx(1.82 * g, rel=1e-3) and p[1] == p[0]  # below the stop speed: standing
    assert p[2] == pytest.approx(0.19 * g, rel=1e-3) and p[3] == pytest.approx(g, rel=1e-3)
    assert p[4] == p[5]  # flat beyond the last knot
    # idles at the set-point (the smoothed corner: 73 W/K x 0.5 K ln 2), cools above it
    assert LAW.power(22.0, 8.0) < 30.0 < 200.0 < LAW.power(35.0, 8.0)
    assert np.all(LAW.power(np.linspace(-40, 60, 101), 5.0) >= 0.0)


def test_law_round_trips_and_refuses_bad_fields_in_one_line():
    assert DeviceLaw.from_dict(LAW.to_dict()) == LAW
    for bad, match in (
        ({"temperature_coeffs": [1.0, 2.0]}, "4 entries"),
        ({"speed_knots_ms": (1.0, 3.0, 2.0), "speed_shape": (1.0, 1.0, 1.0)}, "must increase"),
        ({"speed_shape": (1.0,) * 3}, "equally many"),
        ({"smoothing_k": 0.0}, "smoothing_k"),
        ({"setpoint_c": float("nan")}, "finite"),
        ({"temperature_coeffs": (1e300, 0.0, 0.0, 0.0)}, "within"),
        ({"setpoint_c": 90.0}, "setpoint_c"),
    ):
        with pytest.raises(VehicleError, match=match) as exc:
            dataclasses.replace(LAW, **bad)
        assert "\n" not in str(exc.value)
    with pytest.raises(VehicleError, match="unknown device field"):
        DeviceLaw.from_dict({**LAW.to_dict(), "cop": 3.0})


def test_fit_recovers_a_known_law_from_its_samples():
    rng = np.random.default_rng(4)
    t = rng.uniform(-10.0, 40.0, 400)
    v = rng.choice([0.0, 1.0, 1.5, 2.5, 4.0, 6.5, 9.0, 15.0, 21.0, 28.0], 400)
    p = LAW.power(t, v) + rng.normal(0.0, 5.0, t.size)
    law, rms = fit_device_law(t, v, p, setpoint_c=22.0, smoothing_k=0.5)
    assert rms < 10.0
    tt, vv = np.meshgrid(np.linspace(-10, 40, 21), [0.0, 1.2, 3.5, 7.0, 13.0, 25.0])
    assert np.max(np.abs(law.power(tt, vv) - LAW.power(tt, vv))) < 40.0  # of up to ~4 kW
    with pytest.raises(VehicleError, match="at least 12"):
        fit_device_law(t[:5], v[:5], p[:5], setpoint_c=22.0, smoothing_k=1.0)


def test_vehicle_with_a_law_needs_hvac_none_and_round_trips():
    v = law_vehicle()
    assert Vehicle.from_dict(v.to_dict()) == v
    with pytest.raises(VehicleError, match="hvac law 'none'"):
        law_vehicle(hvac=HvacLaw("eq11"))
    # a vehicle without law or warm-up writes neither (older files read back the same)
    plain = Vehicle(name="plain")
    assert "device" not in plain.to_dict() and "warmup" not in plain.to_dict()


def test_vehicle_file_device_and_warmup_sections():
    d = {
        "name": "toml-car",
        "mass": {"kerb_kg": 1600.0, "payload_kg": [0.0, 300.0]},
        "aero": {"cd": 0.3, "frontal_area_m2": 2.5},
        "rolling": {"model": "constant", "coefficient": 0.008},
        "drivetrain": {"eta_traction": 0.9, "eta_regen": 0.85},
        "hvac": {"law": "none"},
        "device": {"setpoint_c": 21.0, "temperature_coeffs": [70.0, 0.0, 0.0, 1.5]},
        "warmup": {"capacity_kj_per_k": 60.0},
    }
    v = vehicle_from_toml_dict(d, "car.toml")
    assert v.device is not None and v.device.setpoint_c == 21.0 and v.warmup.capacity_j_per_k == 60e3
    with pytest.raises(VehicleError, match=r"car\.toml: .*4 entries"):
        vehicle_from_toml_dict({**d, "device": {"setpoint_c": 21.0, "temperature_coeffs": [1.0]}}, "car.toml")


def test_energy_adds_the_law_and_the_online_prediction_agrees():
    model = law_model()
    v, t = 10.0, -5.0
    road = float(model.energy(v, t, 1700.0, 0.0, 0.0) - model.device_energy(v, t))
    dev = float(model.device_energy(v, t))
    assert dev == pytest.approx((250.0 + float(LAW.power(t, v))) * 500.0 / v)
    assert road > 0 and dev > 0.3 * road  # the heater is a large part at -5 C and 10 m/s
    from gbe_filters.model.segment import Segment

    seg = Segment(500.0, 50.0, v, 0.0, t, 1700.0, 0.0, 0.0)
    pred = OnlineModel(model, estimator="none", regressor="mean-speed").predict(seg)[0]
    assert pred == pytest.approx(float(model.energy(v, t, 1700.0, 0.0, 0.0)), rel=1e-9)


def drive(duration_s: float = 900.0, dt: float = 0.5, stop_s: float = 120.0) -> tuple[np.ndarray, np.ndarray]:
    """Stand ``stop_s``, then 10 m/s."""
    t = np.arange(0.0, duration_s, dt)
    return t, np.where(t < stop_s, 0.0, np.minimum((t - stop_s) * 1.0, 10.0))


def telemetry(t, v, temperature, hvac=None, cabin=None) -> Telemetry:
    n = t.size
    return Telemetry(
        t,
        v,
        np.full(n, 5000.0),
        np.full(n, temperature),
        np.zeros(n),
        np.full(n, 1700.0),
        np.zeros(n),
        np.full(n, np.nan) if hvac is None else hvac,
        cabin_c=cabin,
    )


def known_j(tel: Telemetry, trace: TraceModel) -> float:
    rates = trace.interval_rates(
        tel.t,
        tel.speed_ms,
        tel.temperature_c,
        tel.mass_kg,
        tel.grade_deg,
        tel.wind_ms,
        tel.hvac_w + np.where(np.isfinite(tel.hvac_w), trace.aux_w, 0.0),
    )
    return float(np.sum(rates[:, KNOWN] * np.diff(tel.t)))


def test_trace_uses_the_law_at_standstill_and_a_measurement_replaces_it():
    trace = TraceModel.from_model(law_model())
    t, v = drive()
    law_tel = telemetry(t, v, -5.0)
    # the law's power is the HVAC power: given as measured instead, the known energy is the same
    p_law = LAW.power(-5.0, v)
    meas_tel = telemetry(t, v, -5.0, hvac=p_law)
    assert known_j(meas_tel, trace) == pytest.approx(known_j(law_tel, trace), rel=1e-9)
    # measured twice the law: the known energy grows by exactly the extra measured energy (nothing counted twice)
    extra = float(np.sum(0.5 * (p_law[1:] + p_law[:-1]) * np.diff(t)))
    assert known_j(telemetry(t, v, -5.0, hvac=2 * p_law), trace) == pytest.approx(
        known_j(law_tel, trace) + extra, rel=1e-9
    )
    # standing: the b_-1i rows draw nothing (a propulsion term), the law's standstill power is known
    psi = trace.power_basis(
        np.array([0.0, 5.0]), np.array([-5.0, -5.0]), np.array([1700.0] * 2), np.zeros(2), np.zeros(2)
    )
    assert np.all(psi[0, :6] == 0.0) and psi[1, 0] > 0.0


def segments(tel: Telemetry, model: GreyBoxModel, chunks: int = 1) -> tuple[list, Segmenter]:
    seg = Segmenter(SegmenterConfig(), TraceModel.from_model(model))
    out = []
    for part in np.array_split(np.arange(len(tel)), chunks):
        out += seg.push(tel.slice(int(part[0]), int(part[-1]) + 1))
    return out, seg


def test_cold_cabin_draws_the_warm_up_once_chunk_invariant_and_resumable():
    model = law_model()
    t, v = drive(duration_s=1500.0)
    warm = segments(telemetry(t, v, -5.0), model)[0]
    cold_tel = telemetry(t, v, -5.0, cabin=np.full(t.size, -5.0))
    cold = segments(cold_tel, model)[0]
    extra = sum(s.known_j for s in cold) - sum(s.known_j for s in warm)
    assert extra == pytest.approx(70e3 * 27.0, rel=1e-9)  # capacity x (set-point - cabin start)
    assert cold[0].known_j - warm[0].known_j == pytest.approx(
        extra, rel=1e-9
    )  # drawn at 12 kW: in the first segment
    # a cabin logged at the set-point: no warm-up
    at_set = segments(telemetry(t, v, -5.0, cabin=np.full(t.size, 22.0)), model)[0]
    assert [s.known_j for s in at_set] == [s.known_j for s in warm]
    # chunks and a checkpoint in the middle of the warm-up give the same segments
    chunked = segments(cold_tel, model, chunks=7)[0]
    assert [s.known_j for s in chunked] == pytest.approx([s.known_j for s in cold], rel=1e-12)
    seg = Segmenter(SegmenterConfig(), TraceModel.from_model(model))
    first = seg.push(cold_tel.slice(0, 300))
    resumed = Segmenter(SegmenterConfig(), TraceModel.from_model(model))
    resumed.load_state_dict(seg.state_dict())
    rest = resumed.push(cold_tel.slice(300, len(cold_tel)))
    assert [s.known_j for s in first + rest] == pytest.approx([s.known_j for s in cold], rel=1e-12)


def test_long_park_starts_a_warm_up_from_ambient():
    model = law_model()
    t, v = drive(duration_s=600.0, stop_s=10.0)
    v2 = np.concatenate([v, v])
    parked = segments(telemetry(np.concatenate([t, t[-1] + 7200.0 + t]), v2, -5.0), model)[0]
    paused = segments(telemetry(np.concatenate([t, t[-1] + 600.0 + t]), v2, -5.0), model)[0]
    diff = np.array([a.known_j - b.known_j for a, b in zip(parked, paused)])
    assert len(parked) == len(paused) and len(parked) >= 4
    # after two hours parked: one warm-up of 70 kJ/K x 27 K, drawn from the first segment after the park on;
    # a 10-min pause: none
    first_after = next(i for i, s in enumerate(parked) if s.t_start > t[-1])
    assert np.all(diff[:first_after] == 0.0) and diff[first_after] > 0.0
    assert float(np.sum(diff)) == pytest.approx(70e3 * 27.0, rel=1e-9)


def test_a_csv_cabin_column_starts_the_warm_up(tmp_path):
    from gbe_filters.drivers.csv_log import read_csv_log
    from gbe_filters.drivers.csv_profile import parse_csv_profile

    prof = parse_csv_profile(
        '[columns]\ntime={column="t",unit="s"}\nspeed={column="v",unit="m/s"}\n'
        'power={column="p",unit="W",discharge="positive"}\ntemperature={column="T",unit="degF"}\n'
        'cabin_temperature={column="cab",unit="degF",valid=[-40,180]}\n',
        "p.toml",
    )
    t, v = drive(duration_s=900.0)
    rows = "\n".join(f"{a},{b},5000,23,{23 if i else 'x'}" for i, (a, b) in enumerate(zip(t, v)))
    path = tmp_path / "c.csv"
    path.write_text("t,v,p,T,cab\n" + rows + "\n")
    tel, reader = read_csv_log(path, prof)
    assert np.isnan(tel.cabin_c[0]) and tel.cabin_c[1] == pytest.approx(-5.0)  # 23 F
    assert reader.field_counts["cabin_temperature"]["bad_number"] == 1
    # the first row has no reading: the first one within 60 s of the trip's start counts (the warm-up starts there)
    model = law_model()
    plain = sum(s.known_j for s in segments(dataclasses.replace(tel, cabin_c=None), model)[0])
    assert sum(s.known_j for s in segments(tel, model)[0]) - plain == pytest.approx(70e3 * 27.0, rel=1e-9)
    late = tel.cabin_c.copy()
    late[t < 61.0] = np.nan  # the first reading after the look-ahead: the set-point assumed, no warm-up
    assert sum(
        s.known_j for s in segments(dataclasses.replace(tel, cabin_c=late), model)[0]
    ) == pytest.approx(plain, rel=1e-12)
    chunked = [
        s.known_j for s in segments(tel, model, chunks=400)[0]
    ]  # chunks of ~4 rows: the wait spans chunks
    assert chunked == pytest.approx([s.known_j for s in segments(tel, model)[0]], rel=1e-12)


def test_the_law_learns_online_from_measured_hvac_and_predicts_unmeasured_stretches_with_it():
    """A car whose heater draws 30 % more than its law: measured stretches teach the law, law stretches use it."""
    from gbe_filters.filters.online import OnlineModel

    model = law_model()
    true = dataclasses.replace(LAW, temperature_coeffs=tuple(1.3 * g for g in LAW.temperature_coeffs))
    t, v = drive(duration_s=2400.0, stop_s=60.0)
    measured = segments(telemetry(t, v, -5.0, hvac=true.power(-5.0, v)), model)[0]
    unmeasured = segments(telemetry(t, v, -5.0), model)[0]
    assert all(s.law_measured_j > 0 and s.law_regressor == (0.0,) * 4 for s in measured)
    online = OnlineModel(model, estimator="rls")
    before = [online.predict(s)[0] for s in unmeasured]
    for s in measured:
        online.update(s)
    after = [online.predict(s)[0] for s in unmeasured]
    heater = [float(np.dot(LAW.temperature_coeffs, s.law_regressor)) for s in unmeasured]  # the law's energy
    gain = np.array(after) - np.array(before)
    assert online.law is not None and online.law.n_updates == len(measured)
    assert np.allclose(gain, 0.3 * np.array(heater), rtol=0.05)  # the law learnt the 30 %
    learnt = online.current_model().vehicle.device
    assert learnt is not None and learnt.power(-5.0, 8.0) == pytest.approx(true.power(-5.0, 8.0), rel=0.05)
    # the state continues exactly; a frozen model ("none") does not learn
    again = OnlineModel.from_state_dict(online.state_dict())
    assert [again.predict(s)[0] for s in unmeasured] == after
    frozen = OnlineModel(model, estimator="none")
    for s in measured:
        frozen.update(s)
    assert frozen.law is not None and frozen.law.n_updates == 0


def test_the_law_does_not_learn_from_a_cold_cabin_warming_up():
    """Measured HVAC while the cabin warms (its start temperature logged) is warm-up, not the steady law."""
    model = law_model()
    t, v = drive(duration_s=1500.0)
    hv = LAW.power(-5.0, v)
    warming = np.where(t < 160.0, 12e3, 0.0) + hv  # the heater at full power for the first 160 s
    cold = segments(telemetry(t, v, -5.0, hvac=warming, cabin=np.full(t.size, -5.0)), model)[0]
    steady = segments(telemetry(t, v, -5.0, hvac=hv), model)[0]
    from gbe_filters.filters.online import OnlineModel

    a, b = OnlineModel(model, estimator="rls"), OnlineModel(model, estimator="rls")
    for s in cold:
        a.update(s)
    for s in steady:
        b.update(s)
    assert a.law is not None and b.law is not None
    # the warm-up's 1.9 MJ did not pull the law up: both learnt the same law to within 2 %
    assert a.law.g @ np.array([27.0, 27.0**2, 0.0, 0.0]) == pytest.approx(
        b.law.g @ np.array([27.0, 27.0**2, 0.0, 0.0]), rel=0.02
    )
    assert sum(s.law_measured_j for s in cold) < sum(s.law_measured_j for s in steady)


def test_the_warm_up_capacity_is_learnt_online_from_battery_energy():
    """Issue 22: a cabin whose heater draws 1.5x its file's warm-up (energy and power: the same duration); the
    imm's ``warmup`` link group learns the scale from the battery's cold-start segments, the learnt model carries
    it, and the state continues.  A truth at 12 kW would warm up for longer than the file says, into a segment
    the prior says is warm: the group scales the draw, not its duration."""
    from gbe_filters.model.segment import Segment

    model = law_model()
    truth = model.with_vehicle(model.vehicle.with_changes(warmup=WarmUp(105e3, 18e3)))
    t, v = drive(duration_s=900.0)
    cold = telemetry(t, v, -5.0, cabin=np.full(t.size, -5.0))
    seen, true_segs = segments(cold, model)[0], segments(cold, truth)[0]
    assert seen[0].warmup_j == pytest.approx(70e3 * 27.0, rel=1e-9)  # drawn at 12 kW: in the first segment
    assert all(s.warmup_j == 0.0 for s in seen[1:])
    plant = OnlineModel(truth, estimator="none")
    measured = [plant.predict(s)[0] for s in true_segs]  # what the battery of the true car measures
    trip = [dataclasses.replace(s, energy_j=e) for s, e in zip(seen, measured)]
    assert isinstance(trip[0], Segment) and measured[0] - trip[0].known_j > 0
    online = OnlineModel(model, estimator="imm")
    assert "warmup" in online.estimators["main"].link_terms
    first = online.predict(trip[0])[0]
    assert first - measured[0] == pytest.approx(-35e3 * 27.0, rel=0.02)  # half the warm-up missing
    for _ in range(15):  # fifteen cold starts
        for s in trip:
            online.update(s)
    scale = online.estimators["main"].link_corrections["warmup_scale"]
    assert scale == pytest.approx(1.5, rel=0.05)
    assert abs(online.predict(trip[0])[0] - measured[0]) < 0.1 * abs(first - measured[0])
    learnt = online.current_model().vehicle.warmup
    assert learnt.capacity_j_per_k == pytest.approx(70e3 * scale, rel=1e-12)
    assert learnt.power_w == pytest.approx(12e3 * scale, rel=1e-12)
    again = OnlineModel.from_state_dict(online.state_dict())
    assert [again.predict(s)[0] for s in trip] == [online.predict(s)[0] for s in trip]


def test_a_vehicle_without_a_warm_up_has_no_warmup_group():
    plain = law_model().with_vehicle(law_vehicle(warmup=WarmUp()))
    assert "warmup" not in OnlineModel(plain, estimator="imm").estimators["main"].link_terms


def test_a_learnt_warm_up_beyond_its_bounds_is_kept_within_them_in_the_model():
    """A scale that would put the warm-up above WarmUp's bounds gives the largest accepted one, not an error."""
    from gbe_filters.model.device import WARMUP_MAX_J_PER_K, WARMUP_MAX_W

    big = law_model().with_vehicle(law_vehicle(warmup=WarmUp(9e6, 9e5)))
    online = OnlineModel(big, estimator="imm")
    state = online.state_dict()
    i = list(online.estimators["main"].group_names).index("warmup")
    for regime in ("main", "tail"):  # one shared correction: both views carry it
        for mode in state["estimators"][regime]["core"]["x"]:
            mode[i] = 1.0  # warm-up x 2
    learnt = OnlineModel.from_state_dict(state)
    assert learnt.estimators["main"].link_corrections["warmup_scale"] == pytest.approx(2.0)
    warm = learnt.current_model().vehicle.warmup
    assert (warm.capacity_j_per_k, warm.power_w) == (WARMUP_MAX_J_PER_K, WARMUP_MAX_W)
