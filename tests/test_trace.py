"""Trace-integrated segments (gbe_filters.model.trace, drivers.segmenter): the regressor integrated along the trace."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.filters.online import OnlineModel
from gbe_filters.fit.training import TrainingConfig, fit_model
from gbe_filters.model.battery import battery_force, device_power, wheel_force
from gbe_filters.model.greybox import N_DEVICE, GreyBoxModel
from gbe_filters.model.trace import TraceModel
from gbe_filters.model.vehicle_file import load_preset


def stop_and_go(
    vehicle,
    seed: int = 0,
    duration_s: float = 1500.0,
    dt: float = 0.2,
    measured_hvac: bool = False,
    temperature_c: float = 10.0,
) -> Telemetry:
    """Accelerate, cruise, brake to a stop, wait -- repeated; battery power from the vehicle's own physics."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, dt)
    v = np.zeros_like(t)
    i = 0
    while i < len(t):
        top, acc, dec = rng.uniform(8, 22), rng.uniform(1.0, 2.0), rng.uniform(1.0, 2.5)
        up, cruise, down, wait = (
            int(top / acc / dt),
            int(rng.uniform(5, 40) / dt),
            int(top / dec / dt),
            int(rng.uniform(2, 15) / dt),
        )
        prof = np.concatenate(
            [np.linspace(0, top, up), np.full(cruise, top), np.linspace(top, 0, down), np.zeros(wait)]
        )
        v[i : i + len(prof)] = prof[: len(t) - i]
        i += len(prof)
    n = len(t)
    m = np.full(n, vehicle.mass_range_kg[0] + 80.0)
    grade = 1.5 * np.sin(t / 90.0)
    temp = np.full(n, temperature_c)
    wind = np.zeros(n)
    acc = np.gradient(v, t)
    f = (
        wheel_force(np.maximum(v, 1e-6), temp, m, grade, wind, vehicle)
        + m * vehicle.rotational_mass_factor * acc
    )
    dev = device_power(temp, vehicle)
    power = battery_force(f, np.maximum(v, 1e-6), vehicle) * v + dev
    hvac = (dev - vehicle.aux_w) if measured_hvac else np.full(n, np.nan)
    return Telemetry(t, v, power, temp, grade, m, wind, hvac)


@pytest.fixture(scope="module")
def leaf():
    veh = load_preset("leaf-2013-24").with_changes(eta_regen=0.7)
    # gbe fit's default 400 sets (seed 0). The worst segment's error below is the polynomial's fit error,
    # not the trace's, and it depends on the training draw: 2.2-3.6 % over seeds 0-4 at 400 sets (2.3-4.4 %
    # at 160 sets with the former constant rolling); with this seed 4.6 % at 160 sets, 2.2 % at 400.
    return veh, fit_model(TrainingConfig(vehicle=veh, n_sets=400, n_points=40))


def _errors(segs, model):
    th = model.theta["main"]
    trace = np.array([(np.dot(s.regressor, th) + s.known_j) / s.energy_j - 1 for s in segs])
    mean = np.array(
        [
            float(
                model.energy(
                    s.speed_ms,
                    s.temperature_c,
                    s.mass_kg,
                    s.grade_deg,
                    s.wind_ms,
                    distance=s.distance_m,
                    allow_extrapolation=True,
                )
            )
            / s.energy_j
            - 1
            for s in segs
        ]
    )
    return np.abs(trace), np.abs(mean)


def test_trace_regressor_is_exact_where_the_mean_speed_one_is_not(leaf):
    """Stop-and-go with 70 % regeneration: the traced regressor predicts each segment, the mean speed does not."""
    veh, model = leaf
    tel = stop_and_go(veh)
    segs = Segmenter(SegmenterConfig(), TraceModel.from_model(model)).push(tel)
    assert len(segs) >= 10 and all(s.regressor is not None for s in segs)
    big = np.array(
        [abs(s.energy_j) > 20e3 for s in segs]
    )  # relative errors of near-zero energies mean little
    trace, mean = _errors(segs, model)
    assert np.mean(trace[big]) < 0.01 and np.max(trace[big]) < 0.03
    assert np.mean(mean[big]) > 5 * np.mean(trace[big])
    ms = Segmenter(SegmenterConfig(regressor="mean-speed"), TraceModel.from_model(model)).push(tel)
    assert all(s.regressor is None for s in ms) and [s.distance_m for s in ms] == [s.distance_m for s in segs]


def test_measured_hvac_replaces_the_models_device_terms(leaf):
    veh, model = leaf
    tel = stop_and_go(veh, seed=3, measured_hvac=True, temperature_c=-5.0)
    segs = Segmenter(SegmenterConfig(), TraceModel.from_model(model)).push(tel)
    for s in segs:
        assert np.allclose(s.regressor[:N_DEVICE], 0.0)  # the model's HVAC terms leave the regressor ...
        assert s.device_j == pytest.approx(
            s.duration_s * float(device_power(-5.0, veh)), rel=1e-9
        )  # ... measured in
    trace, _ = _errors(segs, model)
    big = np.array([abs(s.energy_j) > 20e3 for s in segs])
    assert np.mean(trace[big]) < 0.01
    unknown = Segmenter(SegmenterConfig(), TraceModel.from_model(model)).push(
        stop_and_go(veh, seed=3, temperature_c=-5.0)
    )
    assert all(np.isnan(s.device_j) and np.any(np.asarray(s.regressor[:N_DEVICE]) != 0) for s in unknown)


def test_trace_segments_are_chunk_invariant_and_resume_exactly(leaf):
    veh, model = leaf
    tel = stop_and_go(veh, seed=5, duration_s=600.0, measured_hvac=True)
    tm = TraceModel.from_model(model)
    whole = Segmenter(SegmenterConfig(), tm).push(tel)

    def fields(segs):  # every field, exactly (NaN as a marker: NaN != NaN)
        return [
            tuple("nan" if isinstance(x, float) and x != x else x for x in dataclasses.astuple(s))
            for s in segs
        ]

    for chunk in (1, 2, 7, 333, 1000):
        seg = Segmenter(SegmenterConfig(), tm)
        parts = []
        for a in range(0, len(tel), chunk):
            parts += seg.push(tel.slice(a, a + chunk))
            if a == 2 * chunk:  # checkpoint mid-stream through JSON and carry on in a new segmenter
                state = json.loads(json.dumps(seg.state_dict()))
                seg = Segmenter(SegmenterConfig(), tm)
                seg.load_state_dict(state)
        # bit for bit, the gross energy and the regeneration split too (a BLAS product over the chunk's
        # intervals once made them depend on the chunk length in the last bit)
        assert fields(parts) == fields(whole), chunk


def test_online_model_learns_from_trace_segments_steady_or_not(leaf):
    """A car with 10 % more rolling resistance, learnt from stop-and-go segments only."""
    veh, model = leaf
    aged = veh.with_changes(c1=veh.c1 * 1.10)
    tm = TraceModel.from_model(model)
    segs = Segmenter(SegmenterConfig(), tm).push(stop_and_go(aged, seed=7, duration_s=6000.0))
    assert sum(not s.steady for s in segs) > len(segs) / 2
    om = OnlineModel(model, estimator="kf", saturation=None)
    errs = []
    for s in segs:
        up = om.step(s)
        assert up.status == "updated"
        errs.append(abs(up.predicted_j / s.energy_j - 1) if abs(s.energy_j) > 20e3 else np.nan)
    errs = np.array(errs)
    first, last = np.nanmean(errs[:10]), np.nanmean(errs[-20:])
    assert last < 0.5 * first
    frozen = OnlineModel(model, estimator="none")
    assert (
        np.nanmean([abs(frozen.predict(s)[0] / s.energy_j - 1) for s in segs[-20:] if abs(s.energy_j) > 20e3])
        > last
    )


def test_mean_speed_config_ignores_a_segments_trace(leaf):
    veh, model = leaf
    seg = Segmenter(SegmenterConfig(), TraceModel.from_model(model)).push(
        stop_and_go(veh, seed=2, duration_s=400.0)
    )[0]
    om = OnlineModel(model, regressor="mean-speed")
    p = om.prepare([seg])[0]
    assert not p.traced and p.known == 0.0
    assert OnlineModel(model).prepare([seg])[0].traced


def test_paper_car_trace_model_is_lossless():
    tm = TraceModel.from_model(GreyBoxModel.default())
    assert tm.regen.lossless and tm.eta_traction == 1.0


def test_steep_trace_segments_update_mean_speed_ones_are_extrapolated(leaf):
    """A mean grade beyond the fit's range: a traced segment is the model's own physics (linear in sin(grade))."""
    from dataclasses import replace

    veh, model = leaf
    seg = Segmenter(SegmenterConfig(), TraceModel.from_model(model)).push(stop_and_go(veh, seed=4))[2]
    steep = replace(seg, grade_deg=model.ranges["grade_deg"][1] + 2.0)
    assert OnlineModel(model).step(steep).status == "updated"
    up = OnlineModel(model, regressor="mean-speed").step(steep)
    assert up.status == "skipped" and up.reason == "out_of_range" and up.extrapolated
    hot = replace(seg, temperature_c=model.ranges["temperature_c"][1] + 5.0)  # temperature is still checked
    assert OnlineModel(model).step(hot).reason == "out_of_range"


@pytest.mark.parametrize("law", ["constant", "ideal-gas"])
def test_power_basis_is_the_regressor_in_power_form_reversing_and_tail_included(law):
    """psi = phi(max(v, 1e-9), env) v / d_u with the device rows T^i / d_u (the definition the rows implement),
    the drag's rows at the vehicle's air density."""
    from gbe_filters.model.greybox import regressor

    model = GreyBoxModel.default()
    model.vehicle = model.vehicle.with_changes(air_density_law=law)
    tm = TraceModel.from_model(model)
    assert tm.air_density_law == law
    rng = np.random.default_rng(4)
    n = 400
    v = np.concatenate([rng.uniform(-3.0, 40.0, n - 2), [0.0, -1.5]])  # reversing samples and a stop
    T, m, g = rng.uniform(-20, 45, n), rng.uniform(1000, 1200, n), rng.uniform(-6, 6, n)
    w = rng.uniform(-20, 20, n)  # both wind regimes
    psi = tm.power_basis(v, T, m, g, w)
    ref = (
        regressor(np.maximum(v, 1e-9), T, m, g, w, model.wind_switch_ms, model.tail_basis, law)
        * (v / 500.0)[:, None]
    )
    ref[:, :N_DEVICE] = np.stack([T**i for i in range(N_DEVICE)], axis=1) / 500.0
    scale = np.abs(ref).max(axis=0)  # per column (a cancellation in T^3 is relative to the column's size)
    assert np.all(np.abs(psi - ref) <= 1e-12 * scale), np.max(
        np.abs(psi - ref) / np.where(scale > 0, scale, 1.0)
    )


def test_measured_devices_take_the_model_terms_out_even_where_temperature_is_unknown():
    tm = TraceModel.from_model(GreyBoxModel.default())
    t = np.array([0.0, 1.0, 2.0])
    r = tm.interval_rates(
        t,
        np.array([10.0, 11.0, 12.0]),
        np.array([20.0, np.nan, 20.0]),
        np.full(3, 1100.0),
        np.zeros(3),
        np.zeros(3),
        np.array([500.0, 500.0, 500.0]),
    )
    assert np.all(r[:, :N_DEVICE] == 0.0)  # the measured power replaces the device terms (not NaN x 0)
