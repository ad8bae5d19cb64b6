"""One car, many logs: ``gbe replay FILE... --vehicle V`` through one estimator, per-trip figures, the updated
model as the next prior, the measured-vs-predicted plot (issue 13), on synthetic TUM i3 logs."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from csv_fixtures import I3_SUMMER, I3_WITH_HEATER, drive, i3_bytes, leaf_text, write

from gbe_filters.filters.baselines import running_mean, scale_factor, trip_errors
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.replay.cli import main
from gbe_filters.replay.config import fitted_vehicle_model


def _var_without_structure(x: dict) -> float:
    """What a trip's ahead prediction's parameter, noise and sampling variance were (its std less sigma_s G)."""
    return (
        x["predicted_ahead_std_j"] ** 2
        - (x["predicted_ahead_structure_rel"] * x["predicted_ahead_gross_j"]) ** 2
    )


def _assert_structure_learnt(t: list[dict]) -> None:
    """Trips 1 and 2's sigma_s^2 = (nu0 s0^2 + n s_hat^2) / (nu0 + n), s_hat^2 = sum max((P - M)^2 - var, 0) / sum G^2
    over the n trips before, x nu / (nu - 2) (x 3 while nu <= 3)."""
    from gbe_filters.filters.noise import STRUCTURE_PRIOR_REL as s0
    from gbe_filters.filters.noise import STRUCTURE_PRIOR_TRIPS as nu0

    for n in (1, 2):
        excess = sum(
            max((x["predicted_ahead_j"] - x["measured_j"]) ** 2 - _var_without_structure(x), 0.0)
            for x in t[:n]
        )
        g2 = sum(x["predicted_ahead_gross_j"] ** 2 for x in t[:n])
        nu = nu0 + n
        want = (nu0 * s0**2 + n * excess / g2) / nu * (nu / (nu - 2.0) if nu > 3 else 3.0)
        assert t[n]["predicted_ahead_structure_rel"] ** 2 == pytest.approx(want, rel=1e-9, abs=1e-15)


TRIP_KEYS = ("log", "distance_m", "energy_out_j", "segments", "measured_j", "predicted_j")


@pytest.fixture(scope="module")
def trips(tmp_path_factory):
    d = tmp_path_factory.mktemp("i3")
    paths = []
    for k, cols in enumerate((I3_SUMMER, I3_WITH_HEATER, I3_SUMMER)):
        paths.append(
            write(d / f"TripA0{k + 1}.csv.gz", i3_bytes(drive(4000, dt=0.1, seed=40 + k), cols), gz=True)
        )
    return paths


def run(capsys, *argv) -> tuple[int, str, str]:
    try:
        code = main(["replay", *map(str, argv)])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


I3 = ("--profile", "tum-i3", "--vehicle", "bmw-i3-60ah", "--json", "--quiet")
"""The arguments of a replay of the i3 trips as the i3's own model, with a JSON summary."""


def test_many_logs_one_estimator_trips_csv_model_and_plot(capsys, trips, tmp_path):
    seg_csv, model, png = tmp_path / "seg.csv", tmp_path / "next.json", tmp_path / "replay.png"
    code, out, err = run(
        capsys,
        *trips,
        *I3,
        "--out",
        seg_csv,
        "--save-model",
        model,
        "--plot",
        png,
    )
    assert code == 0, err
    s = json.loads(out)
    assert [t["log"] for t in s["trips"]] == [p.name for p in trips] and s["vehicle"] == "bmw-i3-60ah"
    for t in s["trips"]:
        assert all(k in t for k in TRIP_KEYS) and t["segments"] >= 5
    assert sum(t["distance_m"] for t in s["trips"]) == pytest.approx(s["distance_m"], rel=1e-12)
    assert sum(t["energy_out_j"] for t in s["trips"]) == pytest.approx(s["energy_out_j"], rel=1e-9)
    with open(seg_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {"log", "measured_j", "predicted_j"} <= set(rows[0])
    for t in s["trips"]:  # the trip sums are the CSV's rows of that log (each prediction before its update)
        mine = [r for r in rows if r["log"] == t["log"]]
        assert len(mine) == t["segments"]
        assert sum(float(r["measured_j"]) for r in mine) == pytest.approx(t["measured_j"], rel=1e-9)
        assert sum(float(r["predicted_j"]) for r in mine) == pytest.approx(t["predicted_j"], rel=1e-9)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and s["plot"] == str(png)
    nxt = GreyBoxModel.load(model)  # the updated model: a prior for the next run
    prior = fitted_vehicle_model("bmw-i3-60ah")
    assert nxt.vehicle.name == "bmw-i3-60ah" and not np.array_equal(nxt.theta["main"], prior.theta["main"])
    assert nxt.metadata["online"]["n_updated"] == sum(t["segments"] for t in s["trips"])
    code, out, err = run(
        capsys, trips[-1], "--profile", "tum-i3", "--model", model, "--estimator", "none", "--json", "--quiet"
    )
    assert code == 0, err
    again = json.loads(out)
    assert again["trips"][0]["segments"] == s["trips"][-1]["segments"]


def test_the_files_run_through_one_estimator_in_the_given_order(capsys, trips):
    """Replaying A, B, C continues one state: C's predictions differ from C replayed alone."""
    code, out, err = run(
        capsys, *trips, "--profile", "tum-i3", "--vehicle", "bmw-i3-60ah", "--json", "--quiet"
    )
    assert code == 0, err
    chained = json.loads(out)["trips"][-1]
    code, out, err = run(
        capsys, trips[-1], "--profile", "tum-i3", "--vehicle", "bmw-i3-60ah", "--json", "--quiet"
    )
    alone = json.loads(out)["trips"][0]
    assert chained["measured_j"] == pytest.approx(alone["measured_j"], rel=1e-12)  # the same segments ...
    assert chained["predicted_j"] != alone["predicted_j"]  # ... predicted by a model that learnt from A and B


def test_bad_options_are_one_line_errors(capsys, trips, tmp_path):
    for argv, msg in (
        (["--link-groups", "brakes"], "give link groups among"),
        (["--link-groups", "base", "--estimator", "rls"], "--link-groups applies to --estimator imm"),
        (["--vehicle", "no-such-car"], "no-such-car"),
        (["--save-model", trips[0]], ""),
        (["--plot", trips[1]], ""),
    ):
        code, out, err = run(capsys, *trips, "--profile", "tum-i3", *argv)
        assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, (argv, err)
        assert msg in err
    assert all(p.stat().st_size > 1000 for p in trips)  # inputs untouched


def test_link_groups_option_reaches_the_estimator(capsys, trips):
    code, out, err = run(capsys, trips[0], *I3, "--link-groups", "none")
    assert code == 0, err
    groups = json.loads(out)["correction_groups"]
    assert set(groups) == {"hvac", "rolling", "gravity", "aero"}
    code, out, err = run(capsys, trips[0], *I3, "--link-groups", "base,kinetic")
    assert set(json.loads(out)["correction_groups"]) == {
        "hvac",
        "rolling",
        "gravity",
        "aero",
        "base",
        "kinetic",
    }


def test_hvac_report_says_where_the_device_energy_came_from(capsys, trips, tmp_path):
    """A log with HVAC columns feeds measured device energy (a known input); one without falls back to the law."""
    bare = write(
        tmp_path / "TripX.csv.gz",
        i3_bytes(drive(4000, dt=0.1, seed=7), [c for c in I3_SUMMER if c != "AirCon Power [kW]"]),
        gz=True,
    )
    seg_csv = tmp_path / "seg.csv"
    code, out, err = run(capsys, trips[1], bare, *I3, "--out", seg_csv)
    assert code == 0, err
    s = json.loads(out)
    with open(seg_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    measured = [r for r in rows if r["device_j"] != "nan"]
    hv = s["hvac"]
    assert hv["source"] == "mixed" and hv["segments_measured"] == len(measured) > 0
    assert {r["log"] for r in measured} == {trips[1].name}  # the bare log's segments use the model's law
    assert hv["segments_model_law"] + hv["segments_partly_measured"] == s["trips"][1]["segments"]
    assert hv["segments_partly_measured"] == 0 and hv["complete"]
    assert hv["segments_model_law"] == len(rows) - len(measured)
    assert (
        hv["measured_j"] == pytest.approx(sum(float(r["device_j"]) for r in measured), rel=1e-9)
        and hv["measured_j"] > 0
    )


# -- the baselines the real-drive benchmark compares with ------------------------------------------
def test_baselines_predict_before_they_see_a_segment():
    m = np.array([100.0, 120.0, 80.0, 100.0])
    d = np.array([500.0, 500.0, 250.0, 500.0])
    prior = np.array([90.0, 90.0, 45.0, 90.0])
    rm = running_mean(m, d, prior)
    assert rm.tolist() == [
        90.0,
        100.0,
        55.0,
        300.0 / 1250.0 * 500.0,
    ]  # energy per metre before, times the length
    sf = scale_factor(m, prior, forgetting=1.0, p0=1e14)  # (almost) no prior weight: least squares
    assert sf[0] == 90.0 and sf[1] == pytest.approx(
        90.0 * 100.0 / 90.0, rel=1e-6
    )  # k learnt from segment 0 only
    assert sf[2] == pytest.approx(45.0 * (100 * 90 + 120 * 90) / (90**2 + 90**2), rel=1e-6)
    e = trip_errors(["a", "a", "b", "b"], m, prior)
    assert e["trip_errors"] == pytest.approx([180 / 220 - 1, 135 / 180 - 1])
    assert e["wape"] == pytest.approx((10 + 30 + 35 + 10) / 400)
    assert running_mean(
        np.array([np.nan, 50.0]), np.array([500.0, 500.0]), np.array([40.0, 40.0])
    ).tolist() == [40.0, 40.0]


def test_hvac_report_in_checkpoints():
    """The report resumes with its counts; a checkpoint older than the report resumes with it marked incomplete;
    wrong types in a hand-made state are refused."""
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.replay.tracker import OnlineTracker

    tr = OnlineTracker(OnlineModel(GreyBoxModel.default()))
    tr.hvac.update(segments_measured=3, segments_model_law=2, measured_j=1.5e6, measured_s=90.0)
    state = json.loads(json.dumps(tr.state_dict()))
    back = OnlineTracker(OnlineModel(GreyBoxModel.default()))
    back.load_state_dict(state)
    assert back.hvac == tr.hvac and back.hvac_complete
    old = {k: v for k, v in state.items() if k not in ("hvac", "hvac_complete")}
    back.load_state_dict(old)
    assert not back.hvac_complete and back.hvac["segments_measured"] == 0  # counted from the resume on
    for bad in (
        {"segments_measured": 2.7},
        {"segments_model_law": -5},
        {"measured_j": "nan"},
        {"measured_j": 1e400},
        {"measured_s": -1.0},
    ):
        with pytest.raises(ValueError, match="hvac"):
            back.load_state_dict({**state, "hvac": {**state["hvac"], **bad}})


def test_extrapolated_segments_are_predicted_counted_and_in_every_total(capsys, trips):
    """Outside the model's ranges a prediction is still made, flagged and summed: never 0 J against 0 J (issue 22)."""
    code, out, err = run(capsys, *trips, *I3, "--mass", "3000")  # the i3 model spans 1245-1695 kg
    assert code == 0, err
    s = json.loads(out)
    assert s["segments"] > 10 and s["segments_extrapolated"] == s["segments"]
    for t in s["trips"]:
        assert t["segments"] > 0 and t["segments_compared"] == t["segments"], t
        assert t["segments_extrapolated"] == t["segments"], t
        assert t["measured_j"] > 0 and t["predicted_j"] > 0 and t["trip_error"] is not None, t
    assert s["segments_with_prediction"] == s["segments"]
    within = json.loads(run(capsys, *trips, *I3)[1])
    assert all(t["segments_extrapolated"] == 0 for t in within["trips"])
    # heavier than the model knows: the extrapolated predictions are larger than the in-range ones
    assert sum(t["predicted_j"] for t in s["trips"]) > sum(t["predicted_j"] for t in within["trips"])


def test_the_mass_comes_from_mass_or_the_models_vehicle_never_the_profile(capsys, trips, tmp_path):
    """Rows without a mass column: ``--mass`` > the model's own vehicle (kerb + a driver); a profile is not a car."""

    def masses(*argv) -> list[float]:
        out = tmp_path / "seg.csv"
        code, _, err = run(capsys, trips[0], "--profile", "tum-i3", "--quiet", "--out", out, *argv)
        assert code == 0, err
        with out.open() as fh:
            m = [float(r["mass_kg"]) for r in csv.DictReader(fh)]  # segment means of the rows' masses
        assert m
        return [min(m), max(m)]

    assert masses("--vehicle", "bmw-i3-60ah") == pytest.approx([1320.0] * 2, rel=1e-12)  # 1245 kg + 75 kg
    assert masses("--vehicle", "bmw-i3-60ah", "--mass", "1500") == pytest.approx([1500.0] * 2, rel=1e-12)
    assert masses() == pytest.approx([1075.0] * 2, rel=1e-12)  # the default model: the paper's car, 1000 + 75


def test_day_by_day_with_the_saved_model_predicts_what_one_replay_predicts(capsys, trips, tmp_path):
    """``--save-model`` keeps the online state: replaying one log a day continues exactly (issue 23)."""

    def predicted(csv_path):
        with open(csv_path, newline="") as fh:
            return [(r["log"], float(r["predicted_j"])) for r in csv.DictReader(fh)]

    whole = tmp_path / "whole.csv"
    code, out, err = run(capsys, *trips, *I3, "--out", whole)
    assert code == 0, err
    rows, model = [], None
    for k, log in enumerate(trips):
        seg, nxt = tmp_path / f"day{k}.csv", tmp_path / f"m{k}.json"
        code, out, err = run(
            capsys, log, *I3, "--out", seg, "--save-model", nxt, *(["--model", model] if model else [])
        )
        assert code == 0, err
        assert json.loads(out)["continued_model_state"] is (model is not None)
        rows += predicted(seg)
        model = nxt
    # bit-identical, segment by segment (the segmenter restarts its running integrals at each log)
    one = predicted(whole)
    assert [r[0] for r in rows] == [r[0] for r in one]
    assert [r[1] for r in rows] == [r[1] for r in one]
    # with other estimator options the saved file is a prior (its learnt theta), not a continuation
    code, out, err = run(
        capsys, trips[-1], "--profile", "tum-i3", "--model", model, "--estimator", "rls", "--json", "--quiet"
    )
    assert code == 0, err
    assert json.loads(out)["continued_model_state"] is False


def test_replay_reports_the_consistency_of_its_predictive_std(capsys, trips, tmp_path):
    seg = tmp_path / "seg.csv"
    code, out, err = run(capsys, *trips, *I3, "--out", seg)
    assert code == 0, err
    c = json.loads(out)["consistency"]
    with open(seg, newline="") as fh:
        rows = list(csv.DictReader(fh))
    later = [r for r in rows if r["log"] != trips[0].name]
    z2 = [
        (float(r["measured_j"]) - float(r["predicted_j"])) ** 2 / float(r["predicted_std_j"]) ** 2
        for r in later
    ]
    assert c["over"] == "trips after the first" and c["segments"] == len(later)
    assert c["nis_mean"] == pytest.approx(float(np.mean(z2)), rel=1e-9)
    assert c["coverage_90"] == pytest.approx(float(np.mean(np.array(z2) <= 1.6448536269514722**2)), rel=1e-12)
    assert all(float(r["predicted_std_j"]) >= float(r["parameter_std_j"]) > 0 for r in rows)
    code, out, err = run(capsys, *trips, "--profile", "tum-i3", "--vehicle", "bmw-i3-60ah")
    assert "the 90% interval covers" in out


def test_each_trip_is_predicted_ahead_by_the_model_as_it_stood_before_it(capsys, trips):
    """``predicted_ahead_j``: nothing learnt inside the trip. The first trip's is the frozen prior's prediction."""
    code, out, err = run(capsys, *trips, *I3)
    assert code == 0, err
    s = json.loads(out)
    code, out, err = run(capsys, trips[0], *I3, "--estimator", "none")
    frozen = json.loads(out)["trips"][0]
    first, later = s["trips"][0], s["trips"][1:]
    assert first["predicted_ahead_j"] == pytest.approx(frozen["predicted_j"], rel=1e-9)
    assert first["predicted_ahead_j"] != pytest.approx(
        first["predicted_j"], rel=1e-6
    )  # in-trip learning differs
    assert all(t["predicted_ahead_std_j"] > 0 for t in s["trips"])
    ta = s["trip_ahead"]
    m = np.array([t["measured_j"] for t in later])
    p = np.array([t["predicted_ahead_j"] for t in later])
    assert ta["trips"] == len(later) and ta["energy_weighted_error"] == pytest.approx(
        float(np.abs(p - m).sum() / np.abs(m).sum()), rel=1e-12
    )
    big = np.abs(m) >= 3.6e6
    assert ta["trips_1kwh"] == big.sum() > 0  # the synthetic trips are 4 km: ~0.5 kWh or more each
    assert ta["median_error_1kwh"] == pytest.approx(float(np.median(np.abs(p[big] / m[big] - 1))), rel=1e-12)


def test_the_trip_ahead_std_learns_a_structure_term_from_the_trips_before(capsys, trips):
    """sigma_s^2 = (nu0 s0^2 + n s_hat^2) / (nu0 + n), s_hat^2 = sum max((P - M)^2 - var, 0) / sum G^2 over the n
    finished trips (G a trip's gross energy), inflated as a Student-t predictive of nu = nu0 + n degrees of freedom: x nu / (nu - 2), x 3
    while nu <= 3.  Before any trip it is the prior s0 (x 3)."""
    from gbe_filters.filters.noise import STRUCTURE_PRIOR_REL as s0

    code, out, err = run(capsys, *trips, *I3)
    assert code == 0, err
    t = json.loads(out)["trips"]

    assert t[0]["predicted_ahead_structure_rel"] ** 2 == pytest.approx(3.0 * s0**2, rel=1e-12)
    _assert_structure_learnt(t)
    # the data move it: a structure term learnt from trips differs from the prior's
    assert t[2]["predicted_ahead_structure_rel"] != pytest.approx(
        t[1]["predicted_ahead_structure_rel"], rel=1e-3
    )


def test_a_damaged_online_state_is_a_one_line_error_naming_the_file(capsys, trips, tmp_path):
    m = tmp_path / "m.json"
    code, out, err = run(capsys, trips[0], *I3, "--save-model", m)
    assert code == 0, err
    d = json.loads(m.read_text())
    for bad, msg in (
        ({"format": "x"}, "its online_state cannot be continued"),
        ([1], "online_state is not an object"),
    ):
        d["online_state"] = bad
        m.write_text(json.dumps(d))
        code, out, err = run(capsys, trips[1], *I3, "--model", m)
        assert code == 2 and err.count("\n") == 1 and str(m) in err and msg in err, err


def test_consistency_is_not_judged_on_a_handful_of_segments(capsys, trips):
    code, out, err = run(capsys, trips[0], *I3, "--segment-m", "2000")
    assert code == 0, err
    c = json.loads(out)["consistency"]
    assert 0 < c["segments"] < 30 and c["consistent"] is None


def test_the_saved_model_carries_the_predictive_terms_the_router_adds(capsys, trips, tmp_path):
    """``--save-model``: the learnt segment noise, the mean segment length and the trip structure term."""
    m = tmp_path / "m.json"
    code, out, err = run(capsys, *trips, *I3, "--save-model", m)
    assert code == 0, err
    s = json.loads(out)
    pred = GreyBoxModel.load(m).metadata["predictive"]
    rel = s["noise"]["rel"]
    assert rel <= pred["segment_noise_rel"] <= rel * np.sqrt(3.0)  # sigma with its small-sample inflation
    assert pred["segment_length_m"] == pytest.approx(s["distance_m"] / s["segments"], rel=0.05)
    # the structure term learnt from every trip of the replay, the last one too: what the next trip is predicted with
    from gbe_filters.filters.noise import trip_structure_rel2

    t = s["trips"]
    excess = sum(
        max(
            (x["predicted_ahead_j"] - x["measured_j"]) ** 2
            - (
                x["predicted_ahead_std_j"] ** 2
                - (x["predicted_ahead_structure_rel"] * x["predicted_ahead_gross_j"]) ** 2
            ),
            0.0,
        )
        for x in t
    )
    p2 = sum(x["predicted_ahead_gross_j"] ** 2 for x in t)
    assert pred["trip_structure"]["trips"] == len(t)
    assert pred["trip_structure_rel"] ** 2 == pytest.approx(trip_structure_rel2(len(t), excess, p2), rel=1e-9)


def test_the_replay_plot_shows_the_learnt_consumption_trip_by_trip(trips):
    """Issue 24: how the learnt corrections moved, from a replay's own --plot (a third panel)."""
    from gbe_filters.drivers.can_decode import DecoderConfig
    from gbe_filters.model.curve import consumption_change
    from gbe_filters.replay.config import ReplayConfig
    from gbe_filters.replay.pipeline import build_pipeline
    from gbe_filters.replay.replay_plot import replay_figure

    cfg = ReplayConfig(decoder=DecoderConfig(profile="tum-i3"), vehicle="bmw-i3-60ah")
    pipe = build_pipeline(cfg)
    pipe.tracker.enable_plot()
    from gbe_filters.drivers.frames import LineStats
    from gbe_filters.replay.logreplay import LogFrames

    models = []
    for p in trips:
        models.append(pipe.online.current_model())
        pipe.start_trip(p.name)
        for chunk in LogFrames(str(p), cfg.chunk_bytes, None, LineStats(), pipe.csv_profile):
            pipe.feed(chunk)
    rec = pipe.tracker.rows_for_plot()
    corr = rec["corrections"]
    assert [c["trip"] for c in corr] == [p.name for p in trips]
    assert corr[0]["50_kmh"] == 0.0 and corr[0]["90_kmh"] == 0.0  # before the first trip: the prior
    for c, m in zip(corr, models):
        assert c["50_kmh"] == pytest.approx(
            consumption_change(m, pipe.online.model)["50_kmh"], rel=1e-12, abs=1e-15
        )
    assert corr[-1]["50_kmh"] != 0.0  # learnt from the trips before
    fig = replay_figure(rec, {"estimator": "imm"})
    assert len(fig.axes) == 3 and "(%)" in fig.axes[2].get_ylabel()
    again = type(pipe.tracker)(pipe.online)
    again.load_state_dict(pipe.tracker.state_dict())  # a checkpoint keeps them (a resumed plot has them all)
    assert again.rows_for_plot()["corrections"] == corr


def test_a_link_group_asked_for_that_the_vehicle_cannot_use_is_said_in_one_warning(capsys, trips):
    """``--link-groups ...,warmup`` on a car without a cabin warm-up: one warning line, the rest learnt; the default
    groups warn about nothing (each is in the state where the vehicle has its term)."""
    code, out, err = run(capsys, trips[0], *I3, "--link-groups", "kinetic,warmup,taper")
    assert code == 0, err
    lines = [x for x in err.splitlines() if "link group" in x]
    assert lines == ["gbe replay: warning: link group(s) warmup not learnt: the vehicle has no cabin warm-up"]
    groups = json.loads(out)["correction_groups"]
    assert "kinetic" in groups and "taper" in groups and "warmup" not in groups  # the i3 preset tapers
    code, out, err = run(capsys, trips[0], *I3)
    assert code == 0 and "link group" not in err, err


def test_the_trip_structure_term_continues_from_a_saved_model(capsys, trips, tmp_path):
    """One log a day (--save-model, then --model) learns the trip structure term as one replay over the days: the
    saved model carries its sums, and the next day's trip is predicted ahead with the same std."""
    whole, day1, day2 = tmp_path / "whole.json", tmp_path / "d1.json", tmp_path / "d2.json"
    code, out, err = run(capsys, trips[0], trips[1], *I3, "--save-model", whole)
    assert code == 0, err
    one = json.loads(out)["trips"]
    code, out, err = run(capsys, trips[0], *I3, "--save-model", day1)
    assert code == 0, err
    code, out, err = run(capsys, trips[1], *I3, "--model", day1, "--save-model", day2)
    assert code == 0, err
    again = json.loads(out)["trips"]
    assert again[0]["predicted_ahead_std_j"] == one[1]["predicted_ahead_std_j"]
    assert again[0]["predicted_ahead_structure_rel"] == one[1]["predicted_ahead_structure_rel"]
    a, b = (GreyBoxModel.load(p).metadata["predictive"] for p in (whole, day2))
    assert a["trip_structure"] == b["trip_structure"] and a["trip_structure"]["trips"] == 2
    assert a["trip_structure_rel"] == b["trip_structure_rel"]


def test_the_structure_sums_are_taken_up_only_when_the_online_state_continues(capsys, trips, tmp_path):
    """Another estimator from the saved model starts the term from its prior (the sums are the saved predictor's),
    and sums that are not a count and finite sums are not taken (a hand-edited file cannot break a replay)."""
    from gbe_filters.filters.noise import trip_structure_rel2

    day1 = tmp_path / "d1.json"
    code, out, err = run(capsys, trips[0], *I3, "--save-model", day1)
    assert code == 0, err
    prior = math.sqrt(trip_structure_rel2(0, 0.0, 0.0))
    code, out, err = run(capsys, trips[1], *I3, "--model", day1, "--estimator", "none")
    assert code == 0, err
    s = json.loads(out)
    assert s["continued_model_state"] is False and s["trips"][0]["predicted_ahead_structure_rel"] == prior
    d = json.loads(day1.read_text())
    for bad in (
        {"trips": 10**400, "sum_excess": 1.0, "sum_g2": 1.0},
        {"trips": 1, "sum_excess": 1e300, "sum_g2": 1e-300},
        {"trips": True, "sum_excess": 1.0, "sum_g2": 1.0},
        {"trips": 1, "sum_excess": "nan", "sum_g2": 1.0},
        {"trips": 1, "sum_excess": 1.0, "sum_g2": -1.0},
        {"trips": 1, "sum_excess": 1.0, "sum_p2": "x"},  # a file from before the gross energy, broken
        {"trips": 1, "sum_excess": 1.0},
    ):
        d["metadata"]["predictive"]["trip_structure"] = bad
        day1.write_text(json.dumps(d))
        code, out, err = run(capsys, trips[1], *I3, "--model", day1)
        assert code == 0, err
        t = json.loads(out)["trips"][0]
        assert t["predicted_ahead_structure_rel"] == prior, bad


def test_a_model_saved_before_the_gross_energy_continues_its_structure_term(capsys, trips, tmp_path):
    """A model saved when the term scaled with the net energy carries ``sum_p2``: it is taken up as the sum of
    the trips' squared gross energies (each net at most its gross), so the next trip's term is learnt from it."""
    from gbe_filters.filters.noise import trip_structure_rel2

    day1 = tmp_path / "d1.json"
    code, out, err = run(capsys, trips[0], *I3, "--save-model", day1)
    assert code == 0, err
    d = json.loads(day1.read_text())
    sums = d["metadata"]["predictive"]["trip_structure"]
    old = {"trips": 1, "sum_excess": 4.0 * sums["sum_g2"], "sum_p2": sums["sum_g2"]}  # an s_hat of 2
    d["metadata"]["predictive"]["trip_structure"] = old
    day1.write_text(json.dumps(d))
    code, out, err = run(capsys, trips[1], *I3, "--model", day1)
    assert code == 0, err
    t = json.loads(out)["trips"][0]
    assert t["predicted_ahead_structure_rel"] ** 2 == pytest.approx(
        trip_structure_rel2(1, 4.0, 1.0), rel=1e-12
    )


def test_the_trip_ahead_noise_adds_the_innovations_correlation_within_a_trip(
    capsys, trips, tmp_path, monkeypatch
):
    """Neighbouring segments' errors correlate (a filter's innovations are white only when its model is right): the
    replay learns the lag-1..3 autocorrelation of normalised innovations within trips, reports it, and a trip
    predicted ahead adds ``2 sum_k rho_k sum_i sigma_i sigma_(i-k)`` to its segments' noise variances, rho known
    before the trip starts."""
    from gbe_filters.filters.noise import segment_correlation

    seg = tmp_path / "seg.csv"
    code, out, err = run(capsys, *trips, *I3, "--out", seg)
    assert code == 0, err
    s = json.loads(out)
    with open(seg, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["status"] in ("updated", "rejected", "buffered")]
    sums, pairs = [0.0] * 4, [0] * 4
    rho_before = []  # what each trip was predicted with: the products of the trips before it
    for name in dict.fromkeys(r["log"] for r in rows):
        rho_before.append(segment_correlation(sums, pairs))
        z = [
            (float(r["measured_j"]) - float(r["predicted_j"])) / float(r["predicted_std_j"])
            for r in rows
            if r["log"] == name
        ]
        for k in range(4):
            sums[k] += sum(a * b for a, b in zip(z[k:], z[: len(z) - k]))
            pairs[k] += max(len(z) - k, 0)
    assert s["consistency"]["innovation_autocorrelation"] == pytest.approx(
        segment_correlation(sums, pairs), rel=1e-9, abs=1e-12
    )
    assert rho_before[0] == [0.0, 0.0, 0.0] and any(r > 0 for r in rho_before[-1])
    # the same trips with the correlation at 0: the ahead variance is the segments' alone
    from gbe_filters.replay import tracker as tr

    monkeypatch.setattr(tr, "segment_correlation", lambda sums, pairs: [0.0, 0.0, 0.0])
    code, out, err = run(capsys, *trips, *I3)
    assert code == 0, err
    white = json.loads(out)["trips"]
    assert white[0]["predicted_ahead_std_j"] == s["trips"][0]["predicted_ahead_std_j"]  # nothing learnt yet
    grew = [
        a["predicted_ahead_std_j"] > b["predicted_ahead_std_j"]
        for a, b, rho in zip(s["trips"][1:], white[1:], rho_before[1:])
        if any(r > 0 for r in rho)
    ]
    assert grew and all(grew)
    # the means are the same predictions: the correlation is in the variance only
    assert [t["predicted_ahead_j"] for t in s["trips"]] == [t["predicted_ahead_j"] for t in white]


def test_the_innovations_correlation_continues_from_a_saved_model(capsys, trips, tmp_path):
    """Day by day, the saved model carries the lag products: the next day's trip gets the std one replay gives it;
    damaged products in a hand-edited file are not taken (the products start from none)."""
    whole, day1, day2 = tmp_path / "whole.json", tmp_path / "d1.json", tmp_path / "d2.json"
    code, out, err = run(capsys, trips[0], trips[1], *I3, "--save-model", whole)
    assert code == 0, err
    one = json.loads(out)
    code, out, err = run(capsys, trips[0], *I3, "--save-model", day1)
    assert code == 0, err
    code, out, err = run(capsys, trips[1], *I3, "--model", day1, "--save-model", day2)
    assert code == 0, err
    again = json.loads(out)
    assert again["trips"][0]["predicted_ahead_std_j"] == one["trips"][1]["predicted_ahead_std_j"]
    a, b = (GreyBoxModel.load(p).metadata["predictive"] for p in (whole, day2))
    assert a["segment_correlation_sums"] == b["segment_correlation_sums"]
    assert (
        a["segment_correlation"]
        == b["segment_correlation"]
        == one["consistency"]["innovation_autocorrelation"]
    )
    d = json.loads(day1.read_text())
    del d["metadata"]["predictive"]["segment_correlation_sums"]
    day1.write_text(json.dumps(d))
    code, none, err = run(capsys, trips[1], *I3, "--model", day1)  # the products start from none
    assert code == 0, err
    assert json.loads(none)["trips"][0]["predicted_ahead_std_j"] < again["trips"][0]["predicted_ahead_std_j"]
    for bad in (
        {"sums": [1.0, 0.5], "pairs": [3, 2]},
        {"sums": [-1.0, 0.5, 0.1, 0.0], "pairs": [3, 2, 1, 0]},
        {"sums": [1.0, 0.5, 0.1, 0.0], "pairs": [3, 2, True, 0]},
        {"sums": [1.0, "x", 0.1, 0.0], "pairs": [3, 2, 1, 0]},
    ):
        d["metadata"]["predictive"]["segment_correlation_sums"] = bad
        day1.write_text(json.dumps(d))
        code, out, err = run(capsys, trips[1], *I3, "--model", day1)
        assert code == 0, err
        got = json.loads(out)["consistency"]["innovation_autocorrelation"]
        assert got == json.loads(none)["consistency"]["innovation_autocorrelation"], bad


def test_the_correlation_in_a_checkpoint_is_checked():
    """A checkpoint's lag products, last innovations and the open trip's correlation terms resume as saved; damaged
    ones (NaN, a negative correlation, a std < 0, too many lags) are refused, never taken into a variance."""
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.replay.tracker import OnlineTracker

    tr = OnlineTracker(OnlineModel(GreyBoxModel.default()))
    tr.start_trip("a")
    tr.correlation = {"sums": [10.0, 4.0, 1.0, 0.0], "pairs": [10, 9, 8, 7]}
    tr.recent_z = [0.5, -1.0]
    tr.trips[-1]["ahead"].update(noise_corr=[0.4, 0.1, 0.0], noise_cov_j2=2.5e6, noise_sd_recent=[1e3, 2e3])
    state = json.loads(json.dumps(tr.state_dict()))
    back = OnlineTracker(OnlineModel(GreyBoxModel.default()))
    back.load_state_dict(state)
    assert back.correlation == tr.correlation and back.recent_z == tr.recent_z
    a = back.trips[-1]["ahead"]
    assert (
        a["noise_corr"] == [0.4, 0.1, 0.0]
        and a["noise_cov_j2"] == 2.5e6
        and a["noise_sd_recent"] == [1e3, 2e3]
    )
    old = {k: v for k, v in state.items() if k not in ("correlation", "recent_z")}  # before the correlation
    back.load_state_dict(old)
    assert back.segment_correlation() == [0.0, 0.0, 0.0] and back.recent_z == []

    def ahead(**kw):
        s = json.loads(json.dumps(state))
        s["trips"][-1]["ahead"].update(kw)
        return s

    for bad in (
        {**state, "correlation": {"sums": [float("nan"), 0.0, 0.0, 0.0], "pairs": [1, 0, 0, 0]}},
        {**state, "correlation": {"sums": [1.0, 0.0], "pairs": [1, 0]}},
        {**state, "recent_z": [float("inf")]},
        {**state, "recent_z": [0.1, 0.2, 0.3, 0.4]},
        ahead(noise_corr=[float("nan")]),
        ahead(noise_corr=[-0.5]),
        ahead(noise_sd_recent=[-1.0]),
        ahead(noise_cov_j2=-3.0),
    ):
        with pytest.raises(ValueError):
            OnlineTracker(OnlineModel(GreyBoxModel.default())).load_state_dict(bad)


def test_an_overflowing_innovation_is_left_out_of_the_correlation():
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.replay.tracker import OnlineTracker

    tr = OnlineTracker(OnlineModel(GreyBoxModel.default()))
    tr.start_trip("a")
    for z in (1.0, 0.5, 1e200, -0.5):
        tr._learn_correlation(z)
    assert tr.correlation["pairs"] == [3, 2, 1, 0] and all(np.isfinite(tr.correlation["sums"]))
    assert tr.recent_z == [1.0, 0.5, -0.5]


def test_day_by_day_on_can_logs_holds_no_signal_over_from_the_previous_log(capsys, tmp_path):
    """A CAN log's samples come from its own frames: in one replay of two logs the second log does not start
    with the first log's last temperature and HVAC values, so day by day continues exactly (issue 23)."""
    import gzip
    from pathlib import Path

    import gbe_filters.data

    sample = Path(gbe_filters.data.__file__).with_name("sample_drive.log.gz")
    lines = gzip.open(sample, "rt").read().splitlines()
    half = len(lines) // 2
    t0 = float(lines[half].split(")")[0][1:])
    later = []
    for line in lines[half:]:  # the drive's second half a day later, its slow frames (0x120, 0x130) late
        stamp, rest = line.split(")", 1)
        t = float(stamp[1:])
        if t < t0 + 20 and (" 120#" in rest or " 130#" in rest):
            continue
        later.append(f"({t + 86400:.6f}){rest}")
    day1, day2 = (
        write(tmp_path / "day1.log", "\n".join(lines[:half]) + "\n"),
        write(tmp_path / "day2.log", "\n".join(later) + "\n"),
    )

    def predicted(*argv):
        out = tmp_path / "rows.csv"
        code, _, err = run(capsys, *argv, "--profile", "gbe-sim", "--out", out, "--quiet")
        assert code == 0, err
        with open(out, newline="") as fh:
            return [
                (r["log"], r["distance_m"], r["measured_j"], r["predicted_j"]) for r in csv.DictReader(fh)
            ]

    one = predicted(day1, day2)
    first = predicted(day1, "--save-model", tmp_path / "m1.json")
    second = predicted(day2, "--model", tmp_path / "m1.json")
    assert len(second) > 5 and first + second == one  # every row, to the last digit


def test_logs_whose_clocks_start_again_are_gaps_of_no_duration(capsys, trips):
    """Each TUM log's clock starts at 0: the step back to the next log is a gap, but not a negative time."""
    code, out, err = run(capsys, *trips, *I3)
    assert code == 0, err
    gaps = json.loads(out)["time_gaps"]
    assert gaps["count"] == len(trips) - 1 and gaps["total_s"] == 0.0


def test_the_structure_term_of_a_trip_that_climbs_and_descends_is_on_its_gross_energy(capsys, tmp_path):
    """A hilly trip whose descents regenerate: its segments' ahead predictions have both signs, the trip's gross
    energy (``predicted_ahead_gross_j``) is their absolute sum, larger than the net, and the structure term's std
    is sigma_s x gross (an error shared along the trip does not cancel between a climb and a descent).  With
    ``--estimator none`` the ahead predictions are the segment CSV's own."""
    import dataclasses

    d = drive(400, dt=5.0, seed=7)  # LeafSpy rows, GPS elevation
    s = np.concatenate([[0.0], np.cumsum(0.5 * (d.speed_kmh[1:] + d.speed_kmh[:-1]) / 3.6 * np.diff(d.t))])
    hill = 1000 + 0.08 * np.minimum(s, s[-1] - s)  # up at 8 %, then down at 8 %
    log = write(tmp_path / "leaf.csv", leaf_text(dataclasses.replace(d, elevation_m=np.round(hill))))
    segs = tmp_path / "segs.csv"
    argv = ("--profile", "leafspy", "--vehicle", "leaf-2013-24", "--json", "--quiet", "--estimator", "none")
    code, out, err = run(capsys, log, *argv, "--out", segs)
    assert code == 0, err
    trip = json.loads(out)["trips"][0]
    rows = [r for r in csv.DictReader(segs.open()) if r["predicted_j"] not in ("", "nan")]
    pred = np.array([float(r["predicted_j"]) for r in rows])
    assert (pred < 0).any() and (pred > 0).any()  # climbs and regenerating descents
    assert trip["predicted_ahead_j"] == pytest.approx(pred.sum(), rel=1e-9)
    gross = trip["predicted_ahead_gross_j"]
    assert gross == pytest.approx(np.abs(pred).sum(), rel=1e-9) and gross > 1.2 * abs(
        trip["predicted_ahead_j"]
    )
    structure = trip["predicted_ahead_structure_rel"] * gross
    assert (
        trip["predicted_ahead_std_j"]
        >= structure
        > trip["predicted_ahead_structure_rel"] * abs(trip["predicted_ahead_j"])
    )


LEAF = ("--profile", "leafspy", "--vehicle", "leaf-2013-24", "--json", "--quiet")
AHEAD_KEYS = (
    "predicted_ahead_j",
    "predicted_ahead_std_j",
    "predicted_ahead_gross_j",
    "predicted_ahead_structure_rel",
)


@pytest.fixture(scope="module")
def hilly(tmp_path_factory):
    """Three LeafSpy logs that climb at 8 % and descend at 8 %: their segments' predictions have both signs."""
    import dataclasses

    d = tmp_path_factory.mktemp("hilly")
    paths = []
    for k in range(3):
        dr = drive(800, dt=5.0, seed=7 + k)
        s = np.concatenate(
            [[0.0], np.cumsum(0.5 * (dr.speed_kmh[1:] + dr.speed_kmh[:-1]) / 3.6 * np.diff(dr.t))]
        )
        hill = np.round(1000 + 0.08 * np.minimum(s, s[-1] - s))
        up = s < s[-1] / 2  # the battery pays the climb and gets 70 % of the descent back (1,600 kg)
        grade_w = 1600 * 9.81 * dr.speed_kmh / 3.6 * 0.08 * np.where(up, 1.0, -0.7)
        amps = np.round(dr.amps + grade_w / dr.volts, 3)
        paths.append(
            write(d / f"leaf{k}.csv", leaf_text(dataclasses.replace(dr, elevation_m=hill, amps=amps)))
        )
    return paths


def test_the_structure_term_is_learnt_against_the_trips_gross_energies(capsys, hilly, tmp_path):
    """On trips whose net is well below their gross, sigma_s^2 is pooled from sum max((P - M)^2 - var, 0) / sum G^2
    and each trip's std carries (sigma_s G)^2: learning or predicting on the net energy fails this."""
    from gbe_filters.filters.noise import trip_structure_rel2

    m = tmp_path / "m.json"
    code, out, err = run(capsys, *hilly, *LEAF, "--save-model", m)
    assert code == 0, err
    t = json.loads(out)["trips"]
    assert all(x["predicted_ahead_gross_j"] > 1.1 * abs(x["predicted_ahead_j"]) for x in t)

    assert all(_var_without_structure(x) > 0 for x in t)
    _assert_structure_learnt(t)
    sums = GreyBoxModel.load(m).metadata["predictive"]["trip_structure"]
    assert sums["trips"] == 3
    assert sums["sum_g2"] == pytest.approx(sum(x["predicted_ahead_gross_j"] ** 2 for x in t), rel=1e-12)
    assert GreyBoxModel.load(m).metadata["predictive"]["trip_structure_rel"] ** 2 == pytest.approx(
        trip_structure_rel2(3, sums["sum_excess"], sums["sum_g2"]), rel=1e-12
    )


def test_a_resume_mid_trip_continues_the_trips_gross_energy(capsys, hilly, tmp_path):
    """A checkpoint taken inside a hilly trip keeps its gross energy: the resumed run's trips are predicted ahead
    with the same energy, std and gross as an uninterrupted one.  A checkpoint from before the gross energy was
    kept (no ``gross_j``, ``sum_p2``) still resumes; its open trip's gross is then its |net| (unknown)."""
    from gbe_filters.replay.checkpoint import load_checkpoint, save_checkpoint

    code, out, err = run(capsys, *hilly, *LEAF)
    assert code == 0, err
    ref = [{k: x[k] for k in AHEAD_KEYS} for x in json.loads(out)["trips"]]
    ck = tmp_path / "p.ck"
    args = [*hilly, *LEAF, "--checkpoint", ck, "--checkpoint-every", "5", "--chunk-bytes", "8000"]
    code, out, err = run(capsys, *args)
    assert code == 0, err
    prev = load_checkpoint(tmp_path / "p.ck.prev")
    tr = prev["state"]["tracker"]
    open_ahead = tr["trips"][-1]["ahead"]
    assert not prev["finished"] and "regressors" in open_ahead and open_ahead["gross_j"] > 0
    save_checkpoint(ck, prev)
    code, out, err = run(capsys, *args, "--resume")
    assert code == 0, err
    assert [{k: x[k] for k in AHEAD_KEYS} for x in json.loads(out)["trips"]] == ref
    # the same checkpoint as an older version wrote it
    for x in tr["trips"]:
        x["ahead"].pop("gross_j", None)
    tr["structure"]["sum_p2"] = tr["structure"].pop("sum_g2")
    save_checkpoint(ck, prev)
    code, out, err = run(capsys, *args, "--resume")
    assert code == 0, err
    got = json.loads(out)["trips"]
    k = len(tr["trips"]) - 1  # the trip that was open
    assert got[k]["predicted_ahead_gross_j"] == pytest.approx(abs(got[k]["predicted_ahead_j"]), rel=1e-12)
    assert [x["predicted_ahead_j"] for x in got] == [
        x["predicted_ahead_j"] for x in ref
    ]  # the means are kept


def test_logs_of_the_same_name_in_other_folders_are_told_apart(capsys, trips, tmp_path):
    """Two days' TripA01.csv.gz from two folders were both "TripA01.csv.gz" in the trips, the CSV and compare:
    a name other logs share gets the folder(s) that tell it apart; a unique one stays the file name."""
    import shutil

    from gbe_filters.replay.compare_logs import compare_logs
    from gbe_filters.replay.config import ReplayConfig

    (tmp_path / "day1").mkdir()
    (tmp_path / "day2").mkdir()
    a = shutil.copy(trips[0], tmp_path / "day1" / "TripA01.csv.gz")
    b = shutil.copy(trips[1], tmp_path / "day2" / "TripA01.csv.gz")
    segs = tmp_path / "s.csv"
    code, out, err = run(capsys, a, b, trips[2], *I3, "--out", segs)
    assert code == 0, err
    names = [t["log"] for t in json.loads(out)["trips"]]
    assert names == ["day1/TripA01.csv.gz", "day2/TripA01.csv.gz", "TripA03.csv.gz"]
    assert {r["log"] for r in csv.DictReader(segs.open())} == set(names)
    from gbe_filters.drivers.can_decode import DecoderConfig

    cfg = ReplayConfig(decoder=DecoderConfig(profile="tum-i3"), vehicle="bmw-i3-60ah")
    res = compare_logs([a, b], ["none"], config=cfg, timing=False)
    assert [t["log"] for t in res.runs["none"].summary["trips"]] == names[:2]
