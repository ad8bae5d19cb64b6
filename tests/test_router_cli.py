"""``gbe route`` on the bundled network: JSON output, plot, closed loop, one-line errors."""

from __future__ import annotations

import json

import pytest

from gbe_filters.replay.cli import main

KEYS = {"edges", "speeds_ms", "energy_j", "energy_std_j", "time_s", "distance_m"}


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(["route", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_route_json_table8_conditions_on_bundled_net(capsys):
    rc, out, _ = _run(capsys, "--temp", "-5", "--mass", "1000", "--wind", "10", "--wind-from", "N", "--json")
    assert rc == 0
    d = json.loads(out)
    assert KEYS <= set(d) and KEYS | {"improvement_pct"} <= set(d["simple_route"])
    assert len(d["speeds_ms"]) == len(d["edges"])
    assert d["energy_std_j"] > 0
    # both scored by the grey-box model; the grey-box route is optimal for it, so it cannot lose
    assert d["energy_j"] <= d["simple_route"]["energy_j"]
    # on this flat-ish net the non-gravity energy of the simple route is close to its energy
    sr = d["simple_route"]
    assert sr["saving_kj"] == pytest.approx((sr["energy_j"] - d["energy_j"]) / 1e3)
    assert 0 < sr["improvement_pct"] == pytest.approx(100 * sr["saving_kj"] * 1e3 / sr["energy_j"], rel=0.05)
    assert "gravity" in sr["saving_basis"]


def test_route_with_budget_pareto_and_plot(capsys, tmp_path):
    png = tmp_path / "routes.png"
    rc, out, _ = _run(
        capsys,
        "--wind",
        "8",
        "--wind-from",
        "NE",
        "--time-budget",
        "280",
        "--pareto",
        "6",
        "--plot",
        str(png),
        "--json",
    )
    assert rc == 0
    d = json.loads(out)
    assert d["time_s"] <= 280 * (1 + 1e-9)
    assert d["budget"]["gap_upper_bound_j"] >= 0 and "upper bound" in d["budget"]["gap_meaning"]
    # binding exactly when the route uses the whole budget
    assert d["budget"]["budget_binding"] == (d["time_s"] >= 280 * (1 - 1e-6))
    assert d["energy_j"] >= d["unconstrained_energy_j"]
    assert len(d["pareto_front"]) >= 2
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_closed_loop_drives_both_routes_in_sumo(capsys):
    rc, out, _ = _run(capsys, "--from", "f0f1", "--to", "f3f4", "--temp", "0", "--closed-loop", "--json")
    assert rc == 0
    d = json.loads(out)
    for name in ("greybox", "simple"):
        r = d["closed_loop"][name]
        assert r["arrived"]
        assert r["measured_energy_j"] > 0
        # SUMO brakes at junctions and lights: never faster than planned at v*
        assert r["measured_time_s"] >= 0.95 * r["planned_time_s"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("--from", "nope", "--to", "f5e5"), "unknown edge 'nope'"),
        (("--time-budget", "5"), "below the fastest possible time"),
        (("--wind-from", "sideways", "--wind", "3"), "wind direction"),
        (("--temp", "70"), "Table IV"),
        (("--temp", "70"), "pass --allow-extrapolation to evaluate anyway"),  # the option, not the keyword
        (("--speed-range", "1", "0.5"), "--speed-range LO HI: LO must not exceed HI"),
        (("--net", "missing.net.xml", "--from", "a", "--to", "b"), "no such network file"),
        (("--model", "missing.json"), "cannot read model file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, argv, message):
    rc, out, err = _run(capsys, *argv)
    assert rc == 2
    assert out == ""
    assert message in err and err.count("\n") == 1


def test_a_budget_with_a_departure_says_its_bound_is_the_expected_wait_plans(capsys):
    rc, out, _ = _run(capsys, "--from", "f0f1", "--to", "f3f4", "--json")
    free = json.loads(out)
    rc, out, _ = _run(capsys, "--from", "f0f1", "--to", "f3f4", "--time-budget", str(0.9 * free["time_s"]),
                      "--depart", "0", "--json")  # fmt: skip
    assert rc == 0
    d = json.loads(out)
    b = d["budget"]
    assert b["planned_time_s"] <= 0.9 * free["time_s"] * (1 + 1e-9) and "expected waits" in b["bound_of"]
    assert b["lower_bound_j"] <= b["planned_energy_j"] * (1 + 1e-9)  # a bound on the plan it was made for
    assert b["meets_budget_at_departure"] == (d["time_s"] <= 0.9 * free["time_s"])
    rc, out, _ = _run(capsys, "--from", "f0f1", "--to", "f3f4", "--time-budget", str(0.9 * free["time_s"]),
                      "--depart", "0")  # fmt: skip
    assert rc == 0 and "planned with the lights' expected waits" in out


def test_a_local_radius_of_nothing_is_refused_as_an_option(capsys):
    with pytest.raises(SystemExit) as exc:
        _run(capsys, "--local-radius", "0")
    assert exc.value.code == 2 and "argument --local-radius: must be in" in capsys.readouterr().err
