"""Fleet: posterior fusion (hand-computed cases), outliers, grouping, Dask replay == sequential replay,
``gbe fleet`` end to end, a worker killed mid-run, bad input.

Logs are tiny synthetic fleets (:mod:`gbe_filters.drivers.fleet_synth`: the bundled sample's speed profile
when installed, vehicles of different masses and ageing, one with a dragging brake).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import threading
import time

import numpy as np
import pytest

from gbe_filters.drivers.fleet_synth import SynthVehicle, base_profile, write_fleet_logs
from gbe_filters.errors import FleetError
from gbe_filters.filters.fleet import (
    VehiclePosterior,
    fleet_prior,
    fuse_posteriors,
    leave_one_out_fusions,
    mahalanobis2,
    outlier_report,
)
from gbe_filters.filters.rls import RLS
from gbe_filters.model.greybox import PARAM_NAMES, REGIMES, GreyBoxModel, regressor
from gbe_filters.replay.cli import main
from gbe_filters.replay.config import ReplayConfig
from gbe_filters.replay.fleet import dask_client, fleet_config, group_logs, run_dask, run_sequential

KEY = r"^(veh\d+)_"
CONFIG = fleet_config(ReplayConfig())  # the bundled gbe-sim profile and model


# -- fusion on hand-computed cases --------------------------------------------------------
def test_dersimonian_laird_scalar_hand_computed():
    # theta = 1, 2, 4 with variances 1, 1, 2:  w = 1, 1, 0.5, S = 2.5, fixed-effect mean = 5 / 2.5 = 2,
    # Q = 1 * 1 + 1 * 0 + 0.5 * 4 = 3, tau^2 = (Q - 2) / (S - sum w^2 / S) = 1 / (2.5 - 2.25 / 2.5) = 0.625
    f = fuse_posteriors([[1.0], [2.0], [4.0]], [[[1.0]], [[1.0]], [[2.0]]], spread="dl")
    assert f.between[0, 0] == pytest.approx(0.625, rel=1e-12)
    # random-effects weights 1 / (v + tau^2) = 1/1.625, 1/1.625, 1/2.625
    w = np.array([1 / 1.625, 1 / 1.625, 1 / 2.625])
    assert f.mean[0] == pytest.approx((w @ [1.0, 2.0, 4.0]) / w.sum(), rel=1e-12)  # 2.0909...
    assert f.mean[0] == pytest.approx(23 / 11, rel=1e-12)
    assert f.cov_mean[0, 0] == pytest.approx(1 / w.sum(), rel=1e-12)
    assert f.cov[0, 0] == pytest.approx(1 / w.sum() + 0.625, rel=1e-12)  # prior for a new vehicle
    # no spread: plain information weighting, mean 2, variance 1 / 2.5
    f0 = fuse_posteriors([[1.0], [2.0], [4.0]], [[[1.0]], [[1.0]], [[2.0]]], spread="none")
    assert f0.mean[0] == pytest.approx(2.0, rel=1e-12) and f0.cov[0, 0] == pytest.approx(0.4, rel=1e-12)
    # homogeneous data (Q < n - 1): tau^2 truncated at 0
    f1 = fuse_posteriors([[1.0], [1.1], [0.9]], [[[1.0]], [[1.0]], [[1.0]]], spread="dl")
    assert f1.between[0, 0] == 0.0 and f1.cov[0, 0] == pytest.approx(1 / 3, rel=1e-12)


def test_multivariate_spread_hand_computed():
    # four vehicles at the corners of a square, unit covariances: W_i = I, B = S - sum W S^-1 W = 3 I,
    # m = (1, 1), Q = sum d d^T = 4 I, so T_dl = (4 I - 3 I) / 3 = I / 3 and T_emp = Q / 3 = 4 I / 3.
    th = [[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [2.0, 2.0]]
    cv = [np.eye(2)] * 4
    f = fuse_posteriors(th, cv, spread="dl")
    np.testing.assert_allclose(f.between, np.eye(2) / 3, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(f.mean, [1.0, 1.0], rtol=1e-12)
    # W* = (I + I/3)^-1 = 0.75 I, cov of the mean = I / (4 * 0.75) = I / 3, predictive = 2/3 I
    np.testing.assert_allclose(f.cov_mean, np.eye(2) / 3, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(f.cov, 2 * np.eye(2) / 3, rtol=1e-12, atol=1e-15)
    fe = fuse_posteriors(th, cv, spread="empirical")
    np.testing.assert_allclose(fe.between, 4 * np.eye(2) / 3, rtol=1e-12, atol=1e-15)


def test_common_prior_is_counted_once():
    # prior N(0, 4); three vehicles each saw data of information 1 around 1: posterior info 1.25,
    # mean 1 / 1.25 = 0.8.  Pooled: info 0.25 + 3 = 3.25, mean 3 / 3.25.
    post_var, post_mean = 1 / 1.25, 0.8
    th, cv = [[post_mean]] * 3, [[[post_var]]] * 3
    f = fuse_posteriors(th, cv, prior_theta=[0.0], prior_cov=[[4.0]], spread="none")
    assert f.mean[0] == pytest.approx(3 / 3.25, rel=1e-12)
    assert f.cov[0, 0] == pytest.approx(1 / 3.25, rel=1e-12)
    # a vehicle that learnt nothing (posterior = prior) adds nothing
    g = fuse_posteriors([[post_mean], [0.0]], [[[post_var]], [[4.0]]], [0.0], [[4.0]], spread="none")
    assert g.mean[0] == pytest.approx(post_mean, rel=1e-12) and g.cov[0, 0] == pytest.approx(
        post_var, rel=1e-12
    )
    # counted n times instead (no common prior) it would be 3x over-confident about the prior
    h = fuse_posteriors([[0.0]] * 3, [[[4.0]]] * 3, [0.0], [[4.0]], spread="none")
    assert h.cov[0, 0] == pytest.approx(4.0, rel=1e-12)


def _rls(model):
    return RLS.from_model(model, "main", forgetting=1.0, saturation=None, var_bound=None)


def test_common_prior_fusion_equals_one_rls_over_all_segments():
    model = GreyBoxModel.default()
    rng = np.random.default_rng(4)
    pooled, vehicles = _rls(model), []
    for scale in (1.0, 1.02, 0.99):
        est = _rls(model)
        k = 60
        phi = regressor(
            rng.uniform(5, 40, k),
            rng.uniform(-10, 35, k),
            rng.uniform(1000, 1200, k),
            rng.uniform(-3, 3, k),
            rng.uniform(-5, 5, k),
        )
        y = phi @ (model.theta["main"] * scale) * (1 + 0.01 * rng.standard_normal(k))
        for p, yy in zip(phi, y):
            r = (0.01 * yy) ** 2
            est.update(p, yy, r)
            pooled.update(p, yy, r)
        vehicles.append(est)
    prior = _rls(model)
    f = fuse_posteriors(
        np.stack([e.theta for e in vehicles]),
        np.stack([e.P for e in vehicles]),
        prior.theta,
        prior.P,
        spread="none",
    )
    std = np.sqrt(np.diag(pooled.P))
    a = std > 0
    assert np.max(np.abs(f.mean - pooled.theta)[a] / std[a]) < 1e-6
    np.testing.assert_allclose(f.cov, pooled.P, rtol=1e-5, atol=1e-9 * np.abs(pooled.P).max())
    assert (
        f.mean[PARAM_NAMES.index("b3_1")] == pooled.theta[PARAM_NAMES.index("b3_1")]
    )  # fixed: passed through


# -- outliers ---------------------------------------------------------------------------------
def _posterior(key, theta, cov, n=50):
    return VehiclePosterior(
        key, {r: theta.copy() for r in REGIMES}, {r: cov.copy() for r in REGIMES}, {"main": n, "tail": 0}
    )


def test_outlier_flagged_on_a_constructed_fleet():
    model = GreyBoxModel.default()
    th0 = model.theta["main"]
    sd = 0.002 * np.abs(th0) + 1e-9
    sd[PARAM_NAMES.index("b3_1")] = 0.0
    cov = np.diag(sd**2)
    rng = np.random.default_rng(1)
    fleet = [_posterior(f"v{i}", th0 + sd * rng.standard_normal(len(th0)), cov) for i in range(7)]
    bad = th0 + sd * rng.standard_normal(len(th0))
    j = PARAM_NAMES.index("b0_1")  # rolling resistance per kg: a heavier body than the mass signal says
    bad[j] += 8 * sd[j]
    fleet.append(_posterior("heavy", bad, cov))
    rows = outlier_report(fleet, alpha=0.01)
    by = {r.vehicle: r for r in rows}
    assert set(by) == {f"v{i}" for i in range(7)} | {"heavy"}  # tail: nobody updated it, no rows
    assert by["heavy"].flagged and by["heavy"].top[0][0] == "b0_1"
    assert not any(by[f"v{i}"].flagged for i in range(7))
    assert all(r.df == 20 and r.leave_one_out for r in rows)
    prior = fleet_prior(fleet, model)
    assert prior.fusions["tail"] is None and prior.vehicles_used["main"] == [p.vehicle for p in fleet]
    np.testing.assert_array_equal(prior.model.theta["tail"], model.theta["tail"])  # kept from the base model
    # the prior describes the base model's car: a preset's drivetrain, ranges and air density law come along
    from gbe_filters.model.vehicle_file import load_preset

    i3 = load_preset("bmw-i3-60ah")
    car = GreyBoxModel(model.theta, model.cov, vehicle=i3, ranges=i3.ranges, plant="physics")
    got = fleet_prior(fleet, car).model
    assert got.vehicle == i3 and got.ranges == car.ranges and got.vehicle.air_density_law == "ideal-gas"
    env = (15.0, -10.0, 1400.0, 0.0, 0.0)  # speed, temperature, mass, grade, wind
    with_main = car.with_parameters(got.theta, got.cov, got.metadata)  # the same theta in the base car
    assert float(got.energy(*env, allow_extrapolation=True)) == float(
        with_main.energy(*env, allow_extrapolation=True)
    )


def test_fleet_errors():
    with pytest.raises(FleetError):
        fleet_prior([])
    th = GreyBoxModel.default().theta["main"]
    p = _posterior("a", th, np.eye(len(th)))
    with pytest.raises(FleetError):
        fleet_prior([p, p])  # duplicate keys
    with pytest.raises(FleetError):
        fuse_posteriors([[np.nan]], [[[1.0]]])


# -- the synthetic fleet --------------------------------------------------------------------------
VEHICLES = [SynthVehicle(f"veh{i}", 1000.0 + 50.0 * i, 1.0 + 0.01 * i, seed=i) for i in range(5)] + [
    SynthVehicle("veh9", 1100.0, 1.0, brake_drag_n=60.0, seed=9)  # a dragging brake
]


@pytest.fixture(scope="module")
def fleet_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("fleet")
    write_fleet_logs(d, VEHICLES, trips=2, trip_s=600.0, profile=base_profile())
    return d


@pytest.fixture(scope="module")
def sequential(fleet_dir):
    groups = group_logs([fleet_dir], KEY)
    return groups, run_sequential(groups, CONFIG)


def _theta_cov(rec):
    post = VehiclePosterior.from_dict(rec["posterior"])
    return post.theta, post.cov


def test_grouping_by_key_and_time_order(fleet_dir, tmp_path):
    groups = group_logs([fleet_dir], KEY)
    assert list(groups) == [v.key for v in VEHICLES]
    assert all(
        [os.path.basename(p) for p in g] == [f"{k}_trip00.log", f"{k}_trip01.log"] for k, g in groups.items()
    )
    # names in the opposite order of time: the first timestamp decides
    shutil.copy(fleet_dir / "veh0_trip01.log", tmp_path / "veh0_a.log")
    shutil.copy(fleet_dir / "veh0_trip00.log", tmp_path / "veh0_b.log")
    g = group_logs([tmp_path], r"^(?P<vehicle>veh\d+)_")
    assert [os.path.basename(p) for p in g["veh0"]] == ["veh0_b.log", "veh0_a.log"]
    assert list(group_logs([tmp_path / "veh0_a.log", tmp_path])) == [
        "veh0_a",
        "veh0_b",
    ]  # one per file, deduplicated


def test_dask_equals_sequential(sequential):
    groups, seq = sequential
    with dask_client(None, 2, processes=False) as client:
        par = run_dask(groups, CONFIG, client)
    assert [r["vehicle"] for r in par] == list(groups)
    for a, b in zip(seq, par):
        assert a["error"] is None and b["error"] is None
        (ta, ca), (tb, cb) = _theta_cov(a), _theta_cov(b)
        for r in REGIMES:
            np.testing.assert_allclose(tb[r], ta[r], rtol=1e-12, atol=0)
            np.testing.assert_allclose(cb[r], ca[r], rtol=1e-12, atol=0)
        assert a["summary"]["segments"] == b["summary"]["segments"] > 30


def test_vehicle_replay_is_gbe_replay(fleet_dir, sequential, capsys):
    """A one-log vehicle gives exactly the theta of ``gbe replay --json`` on that log (the fleet's imm: no link groups)."""
    log = fleet_dir / "veh2_trip00.log"
    assert (
        main(["replay", str(log), "--profile", "gbe-sim", "--json", "--quiet", "--link-groups", "none"]) == 0
    )
    ref = json.loads(capsys.readouterr().out)
    rec = run_sequential({"veh2": [str(log)]}, CONFIG)[0]
    theta, _ = _theta_cov(rec)
    assert [ref["theta"][n] for n in PARAM_NAMES] == list(theta["main"])
    for k in ("frames", "segments", "distance_m", "energy_out_j", "mean_abs_rel_error"):
        assert rec["summary"][k] == ref[k]


def test_gbe_fleet_cli_end_to_end(fleet_dir, sequential, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(
        [
            "fleet",
            str(fleet_dir),
            "--profile",
            "gbe-sim",
            "--vehicle-key",
            KEY,
            "--workers",
            "2",
            "--out",
            str(out),
            "--segments",
            "--json",
        ]
    )
    cap = capsys.readouterr()
    assert code == 0, cap.err
    s = json.loads(cap.out)
    assert s["vehicles"] == s["vehicles_ok"] == 6 and s["logs"] == 12 and s["errors"] == []
    assert "LocalCluster, 2 workers" in s["runner"]
    assert [o["vehicle"] for o in s["outliers"]] == ["veh9"]  # only the dragging brake
    groups, seq = sequential
    per = {v["vehicle"]: v for v in json.loads((out / "vehicles.json").read_text())}
    for rec in seq:  # process workers give the sequential result too
        (ta, ca), (tb, cb) = _theta_cov(rec), _theta_cov(per[rec["vehicle"]])
        for r in REGIMES:
            np.testing.assert_allclose(tb[r], ta[r], rtol=1e-12, atol=0)
            np.testing.assert_allclose(cb[r], ca[r], rtol=1e-12, atol=0)
    csv_lines = (out / "vehicles.csv").read_text().splitlines()
    assert len(csv_lines) == 7 and csv_lines[0].startswith("vehicle,logs,frames")
    seg = (out / "segments" / "veh0.csv").read_text().splitlines()
    assert len(seg) - 1 == per["veh0"]["summary"]["segments"]
    assert json.loads((out / "fleet.json").read_text())["outputs"]["fleet_prior.json"] == str(
        out / "fleet_prior.json"
    )
    # the fleet prior leaves the flagged vehicle out and is a model file gbe replay accepts
    prior = GreyBoxModel.load(out / "fleet_prior.json")
    meta = prior.metadata["fleet_prior"]
    assert meta["regimes"]["main"]["vehicles"] == 5 and meta["excluded"]["main"] == ["veh9"]
    assert s["fleet_prior"]["vehicles_used"]["main"] == [f"veh{i}" for i in range(5)]
    assert not np.array_equal(prior.theta["main"], GreyBoxModel.default().theta["main"])
    assert (
        main(
            [
                "replay",
                str(fleet_dir / "veh1_trip01.log"),
                "--profile",
                "gbe-sim",
                "--json",
                "--quiet",
                "--model",
                str(out / "fleet_prior.json"),
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["segments_updated"] > 10


def test_worker_killed_mid_run_results_complete_and_equal(sequential):
    """SIGKILL a worker process while it runs a vehicle: the scheduler reschedules, results equal."""
    groups, seq = sequential
    settings = CONFIG
    killed: dict = {}

    def killer(client):
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not killed:
            busy = {
                w: ks
                for w, ks in client.processing().items()
                if any(str(k).startswith("gbe-fleet") for k in ks)
            }
            if busy:
                victim = sorted(busy)[0]
                pid = client.run(os.getpid, workers=[victim])[victim]
                os.kill(pid, signal.SIGKILL)
                killed.update(worker=victim, pid=pid, tasks=list(busy[victim]))
                return
            time.sleep(0.005)

    with dask_client(None, 2, processes=True) as client:
        th = threading.Thread(target=killer, args=(client,), daemon=True)
        th.start()
        par = run_dask(groups, settings, client, retries=2)
        th.join(5)
        pids_after = set(client.run(os.getpid).values())
        # the restarted worker too runs without Dask's MALLOC_TRIM_THRESHOLD_ (it slows numpy temporaries down)
        assert set(client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_")).values()) == {None}
    assert killed and killed["tasks"], "the worker was not killed while it ran a task"
    assert killed["pid"] not in pids_after
    for a, b in zip(seq, par):
        assert b["error"] is None, b["error"]
        (ta, ca), (tb, cb) = _theta_cov(a), _theta_cov(b)
        for r in REGIMES:
            np.testing.assert_allclose(tb[r], ta[r], rtol=1e-12, atol=0)
            np.testing.assert_allclose(cb[r], ca[r], rtol=1e-12, atol=0)


# -- bad input ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "argv, words",
    [
        (["{missing}", "--profile", "gbe-sim"], "no such file"),
        (["{empty}", "--profile", "gbe-sim"], "no logs"),
        (["{dir}", "--profile", "gbe-sim", "--vehicle-key", "("], "not a valid regular expression"),
        (["{dir}", "--profile", "gbe-sim", "--vehicle-key", "^car"], "does not match"),
        (["{dir}", "--profile", "nope"], "no such profile"),
        (["{dir}", "--profile", "gbe-sim", "--model", "{missing}"], "cannot read model"),
        (["{dir}", "--profile", "gbe-sim", "--segments"], "--segments needs --out"),
        (["{dir}", "--profile", "gbe-sim", "--checkpoint", "x.json"], "gbe replay"),
        (
            ["{dir}", "--profile", "gbe-sim", "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "1"],
            "cannot connect",
        ),
        (["{dir}", "--profile", "gbe-sim", "--alpha", "2"], "alpha"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, words, fleet_dir, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    subs = {
        "{missing}": str(tmp_path / "nope.log"),
        "{empty}": str(tmp_path / "empty"),
        "{dir}": str(fleet_dir),
    }
    try:
        code = main(["fleet", *[subs.get(a, a) for a in argv]])
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err and words in err


def test_a_vehicle_with_an_unreadable_log_is_reported_not_fatal(fleet_dir, tmp_path, capsys):
    (tmp_path / "veh7_trip00.blf").write_bytes(b"this is no BLF log")
    shutil.copy(fleet_dir / "veh0_trip00.log", tmp_path / "veh0_trip00.log")
    code = main(
        ["fleet", str(tmp_path), "--profile", "gbe-sim", "--vehicle-key", KEY, "--sequential", "--json"]
    )
    cap = capsys.readouterr()
    assert code == 0
    s = json.loads(cap.out)
    assert s["vehicles"] == 2 and s["vehicles_ok"] == 1
    assert [e["vehicle"] for e in s["errors"]] == ["veh7"] and "cannot read" in s["errors"][0]["error"]
    assert cap.err.count("\n") == 1 and "veh7" in cap.err and "Traceback" not in cap.err


def test_gbe_fleet_on_an_existing_scheduler(fleet_dir, sequential, capsys):
    from dask.distributed import LocalCluster

    groups, seq = sequential
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        code = main(
            [
                "fleet",
                str(fleet_dir),
                "--profile",
                "gbe-sim",
                "--vehicle-key",
                KEY,
                "--scheduler",
                cluster.scheduler_address,
                "--json",
            ]
        )
    cap = capsys.readouterr()
    assert code == 0, cap.err
    s = json.loads(cap.out)
    assert s["runner"] == f"Dask scheduler {cluster.scheduler_address}" and s["vehicles_ok"] == 6
    theta = {r["vehicle"]: [r[f"theta_{n}"] for n in PARAM_NAMES] for r in s["per_vehicle"]}
    for rec in seq:
        assert theta[rec["vehicle"]] == list(_theta_cov(rec)[0]["main"])


# -- leave one out: downdated sums against the old fusion of the n - 1 others ----------------------
def _old_leave_one_out(posts, regime, spread, common_prior=True):
    """The former O(n^2) outlier reference: ``fuse_posteriors`` of the other n - 1 vehicles, for each vehicle."""
    out = []
    for i in range(len(posts)):
        others = posts[:i] + posts[i + 1 :]
        prior = None
        if common_prior and all(p.prior_theta is not None for p in others):
            t0, c0 = others[0].prior_theta[regime], others[0].prior_cov[regime]
            if all(
                np.array_equal(p.prior_theta[regime], t0) and np.array_equal(p.prior_cov[regime], c0)
                for p in others
            ):
                prior = (t0, c0)
        out.append(
            fuse_posteriors(
                np.stack([p.theta[regime] for p in others]),
                np.stack([p.cov[regime] for p in others]),
                None if prior is None else prior[0],
                None if prior is None else prior[1],
                spread,
            )
        )
    return out


def _conditioned_fleet(n, seed, with_prior=True, outlier=4.0):
    """n vehicles with full, moderately conditioned posterior covariances (in prior units) around a
    common prior, a spread between them, vehicle 0 off by ``outlier`` prior std; b3_1 fixed."""
    model = GreyBoxModel.default()
    rng = np.random.default_rng(seed)
    th0 = model.theta["main"]
    sd = 0.01 * np.abs(th0) + 1e-6
    fixed = PARAM_NAMES.index("b3_1")
    posts = []
    for i in range(n):
        a = rng.standard_normal((len(th0), len(th0)))
        c = (a @ a.T / len(th0) + 0.3 * np.eye(len(th0))) * 0.05 * np.outer(sd, sd)
        c[fixed, :] = c[:, fixed] = 0.0
        th = th0 + sd * (
            0.4 * rng.standard_normal(len(th0))
            + (outlier if i == 0 else 0.0) * (np.arange(len(th0)) % 3 == 0)
        )
        th[fixed] = th0[fixed]
        pc = np.diag(sd**2)
        pc[fixed, fixed] = 0.0
        pt = {r: th0.copy() for r in REGIMES} if with_prior else None
        posts.append(
            VehiclePosterior(
                f"v{i}",
                {r: th.copy() for r in REGIMES},
                {r: c.copy() for r in REGIMES},
                {"main": 5, "tail": 0},
                pt,
                {r: pc.copy() for r in REGIMES} if with_prior else None,
            )
        )
    return posts


@pytest.mark.parametrize("spread", ["dl", "empirical", "none"])
@pytest.mark.parametrize("with_prior", [True, False])
def test_leave_one_out_equals_the_old_quadratic_fusion(spread, with_prior):
    posts = _conditioned_fleet(12, seed=3, with_prior=with_prior)
    new = leave_one_out_fusions(posts, "main", spread)
    old = _old_leave_one_out(posts, "main", spread)
    assert any(np.abs(f.between).max() > 0 for f in old) == (spread != "none")  # the spread is exercised
    for a, b in zip(new, old):
        assert a.n == b.n == 11 and np.array_equal(a.active, b.active) and a.common_prior == b.common_prior
        for x, y in ((a.mean, b.mean), (a.cov_mean, b.cov_mean), (a.between, b.between), (a.cov, b.cov)):
            np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9 * np.abs(y).max())
        assert a.q_trace == pytest.approx(b.q_trace, rel=1e-9, abs=1e-9)
    rows = outlier_report(posts, spread=spread)
    for row, p, ref in zip(rows, posts, old):
        d2, _ = mahalanobis2(p.theta["main"], p.cov["main"], ref)
        assert row.d2 == pytest.approx(d2, rel=1e-9)
    assert rows[0].flagged and rows[0].vehicle == "v0"


def test_leave_one_out_where_removing_a_vehicle_changes_the_structure():
    posts = _conditioned_fleet(8, seed=5)
    # v1 alone has a zero variance in b0_1 (so without v1 it is free), v2 started from another prior
    j = PARAM_NAMES.index("b0_1")
    posts[1].cov["main"][j, :] = posts[1].cov["main"][:, j] = 0.0
    posts[2].prior_theta["main"] = posts[2].prior_theta["main"] * 1.001
    new = leave_one_out_fusions(posts, "main", "dl")
    old = _old_leave_one_out(posts, "main", "dl")
    assert old[1].active[j] and not old[0].active[j]  # the structure does change
    assert old[2].common_prior and not old[0].common_prior
    for a, b in zip(new, old):
        assert np.array_equal(a.active, b.active) and a.common_prior == b.common_prior
        np.testing.assert_allclose(a.mean, b.mean, rtol=1e-9)
        np.testing.assert_allclose(a.cov, b.cov, rtol=1e-9, atol=1e-9 * np.abs(b.cov).max())


def test_outlier_report_does_not_fuse_the_fleet_again_per_vehicle(monkeypatch):
    """The report sums the fleet once and downdates it: no fusion of n - 1 vehicles per vehicle (O(n^2))."""
    import gbe_filters.filters.fleet as fleet_mod

    calls = []
    real = fleet_mod.fuse_posteriors
    monkeypatch.setattr(
        fleet_mod, "fuse_posteriors", lambda *a, **k: calls.append(len(a[0])) or real(*a, **k)
    )
    posts = _conditioned_fleet(30, seed=7)
    rows = outlier_report(posts)
    assert len(rows) == 30 and rows[0].flagged
    assert calls == []  # the old report fused 29 vehicles 30 times
