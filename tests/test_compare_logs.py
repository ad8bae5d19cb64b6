"""Estimator comparisons on logs (issue 27): ``gbe compare --logs`` and ``compare_estimators(logs=...)``.

Every estimator sees the same segments, and its figures are those of its own ``gbe replay`` -- checked
here on synthetic TUM i3 logs (the shared real drives: ``benchmarks/bench_compare_logs.py``).
"""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest
from cli_run import gbe
from csv_fixtures import I3_SUMMER, I3_WITH_HEATER, drive, i3_bytes, write
from test_plugin_estimator import factory as textbook_factory

from gbe_filters.compare import compare_estimators
from gbe_filters.drivers.can_decode import DecoderConfig
from gbe_filters.errors import InputError
from gbe_filters.filters import registry
from gbe_filters.replay.compare_logs import METRICS, LogComparison, compare_logs
from gbe_filters.replay.config import ReplayConfig

I3 = ("--profile", "tum-i3", "--vehicle", "bmw-i3-60ah")
FIVE = ("imm", "rls", "kf", "kf-rw", "none")
CONFIG = ReplayConfig(decoder=DecoderConfig(profile="tum-i3"), vehicle="bmw-i3-60ah")


@pytest.fixture(scope="module")
def trips(tmp_path_factory):
    d = tmp_path_factory.mktemp("i3")
    return [
        write(d / f"TripB0{k + 1}.csv.gz", i3_bytes(drive(6000, dt=0.1, seed=60 + k), cols), gz=True)
        for k, cols in enumerate((I3_SUMMER, I3_WITH_HEATER, I3_SUMMER, I3_WITH_HEATER))
    ]


@pytest.fixture(scope="module")
def five(trips) -> LogComparison:
    return compare_logs(trips, FIVE, config=CONFIG, workers=1)


run = gbe


def _figures(summary: dict) -> dict:
    """Everything the comparison reports of one run (trip-ahead, segment, consistency, updates), flat."""
    ta, c = summary["trip_ahead"], summary["consistency"]
    out = {
        "wape": summary["wape"],
        "segments": summary["segments_with_prediction"],
        "updated": summary["segments_updated"],
        "rejected": summary["segments_rejected_by"]["estimator_rejected"],
        "coverage": c["coverage_90"],
        "nis": c["nis_mean"],
        **{f"ta_{k}": v for k, v in ta.items()},
    }
    for i, t in enumerate(summary["trips"]):
        for k in ("measured_j", "predicted_j", "predicted_ahead_j", "predicted_ahead_std_j"):
            out[f"trip{i}_{k}"] = t[k]
    return out


def test_each_estimator_has_the_figures_of_its_own_gbe_replay(capsys, trips, five):
    assert list(five.runs) == list(FIVE)
    for name in FIVE:
        code, out, err = run(capsys, "replay", *trips, *I3, "--estimator", name, "--json", "--quiet")
        assert code == 0, err
        alone, together = _figures(json.loads(out)), _figures(five.runs[name].summary)
        assert alone.keys() == together.keys()
        for k, v in alone.items():
            assert (
                (together[k] is None) if v is None else together[k] == pytest.approx(v, rel=1e-12, abs=1e-12)
            ), (
                name,
                k,
            )
    m = five.runs["imm"].metrics()
    assert set(m) == set(METRICS) and m["segments"] > 20 and m["trips_1kwh"] >= 1
    assert m["updates_accepted"] > 0 and five.runs["none"].metrics()["updates_accepted"] == 0
    assert all(r.update_us is not None and r.update_us > 0 for r in five.runs.values())


def test_processes_give_what_one_process_gives(trips, five):
    par = compare_logs(trips, FIVE, config=CONFIG, workers=2, timing=False)
    assert par.workers == 2
    for name in FIVE:
        a, b = _figures(five.runs[name].summary), _figures(par.runs[name].summary)
        assert a == b, name  # bit-identical
        assert five.runs[name].corrections == par.runs[name].corrections


def test_coinciding_estimators_are_named_and_drawn_apart(five, tmp_path):
    """rls and kf are the same filter (the paper's eq 16 and its Kalman form): said, and both visible."""
    assert five.runs["kf"].same_as == "rls" and five.runs["rls"].same_as is None
    assert five.runs["imm"].same_as is None and five.runs["none"].same_as is None
    assert "kf (= rls)" in five.table()
    fig = five.figure()
    ax1, ax2, ax3 = fig.axes
    labels = [t.get_text() for t in ax1.get_legend().get_texts()]
    assert "rls = kf" in labels and "kf (= rls)" in labels
    for ax in (ax1, ax2, ax3):
        assert "(" in ax.get_xlabel() or "trip" in ax.get_xlabel()
        assert "(%)" in ax.get_ylabel() or "(kWh)" in ax.get_ylabel()
    # the twins' lines are offset along the trip axis, so the one drawn last does not hide the other
    xs = {ln.get_label(): ln.get_xdata() for ln in ax2.get_lines()}
    assert not np.allclose(xs["rls = kf"], xs["kf (= rls)"])
    corr = five.runs["imm"].corrections
    assert len(corr) == 4 and corr[0] == {"50_kmh": 0.0, "90_kmh": 0.0}  # before the first trip: the prior
    assert all(c == {"50_kmh": 0.0, "90_kmh": 0.0} for c in five.runs["none"].corrections)
    png = five.plot(tmp_path / "cmp.png")
    assert png.stat().st_size > 10_000


def test_cli_table_json_csv_and_plot(capsys, trips, tmp_path):
    c, png = tmp_path / "t.csv", tmp_path / "t.png"
    argv = ("compare", "--logs", *trips, *I3, "--estimators", "imm,rls,kf", "--workers", "1")
    code, out, err = run(capsys, *argv, "--csv", c, "--plot", png)
    assert code == 0, err
    assert out.splitlines()[1].split()[:3] == ["estimator", "seg", "WAPE"] and "kf (= rls)" in out
    rows = list(csv.DictReader(io.StringIO(c.read_text())))
    assert [r["estimator"] for r in rows] == ["imm", "rls", "kf"] and rows[2]["same_as"] == "rls"
    assert png.stat().st_size > 10_000
    code, out, err = run(capsys, *argv, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["metrics"] == list(METRICS) and list(d["estimators"]) == ["imm", "rls", "kf"]
    for r in rows:  # the CSV's numbers are the JSON's
        e = d["estimators"][r["estimator"]]
        for k in ("segment_wape", "trip_ahead_error", "trip_ahead_bias", "segment_coverage_90"):
            assert math.isclose(float(r[k]), e[k], rel_tol=1e-15)


@pytest.mark.parametrize(
    "extra, words",
    [
        (("--logs", "X", "--estimators", "rls"), "--profile auto"),
        (("--logs", "X", "--profile", "tum-i3", "--segments", "5"), "--segments"),
        (("--logs", "X", "--profile", "tum-i3", "--estimators", "rls,paper"), "paper"),
        (("--logs", "X", "--profile", "tum-i3", "--estimators", "rls,rls"), "twice"),
        (("--logs", "X", "--profile", "tum-i3", "--estimators", "rls", "--link-groups", "base"), "imm"),
        (("--vehicle", "bmw-i3-60ah"), "--logs"),
        (("--logs", "/nonexistent/log.csv", "--profile", "tum-i3", "--estimators", "none"), "nonexistent"),
    ],
)
def test_cli_errors_are_one_line(capsys, extra, words):
    code, out, err = run(capsys, "compare", *extra)
    assert code == 2 and words in err and len(err.strip().splitlines()) == 1, err


def test_a_log_with_nothing_usable_is_an_error_not_an_empty_table(capsys, trips, tmp_path):
    """The issue-24 rule for comparisons too: a wrong profile gives no silent table of dashes."""
    code, out, err = run(
        capsys, "compare", "--logs", *trips, "--profile", "leafspy", "--estimators", "rls,none"
    )
    assert code == 2 and out == "" and "nothing usable read with profile leafspy (4 of 4 logs)" in err
    assert len(err.strip().splitlines()) == 1


def test_an_output_on_an_input_is_refused(capsys, trips, tmp_path):
    before = trips[0].read_bytes()
    code, _, err = run(capsys, "compare", "--logs", *trips, *I3, "--estimators", "none", "--csv", trips[0])
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert trips[0].read_bytes() == before


@pytest.fixture
def own_registry(monkeypatch):
    registry._load_builtin()
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))


def test_the_python_api_and_a_third_party_estimator_by_name(trips, five, own_registry):
    registry.register_estimator("textbook-kf", textbook_factory, "a third party's Kalman filter")
    res = compare_estimators(
        ["rls", "textbook-kf"], logs=trips, profile="tum-i3", vehicle="bmw-i3-60ah", workers=2, timing=False
    )
    assert isinstance(res, LogComparison) and list(res.runs) == ["rls", "textbook-kf"]
    assert _figures(res.runs["rls"].summary) == _figures(five.runs["rls"].summary)
    tk = res.runs["textbook-kf"].metrics()
    assert tk["updates_accepted"] > 0 and tk["trip_ahead_error"] is not None
    # an estimator object's factory through a mapping, in this process
    mine = compare_logs(trips, {"mine": textbook_factory, "same": "textbook-kf"}, config=CONFIG, timing=False)
    assert _figures(mine.runs["mine"].summary) == _figures(res.runs["textbook-kf"].summary)
    assert mine.runs["same"].same_as == "mine"
    with pytest.raises(InputError, match="for scenarios"):
        compare_estimators(["rls"], logs=trips, profile="tum-i3", n_segments=5)
    with pytest.raises(InputError, match="profile"):
        compare_estimators(["rls"], logs=trips)
    with pytest.raises(InputError, match="unknown estimator"):
        compare_logs(trips, ["nope"], config=CONFIG)
    with pytest.raises(InputError, match="no logs"):
        compare_logs([], ["rls"], config=CONFIG)
    with pytest.raises(InputError, match="workers"):
        compare_logs(trips, ["rls"], config=CONFIG, workers=0)


def test_one_log_and_one_kind_as_plain_strings_and_a_misspelt_setting(trips):
    """``logs="trip.csv"`` is one log and ``"rls"`` one estimator, not their characters; a misspelt online setting
    is one InputError naming it (it was a bare TypeError from OnlineConfig)."""
    one = compare_estimators("rls", logs=str(trips[0]), profile="tum-i3", vehicle="bmw-i3-60ah", timing=False)
    assert list(one.runs) == ["rls"] and one.logs == [str(trips[0])]
    with pytest.raises(InputError, match="forgeting"):
        compare_estimators(["rls"], logs=trips[:1], profile="tum-i3", vehicle="bmw-i3-60ah", forgeting=0.9)


def test_an_estimator_object_compared_on_logs_is_left_as_it_was(trips):
    """An estimator object runs as a copy: the caller's keeps its coefficients."""
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.replay.config import fitted_vehicle_model

    est = textbook_factory(fitted_vehicle_model("bmw-i3-60ah"), "main", None)
    before = json.dumps(OnlineModel(fitted_vehicle_model("bmw-i3-60ah"), estimator=est).theta().tolist())
    res = compare_logs(trips[:2], {"mine": est}, config=CONFIG, timing=False)
    assert res.runs["mine"].metrics()["updates_accepted"] > 0
    assert (
        json.dumps(OnlineModel(fitted_vehicle_model("bmw-i3-60ah"), estimator=est).theta().tolist()) == before
    )


def test_a_mapping_of_estimators_on_logs_is_copied_and_a_bad_speed_range_is_one_error(trips):
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.replay.config import fitted_vehicle_model

    m = fitted_vehicle_model("bmw-i3-60ah")
    ests = {r: textbook_factory(m, r, None) for r in ("main", "tail")}
    before = OnlineModel(m, estimator=ests).theta().tolist()
    res = compare_logs(trips[:2], {"mine": ests}, config=CONFIG, timing=False)
    assert res.runs["mine"].metrics()["updates_accepted"] > 0
    assert OnlineModel(m, estimator=ests).theta().tolist() == before
    for bad in (5, "auto"):
        with pytest.raises(InputError, match="speed_range"):
            compare_estimators(
                ["rls"], logs=trips[:1], profile="tum-i3", vehicle="bmw-i3-60ah", speed_range=bad
            )
