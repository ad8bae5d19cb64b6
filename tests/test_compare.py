"""compare_estimators and ``gbe compare`` (gbe_filters.compare, gbe_filters.replay.cmd_compare)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gbe_filters.compare import SCENARIOS, compare_estimators, make_scenario, reference_model
from gbe_filters.errors import InputError
from gbe_filters.filters.online import OnlineModel
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.replay.cli import main


@pytest.fixture(scope="module")
def model():
    return reference_model()


def test_fig6_learns_the_1pct_deviation_within_20_segments(model):
    res = compare_estimators(("rls", "kf", "kf-rw", "paper"), "fig6", model=model, seed=0)
    assert res.n_segments == 20
    assert res.frozen_errors[-1] == pytest.approx(1 - 1 / 1.01)
    for name, run in res.runs.items():
        assert run.final_rel_error <= 0.0025, name
        assert run.errors[0] == pytest.approx(res.frozen_errors[0])
    assert res.runs["rls"].errors.tolist() == pytest.approx(res.runs["kf"].errors.tolist(), rel=1e-9)


def test_ageing_small_tracks_the_ramp(model):
    res = compare_estimators(("rls", "kf", "kf-rw"), "ageing", model=model, n_segments=3000, n_eval=10)
    frozen = res.frozen_errors[-1]
    assert frozen > 0.05  # +10% rolling resistance is ~6% energy on the grid
    for run in res.runs.values():
        assert run.final_rel_error < 0.8 * frozen
    assert res.runs["rls"].final_rel_error == pytest.approx(res.runs["kf"].final_rel_error, rel=1e-6)
    assert res.lag_segments("rls") > 0


def test_mass_step_is_learnt_after_the_step(model):
    res = compare_estimators(("rls", "kf-rw"), "mass-step", model=model, n_segments=4000, n_eval=8)
    k = res.eval_at
    run = res.runs["rls"]
    assert np.all(run.errors[k < 1000] < 0.01)  # before the step (at segment 1000) nothing to learn
    assert run.final_rel_error < 0.8 * res.frozen_errors[-1]


def test_hvac_drift_is_followed(model):
    res = compare_estimators(("rls", "kf-rw"), "hvac-drift", model=model, n_segments=3000, n_eval=6)
    for run in res.runs.values():
        assert run.final_rel_error < res.frozen_errors[-1]


def test_result_table_dict_and_plot(model, tmp_path):
    res = compare_estimators(("rls", "kf-rw"), "fig6", model=model, n_segments=10)
    text = res.table()
    assert "rls" in text and "kf-rw" in text and "fig6" in text
    d = json.loads(json.dumps(res.to_dict()))
    for name in ("rls", "kf-rw"):
        m = d["estimators"][name]
        assert {"final_rel_error", "segments_to_1pct", "update_us"} <= set(m)
        assert m["update_us"] > 0 and len(m["curve"]["mean_rel_error"]) == 11
    png = res.plot(tmp_path / "cmp.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_scenarios_are_reproducible_and_seeded(model):
    a = make_scenario("hvac-drift", model, n_segments=50, seed=3)
    b = make_scenario("hvac-drift", model, n_segments=50, seed=3)
    c = make_scenario("hvac-drift", model, n_segments=50, seed=4)
    assert np.array_equal(a.energy, b.energy) and not np.array_equal(a.energy, c.energy)
    assert np.array_equal(a.grid[0], c.grid[0])  # fixed test grid
    assert make_scenario("fig6", model, noise=0.0).energy == pytest.approx(
        1.01 * model.energy(*make_scenario("fig6", model, noise=0.0).env)
    )
    assert set(SCENARIOS) == {"fig6", "ageing", "mass-step", "hvac-drift"}


def test_custom_estimators_and_errors(model):
    res = compare_estimators({"slow": OnlineModel(model, forgetting=1.0), "fast": "rls"}, "fig6", model=model)
    assert list(res.runs) == ["slow", "fast"]
    with pytest.raises(InputError):
        compare_estimators(("nope",), "fig6", model=model)
    with pytest.raises(InputError):
        compare_estimators(("rls",), "nope", model=model)
    with pytest.raises(InputError):
        compare_estimators(("rls",), "fig6", model=model, n_segments=0)


def test_cli_compare_json(capsys, tmp_path):
    rc = main(
        [
            "compare",
            "--scenario",
            "fig6",
            "--estimators",
            "rls,kf",
            "--json",
            "--plot",
            str(tmp_path / "p.png"),
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["estimators"]) == {"rls", "kf"}
    for m in out["estimators"].values():
        assert m["final_rel_error"] <= 0.0025 and m["segments_to_1pct"] == 0 and m["update_us"] > 0
    assert (tmp_path / "p.png").exists()


def test_cli_compare_text_and_errors(capsys):
    assert main(["compare", "--segments", "5", "--estimators", "kf-rw", "--saturation", "off"]) == 0
    assert "kf-rw" in capsys.readouterr().out
    for argv in (
        ["compare", "--segments", "0"],
        ["compare", "--estimators", "rls,ekf"],
        ["compare", "--noise", "-1"],
    ):
        try:
            code = main(argv)
        except SystemExit as exc:  # refused by the argument type (replay/argtypes.py)
            code = exc.code
        assert code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error" in err
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--scenario", "nope"])
    assert exc.value.code == 2


def test_the_objects_compared_are_left_as_they_were_and_a_call_repeats(model):
    """An OnlineModel or an estimator given to compare_estimators runs as a copy: the caller's keeps its
    coefficients, and the same call gives the same comparison (before, the second run started where the first
    ended)."""
    from gbe_filters.filters.rls import RLS

    om = OnlineModel(model, estimator="rls")
    est = RLS.from_model(model)
    th_om, th_est = om.theta().copy(), est.theta.copy()
    runs = [compare_estimators({"a": om, "b": est}, "ageing", model=model, n_segments=200) for _ in range(2)]
    np.testing.assert_array_equal(om.theta(), th_om)
    np.testing.assert_array_equal(est.theta, th_est)
    for name in ("a", "b"):
        assert runs[0].runs[name].final_rel_error == runs[1].runs[name].final_rel_error
        assert runs[0].runs[name].final_rel_error < runs[0].frozen_errors[-1]  # it did learn, on its copy


@pytest.mark.parametrize("bad", [0, -3, 2.5, "10", True, float("nan")])
def test_counts_that_are_not_whole_numbers_of_at_least_one_are_refused(model, bad):
    for kw in ("n_eval", "n_segments"):
        with pytest.raises(InputError, match=kw):
            compare_estimators(["rls"], "ageing", model=model, **{kw: bad})


def test_one_kind_name_is_one_estimator_not_its_letters(model):
    res = compare_estimators("rls", "fig6", model=model)
    assert list(res.runs) == ["rls"]


def test_the_table_has_one_column_per_figure(model):
    """A scenario whose target is 1 % (ageing) showed "to 1%" twice; fig6's 0.25 % keeps its own column."""
    ageing = compare_estimators(["rls"], "ageing", model=model, n_segments=50).table().splitlines()
    head = next(line for line in ageing if line.startswith("estimator"))
    assert head.count("to 1") == 1 and "to 1.000%" not in head
    fig6 = compare_estimators(["rls"], "fig6", model=model).table().splitlines()
    assert "to 0.250%" in next(line for line in fig6 if line.startswith("estimator"))


def test_an_object_that_cannot_be_copied_runs_as_itself_with_a_warning(model):
    """A plug-in holding a lock (or an open bus) cannot be deep-copied: it is compared as itself, and the
    warning says that it will have learnt (it was a bare TypeError from copy)."""
    import threading

    from gbe_filters.filters.rls import RLS

    class Locked(RLS):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            self.lock = threading.Lock()

    est = Locked.from_model(model)
    with pytest.warns(UserWarning, match="cannot copy Locked.*will have learnt"):
        res = compare_estimators({"locked": est}, "fig6", model=model)
    assert res.runs["locked"].final_rel_error < res.frozen_errors[-1]


def test_table_columns_stay_aligned_with_a_long_label():
    # a label longer than 10 characters ("rls λ=0.999") pushed its row's columns one place right
    model = GreyBoxModel.default()
    labels = {"imm": "imm", "rls λ=0.999": OnlineModel(model, estimator="rls", forgetting=0.999)}
    lines = compare_estimators(labels, "fig6", model=model, n_segments=3, seed=0).table().splitlines()
    head = next(i for i, s in enumerate(lines) if s.startswith("estimator"))
    ends = {line.index("%") + 1 for line in lines[head + 1 : head + 3]}  # where the final error ends
    assert ends == {lines[head].index("final err") + len("final err")}
