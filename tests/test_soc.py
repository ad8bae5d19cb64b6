"""State of charge (issue 22): an optional telemetry field, read from logs, that tapers the regeneration limit."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from csv_fixtures import I3_SUMMER, drive, i3_bytes, leaf_text, write

from gbe_filters.drivers.can_profile import load_profile, parse_profile
from gbe_filters.drivers.csv_log import read_csv_log
from gbe_filters.drivers.csv_profile import parse_csv_profile
from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import InputError, ProfileError, VehicleError
from gbe_filters.fit.training import TrainingConfig, fit_model
from gbe_filters.model.battery import battery_force, device_power, wheel_force
from gbe_filters.model.regen import RegenLimits
from gbe_filters.model.trace import KNOWN, REGEN_REGRESSOR, TraceModel
from gbe_filters.model.vehicle import Vehicle
from gbe_filters.model.vehicle_file import load_preset, vehicle_from_toml_dict

TAPER = RegenLimits(0.8, 30e3, 2.0, (90.0, 98.0), 0.2)


# -- telemetry and logs ---------------------------------------------------------------------------------


def test_telemetry_soc_is_optional_and_positional_construction_still_works():
    z = np.zeros(3)
    old = Telemetry(z, z, z, z, z, z, z, z)  # the first eight fields, as before aux_w and soc_pct
    assert np.isnan(old.soc_pct).all() and np.isnan(old.aux_w).all()
    tel = Telemetry(z, z, z, z, z, z, z, z, soc_pct=np.array([50.0, 60.0, np.nan]))
    assert tel.slice(0, 2).soc_pct.tolist() == [50.0, 60.0]
    assert Telemetry.concat([tel, old]).soc_pct.shape == (6,) and len(Telemetry.empty()) == 0
    with pytest.raises(InputError, match="soc_pct has 2 samples"):
        Telemetry(z, z, z, z, z, z, z, z, soc_pct=np.zeros(2))


def test_leafspy_soc_in_percent_x_10000_is_read_in_percent(tmp_path):
    d = drive(60, seed=1)
    d.soc_pct = np.linspace(97.0, 95.5, len(d))
    tel, _ = read_csv_log(write(tmp_path / "a.csv", leaf_text(d, 158)), "leafspy")
    assert len(tel) == len(d) and np.allclose(tel.soc_pct, d.soc_pct, atol=1e-4)
    headerless, _ = read_csv_log(write(tmp_path / "b.csv", leaf_text(d, 155, header=False)), "leafspy")
    assert np.array_equal(headerless.soc_pct, tel.soc_pct)  # by index 6 without a header row


def test_i3_soc_column_and_a_log_without_one(tmp_path):
    d = drive(300, dt=0.1, seed=2)
    d.soc_pct = np.linspace(88.0, 87.0, len(d))
    tel, _ = read_csv_log(write(tmp_path / "TripA01.csv", i3_bytes(d, I3_SUMMER)), "tum-i3")
    assert np.allclose(tel.soc_pct, np.round(d.soc_pct, 1))
    cols = [c for c in I3_SUMMER if c != "SoC [%]"]  # an optional column: unknown, never an error
    tel2, _ = read_csv_log(write(tmp_path / "TripA02.csv", i3_bytes(d, cols)), "tum-i3")
    assert len(tel2) == len(tel) and np.isnan(tel2.soc_pct).all()


def test_implausible_soc_is_unknown_for_that_row_only(tmp_path):
    text = "t,v,p,T,soc\n0,10,1000,20,55\n1,10,1000,20,140\n2,10,1000,20,x\n3,10,1000,20,0.5\n"
    prof = parse_csv_profile(
        '[columns]\ntime={column="t",unit="s"}\nspeed={column="v",unit="m/s"}\n'
        'power={column="p",unit="W",discharge="positive"}\ntemperature={column="T",unit="degC"}\n'
        'soc={column="soc",unit="%",valid=[0,100]}\n',
        "p.toml",
    )
    tel, reader = read_csv_log(write(tmp_path / "s.csv", text), prof)
    assert len(tel) == 4 and tel.soc_pct[0] == 55.0 and tel.soc_pct[3] == 0.5
    assert np.isnan(tel.soc_pct[1:3]).all()
    assert reader.field_counts["soc"]["out_of_range"] == 1 and reader.field_counts["soc"]["bad_number"] == 1
    frac = parse_csv_profile(
        '[columns]\ntime={column="t",unit="s"}\nspeed={column="v",unit="m/s"}\n'
        'power={column="p",unit="W",discharge="positive"}\ntemperature={column="T",unit="degC"}\n'
        'soc={column="soc",unit="fraction"}\n',
        "f.toml",
    )
    assert read_csv_log(tmp_path / "s.csv", frac)[0].soc_pct[3] == 50.0  # a fraction, kept in percent
    with pytest.raises(ProfileError, match="unit 'kWh' not one of"):
        parse_csv_profile(
            '[columns]\ntime={column="t",unit="s"}\nspeed={column="v",unit="m/s"}\n'
            'power={column="p",unit="W",discharge="positive"}\ntemperature={column="T",unit="degC"}\n'
            'soc={column="soc",unit="kWh"}\n',
            "k.toml",
        )


def test_can_profiles_take_an_optional_soc_signal():
    ze1 = load_profile("leaf-ze1")
    (spec,) = ze1.signals["soc"]
    assert spec.signal == "LB_SOC" and spec.message == 0x55B and spec.convert(926.0) == pytest.approx(92.6)
    prof = parse_profile(
        '[signals]\nspeed={signal="S",unit="m/s"}\nvoltage={signal="V",unit="V"}\n'
        'current={signal="I",unit="A",discharge="positive"}\ntemperature={signal="T",unit="degC"}\n'
        'soc={signal="Soc",unit="%"}\n',
        "p",
    )
    assert prof.signals["soc"][0].limits == (0.0, 100.0)


# -- the taper ------------------------------------------------------------------------------------------


def test_taper_fraction_of_the_power_limit():
    assert TAPER.taper(None) == 1.0
    f = TAPER.taper(np.array([50.0, 90.0, 94.0, 98.0, 100.0, np.nan]))
    assert np.allclose(f, [1.0, 1.0, 0.6, 0.2, 0.2, 1.0])
    e, t, v = np.full(4, -1e6), np.full(4, 10.0), np.full(4, 10.0)  # -100 kW: the limit holds
    soc = np.array([np.nan, 80.0, 94.0, 99.0])
    assert np.allclose(TAPER.bound(e, t, v, soc), [-300e3, -300e3, -180e3, -60e3])
    assert np.array_equal(TAPER.bound(e, t, v), TAPER.bound(e, t, v, np.full(4, np.nan)))
    assert np.array_equal(TAPER.slope(e, t, v, soc), np.zeros(4))
    small = np.full(4, -1e4)  # -1 kW: below the limit at any state of charge but full
    assert np.allclose(TAPER.bound(small, t, v, soc), -8e3)
    assert np.allclose(TAPER.slope(small, t, v, soc), 0.8)
    none = dataclasses.replace(TAPER, soc_taper_fraction=0.0)
    assert none.bound(np.array([-1e4]), np.array([10.0]), np.array([10.0]), 99.0)[0] == 0.0
    assert none.slope(np.array([-1e4]), np.array([10.0]), np.array([10.0]), 99.0)[0] == 0.0


@pytest.mark.parametrize("soc", [None, 0.0, 91.0, 95.0, 97.9, 100.0])
def test_taper_keeps_the_bound_monotone_and_never_below_the_lossless_energy(soc):
    e = np.linspace(-5e6, 2e6, 2001)
    t, v = np.full_like(e, 30.0), np.full_like(e, 12.0)
    for link in (TAPER, dataclasses.replace(TAPER, soc_taper_fraction=0.0)):
        b = link.bound(e, t, v, soc)
        assert np.all(np.diff(b) >= 0) and np.all(b >= e)  # the router's potentials rely on both
        assert np.all(b[e < 0] <= 0) and np.array_equal(b[e >= 0], e[e >= 0])
    fuller = TAPER.bound(e, t, v, 99.0)
    assert np.all(fuller >= TAPER.bound(e, t, v, soc))  # fuller: never more regeneration


def test_taper_is_checked_in_the_link_the_vehicle_and_the_vehicle_file():
    for kw, msg in (
        ({"soc_taper_pct": (95.0, 90.0), "max_power_w": 1e4}, "0 <= start < end <= 100"),
        ({"soc_taper_pct": (90.0, 101.0), "max_power_w": 1e4}, "0 <= start < end <= 100"),
        ({"soc_taper_pct": ("a", 1), "max_power_w": 1e4}, "pair"),
        ({"soc_taper_pct": (90.0, 98.0)}, "finite max_power_w"),
        ({"soc_taper_fraction": math.nan}, r"fraction must be in \[0, 1\]"),
    ):
        with pytest.raises(InputError, match=msg):
            RegenLimits(**kw)
    with pytest.raises(VehicleError, match="give regen_max_w"):
        Vehicle(eta_traction=0.9, regen_soc_taper_pct=(90.0, 98.0))
    leaf = load_preset("leaf-2013-24")
    assert leaf.regen_soc_taper_pct == (90.0, 98.0) and Vehicle.from_dict(leaf.to_dict()) == leaf
    assert "regen_soc_taper_pct" not in load_preset("bolt-2020").to_dict()  # written only when set
    assert RegenLimits.from_vehicle(leaf).soc_taper_pct == (90.0, 98.0)

    def file(**dt):
        return {
            "name": "x",
            "mass": {"kerb_kg": 1500.0, "payload_kg": [0.0, 400.0]},
            "aero": {"cd": 0.3, "frontal_area_m2": 2.3},
            "rolling": {"model": "constant", "coefficient": 0.009},
            "drivetrain": {"eta_traction": 0.9, "eta_regen": 0.85, **dt},
            "hvac": {"law": "none"},
        }

    car = vehicle_from_toml_dict(file(regen_max_kw=40.0, regen_soc_taper_pct=[85, 95]), "car.toml")
    assert car.regen_soc_taper_pct == (85.0, 95.0) and car.regen_soc_taper_fraction == 0.0
    for dt, msg in (
        ({"regen_soc_taper_pct": [85, 95]}, "give regen_max_w"),
        ({"regen_max_kw": 40.0, "regen_soc_taper_pct": 90}, r"must be \[start, end\]"),
        ({"regen_max_kw": 40.0, "regen_soc_taper_pct": [90, "x"]}, "must be a number"),
        ({"regen_max_kw": 40.0, "regen_soc_taper_fraction": 0.5}, "needs regen_soc_taper_pct"),
        ({"regen_max_kw": 40.0, "regen_soc_taper_pct": [85, 95], "regen_soc_taper_fraction": 2}, "[0, 1]"),
    ):
        with pytest.raises(VehicleError, match=msg) as exc:
            vehicle_from_toml_dict(file(**dt), "car.toml")
        assert str(exc.value).startswith("car.toml: ") and "\n" not in str(exc.value)


# -- the trace and the segmenter ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def leaf():
    veh = load_preset("leaf-2013-24")
    return veh, fit_model(TrainingConfig(vehicle=veh, n_sets=120, n_points=30))


def downhill(
    vehicle, soc: float | np.ndarray | None, duration_s: float = 400.0, dt: float = 0.5
) -> Telemetry:
    """Down a 6 degree hill at 12-16 m/s with some braking; the battery power from the vehicle's physics."""
    t = np.arange(0.0, duration_s, dt)
    v = 14.0 + 2.0 * np.sin(t / 20.0)
    n = len(t)
    m, temp, grade, wind = np.full(n, 1650.0), np.full(n, 20.0), np.full(n, -6.0), np.zeros(n)
    f = wheel_force(v, temp, m, grade, wind, vehicle) + m * vehicle.rotational_mass_factor * np.gradient(v, t)
    power = battery_force(f, v, vehicle) * v + device_power(temp, vehicle)
    socs = None if soc is None else np.broadcast_to(np.asarray(soc, dtype=float), (n,)).copy()
    return Telemetry(t, v, power, temp, grade, m, wind, np.full(n, np.nan), soc_pct=socs)


def predicted(segs, model) -> np.ndarray:
    th = model.theta["main"]
    return np.array([np.dot(s.regressor, th) + s.known_j for s in segs])


def test_a_segment_above_the_taper_start_regenerates_less(leaf):
    veh, model = leaf
    tm = TraceModel.from_model(model)
    assert tm.regen.soc_taper_pct == (90.0, 98.0)
    run = {
        s: Segmenter(SegmenterConfig(), tm).push(downhill(veh, s)) for s in (None, np.nan, 50.0, 95.0, 99.0)
    }
    e = {s: predicted(segs, model) for s, segs in run.items()}
    assert len(e[50.0]) >= 5 and np.all(e[50.0] < -30e3)  # downhill: the model predicts regeneration
    assert np.array_equal(e[None], e[50.0]) and np.array_equal(e[np.nan], e[50.0])  # unknown: no taper
    assert np.all(e[95.0] > e[50.0] + 10e3) and np.all(e[99.0] > e[95.0])  # fuller: less regeneration
    cap = -veh.regen_max_w * 3.0 / 8.0  # at 95 % the limit is 3/8 of 30 kW
    dur = np.array([s.duration_s for s in run[95.0]])
    dev = np.array([s.known_j for s in run[95.0]])
    assert np.all(dev >= cap * dur - 1.0)  # the known energy carries the tapered limit, never more
    assert np.all(e[99.0] > 0)  # full: no regeneration at all, only the devices draw
    args = (np.arange(3.0), np.full(3, 14.0), np.full(3, 20.0), np.full(3, 1650.0), np.full(3, -4.0))
    args += (np.zeros(3), np.full(3, np.nan))
    low, full = (
        tm.interval_rates(*args, soc_pct=np.full(3, 50.0)),
        tm.interval_rates(*args, soc_pct=np.full(3, 99.0)),
    )
    assert np.array_equal(tm.interval_rates(*args), low, equal_nan=True)  # the keyword's default: unknown
    assert np.any(low[:, REGEN_REGRESSOR] != 0) and np.all(full[:, REGEN_REGRESSOR] == 0)  # held at 0 kW
    assert np.all(full[:, KNOWN] == 0.0)


def test_soc_outside_0_100_is_unknown_and_the_sample_is_kept(leaf):
    veh, model = leaf
    tm = TraceModel.from_model(model)
    base = downhill(veh, None)
    bad = downhill(veh, 150.0)
    a, b = Segmenter(SegmenterConfig(), tm), Segmenter(SegmenterConfig(), tm)
    assert predicted(a.push(base), model).tolist() == predicted(b.push(bad), model).tolist()
    assert b.counts.samples_out_of_range == 0 and b.counts.samples_nonfinite == 0


def test_segments_with_soc_are_chunk_invariant_and_resume_exactly(leaf):
    veh, model = leaf
    tm = TraceModel.from_model(model)
    tel = downhill(veh, None, duration_s=600.0)
    tel.soc_pct = np.linspace(99.0, 85.0, len(tel))  # across the whole taper
    tel.soc_pct[100:140] = np.nan  # a stretch without a reading
    whole = Segmenter(SegmenterConfig(), tm).push(tel)

    def fields(segs):
        return [
            tuple("nan" if isinstance(x, float) and x != x else x for x in dataclasses.astuple(s))
            for s in segs
        ]

    for chunk in (1, 3, 77, 500):
        seg = Segmenter(SegmenterConfig(), tm)
        parts = []
        for a in range(0, len(tel), chunk):
            parts += seg.push(tel.slice(a, a + chunk))
            if a == 2 * chunk:  # checkpoint through JSON mid-stream, carry on in a new segmenter
                state = json.loads(json.dumps(seg.state_dict()))
                assert len(state["prev"]) == 10  # t, v, P, T, m, grade, wind, device, SOC, cabin
                seg = Segmenter(SegmenterConfig(), tm)
                seg.load_state_dict(state)
        assert fields(parts) == fields(whole), chunk


def test_a_segmenter_state_from_before_the_soc_column_resumes(leaf):
    veh, model = leaf
    tm = TraceModel.from_model(model)
    tel = downhill(veh, None, duration_s=300.0)
    whole = Segmenter(SegmenterConfig(), tm).push(tel)
    seg = Segmenter(SegmenterConfig(), tm)
    parts = seg.push(tel.slice(0, 101))
    state = json.loads(json.dumps(seg.state_dict()))
    state["prev"] = state["prev"][:8]  # as a checkpoint written before the SOC column has it
    seg = Segmenter(SegmenterConfig(), tm)
    seg.load_state_dict(state)
    parts += seg.push(tel.slice(101, len(tel)))
    assert [s.energy_j for s in parts] == [s.energy_j for s in whole]
    assert predicted(parts, model).tolist() == predicted(whole, model).tolist()
    state["prev"] = state["prev"][:5]
    with pytest.raises(ValueError, match="5 sample columns"):
        Segmenter(SegmenterConfig(), tm).load_state_dict(state)


def test_taper_fraction_slope_is_the_bounds_derivative_in_the_end_fraction():
    e = np.array(
        [-1e6, -1e6, -1e6, -1e4, 2e5, -1e6, -1e6]
    )  # held, held, held, below the limit, traction, ...
    soc = np.array([99.0, 94.0, 80.0, 99.0, 99.0, np.nan, 99.0])
    t, v = np.full(7, 10.0), np.array([10.0] * 6 + [1.0])  # ... unknown SOC, below the cut-off
    slope = TAPER.taper_fraction_slope(e, t, v, soc)
    h = 1e-6
    up = dataclasses.replace(TAPER, soc_taper_fraction=TAPER.soc_taper_fraction + h)
    fd = (up.bound(e, t, v, soc) - TAPER.bound(e, t, v, soc)) / h
    assert np.allclose(slope, fd, rtol=1e-6, atol=1e-3)
    assert slope[0] == pytest.approx(-30e3 * 10.0) and slope[1] == pytest.approx(-30e3 * 10.0 * 0.5)
    assert np.all(slope[2:] == 0.0)  # below the taper, below the limit, traction, unknown SOC, cut-off
    assert np.all(TAPER.taper_fraction_slope(e, t, v, None) == 0.0)


def test_the_taper_is_learnt_online_and_the_learnt_model_predicts_what_the_online_model_does(leaf):
    """Issue 22: a battery that leaves 30 % of its regeneration limit at full charge where the file says 0; the
    imm's ``taper`` link group learns the fraction from the battery's segments (where the tapered limit holds),
    the learnt model's vehicle carries it, and that model predicts what the online model predicts."""
    from gbe_filters.filters.online import OnlineModel

    veh, model = leaf
    truth = model.with_vehicle(veh.with_changes(regen_soc_taper_fraction=0.3))
    tm = TraceModel.from_model(model)
    full, half = (Segmenter(SegmenterConfig(), tm).push(downhill(veh, s)) for s in (99.0, 50.0))
    assert all(s.taper_j < -10e3 for s in full) and all(s.taper_j == 0.0 for s in half)
    plant = OnlineModel(truth, estimator="none")
    seen = {
        id(s): plant.predict(t)[0]  # what the true battery measures: the same trace through the true taper
        for segs, soc in ((full, 99.0), (half, 50.0))
        for s, t in zip(
            segs, Segmenter(SegmenterConfig(), TraceModel.from_model(truth)).push(downhill(veh, soc))
        )
    }
    segs = [dataclasses.replace(s, energy_j=seen[id(s)]) for s in (full + half) * 10]
    online = OnlineModel(model, estimator="imm")
    assert "taper" in online.estimators["main"].link_terms
    before = [online.predict(s)[0] for s in full]
    for s in segs:
        online.update(s)
    added = online.estimators["main"].link_corrections["taper_fraction"]
    assert added == pytest.approx(0.3, abs=0.02)
    learnt = online.current_model()
    assert learnt.vehicle.regen_soc_taper_fraction == pytest.approx(added, rel=1e-12)
    # the learnt model, as a frozen prior of its own segments, predicts what the online model predicts
    again = Segmenter(SegmenterConfig(), TraceModel.from_model(learnt)).push(downhill(veh, 99.0))
    frozen = [OnlineModel(learnt, estimator="none").predict(s)[0] for s in again]
    after = [online.predict(s)[0] for s in full]
    assert frozen == pytest.approx(after, rel=1e-9)  # exact: the same intervals held at the limit
    assert np.mean(np.abs(np.array(after) - [seen[id(s)] for s in full])) < 0.05 * np.mean(
        np.abs(np.array(before) - [seen[id(s)] for s in full])
    )
    restored = OnlineModel.from_state_dict(online.state_dict())
    assert [restored.predict(s)[0] for s in full] == after
    plain = model.with_vehicle(veh.with_changes(regen_soc_taper_pct=None))
    assert "taper" not in OnlineModel(plain, estimator="imm").estimators["main"].link_terms


def test_a_segmenter_state_from_before_the_warm_up_and_taper_rows_resumes(leaf):
    """A checkpoint's trace integrals without the two link rows (warm-up, taper) resume with them at 0: the segment
    in progress's taper counts from the checkpoint on, everything else is as in one run."""
    from gbe_filters.model.trace import TAPER_J, WARMUP_J

    veh, model = leaf
    tm = TraceModel.from_model(model)
    tel = downhill(veh, 99.0, duration_s=300.0)
    whole = Segmenter(SegmenterConfig(), tm).push(tel)
    seg = Segmenter(SegmenterConfig(), tm)
    parts = seg.push(tel.slice(0, 101))
    k = len(parts)  # the segment in progress at the checkpoint
    state = json.loads(json.dumps(seg.state_dict()))
    for cum in (state["cum2"], state["seg"]["cum2"]):
        del cum[WARMUP_J : TAPER_J + 1]  # as a checkpoint written before the rows has it
    seg = Segmenter(SegmenterConfig(), tm)
    seg.load_state_dict(state)
    parts += seg.push(tel.slice(101, len(tel)))
    assert len(parts) == len(whole) >= 3
    assert predicted(parts, model).tolist() == predicted(whole, model).tolist()
    ends = [s.taper_j for s in parts[:k]] + [s.taper_j for s in parts[k + 1 :]]
    # before and after it as in one run (to the rounding of a running sum begun at 0)
    assert ends == pytest.approx(
        [s.taper_j for s in whole[:k]] + [s.taper_j for s in whole[k + 1 :]], rel=1e-12
    )
    assert whole[k].taper_j < parts[k].taper_j < 0.0  # the one in progress: from the checkpoint on


def test_an_imm_state_whose_taper_group_learnt_a_scale_is_refused(leaf):
    """A version-2 state with a taper group comes from the development version that learnt a scale there: its
    correction means something else now, so it is refused (a version-2 state without one still loads)."""
    from gbe_filters.errors import EstimatorStateError
    from gbe_filters.filters.imm import ImmEstimator

    veh, model = leaf
    est = ImmEstimator.shared(model)["main"]
    d = est.state_dict()
    assert d["version"] == 3 and "taper" in d["link_terms"]
    ImmEstimator.from_state_dict(d)
    with pytest.raises(EstimatorStateError, match="taper link group is from before"):
        ImmEstimator.from_state_dict({**d, "version": 2})
    plain = ImmEstimator.shared(model.with_vehicle(veh.with_changes(regen_soc_taper_pct=None)))["main"]
    ImmEstimator.from_state_dict({**plain.state_dict(), "version": 2})
