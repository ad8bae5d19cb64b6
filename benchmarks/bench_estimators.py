"""Update cost of the online estimators against filterpy (issue 3).

* ``RLS.update`` (and the lean ``KalmanEstimator``) vs a plain filterpy
  ``KalmanFilter`` predict+update loop with F = I, H = phi^T, fading memory
  alpha = 1/sqrt(lambda), at state size 21, on the same random regressors;
  the estimates are checked to be identical (relative difference <= 1e-9).
  Goal: RLS >= 3x the updates/s of filterpy.
* the batch information-form path ``RLS.update_batch`` in segments/s, checked
  against the sequential result.  Goal: >= 1 M segments/s.
* the default estimator ``imm`` (one regime's view: 4 group corrections plus
  21 residuals = state size 25, two modes), ``advance`` by one segment plus
  ``update`` per step on realistic segments, against a filterpy
  ``KalmanFilter`` predict+update loop of the same state size (25) and, for
  reference, filterpy's ``IMMEstimator`` over two such KalmanFilters (what a
  user would otherwise run for a two-mode IMM).  Goal: >= 2x the KalmanFilter.

Rounds are interleaved (filterpy, ours, filterpy, ...) and the best round of
each is compared, so that load from other processes hits both alike.

Usage: ``python benchmarks/bench_estimators.py [--quick] [--json]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from filterpy.kalman import KalmanFilter  # noqa: E402

from gbe_filters.filters import RLS, ImmEstimator, KalmanEstimator  # noqa: E402
from gbe_filters.model.greybox import regressor  # noqa: E402

N_PARAMS = 21
LAMBDA = 0.9999


def problem(n_updates: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(N_PARAMS, N_PARAMS))
    P0 = A @ A.T / N_PARAMS + 0.1 * np.eye(N_PARAMS)
    th0 = rng.normal(size=N_PARAMS)
    Phi = rng.normal(size=(n_updates, N_PARAMS))
    y = Phi @ rng.normal(size=N_PARAMS) + 0.1 * rng.normal(size=n_updates)
    return th0, P0, Phi, y, 0.3


def run_filterpy(th0, P0, Phi, y, r, q=None):
    kf = KalmanFilter(dim_x=N_PARAMS, dim_z=1)
    kf.F = np.eye(N_PARAMS)
    kf.Q = np.zeros((N_PARAMS, N_PARAMS)) if q is None else q * np.eye(N_PARAMS)
    kf.P = P0.copy()
    kf.x = th0.reshape(-1, 1).copy()
    kf.R = np.array([[r]])
    kf.alpha = 1.0 / np.sqrt(LAMBDA) if q is None else 1.0
    t = time.perf_counter()
    for i in range(len(y)):
        kf.predict()
        kf.update(y[i], H=Phi[i][None, :])
    return time.perf_counter() - t, kf.x.ravel(), kf.P


def run_ours(est, Phi, y, r):
    upd = est.update
    t = time.perf_counter()
    for i in range(len(y)):
        upd(Phi[i], y[i], r)
    return time.perf_counter() - t, est.theta, est.P


def rel(a, b) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def bench_sequential(n_updates: int, rounds: int) -> dict:
    th0, P0, Phi, y, r = problem(n_updates)
    makers = {
        "rls": lambda: RLS(th0, P0, forgetting=LAMBDA, var_bound=None),
        "kf": lambda: KalmanEstimator(th0, P0, forgetting=LAMBDA, var_bound=None),
    }
    out = {}
    for name, make in makers.items():
        best_fp, best_ours = np.inf, np.inf
        for _ in range(rounds):
            t_fp, th_fp, P_fp = run_filterpy(th0, P0, Phi, y, r)
            t_us, th_us, P_us = run_ours(make(), Phi, y, r)
            best_fp, best_ours = min(best_fp, t_fp), min(best_ours, t_us)
        out[name] = {
            "filterpy_updates_per_s": n_updates / best_fp,
            "ours_updates_per_s": n_updates / best_ours,
            "ratio": best_fp / best_ours,
            "rel_diff_theta": rel(th_us, th_fp),
            "rel_diff_P": rel(P_us, P_fp),
        }
    # random-walk variant (not a speed goal): filterpy with the same Q
    q = 1e-6
    t_fp, th_fp, P_fp = run_filterpy(th0, P0, Phi[: n_updates // 4], y[: n_updates // 4], r, q=q)
    est = KalmanEstimator(th0, P0, process_noise=q, var_bound=None)
    t_us, th_us, P_us = run_ours(est, Phi[: n_updates // 4], y[: n_updates // 4], r)
    out["kf-rw"] = {"ratio": t_fp / t_us, "rel_diff_theta": rel(th_us, th_fp), "rel_diff_P": rel(P_us, P_fp)}
    return out


def imm_problem(n_updates: int, seed: int = 2):
    """Realistic unit-distance segments (random Table IV environments, main regime) 1 % above the model."""
    from gbe_filters.compare import reference_model

    rng = np.random.default_rng(seed)
    model = reference_model()
    phi = regressor(
        rng.uniform(5, 44, n_updates),
        rng.uniform(-20, 50, n_updates),
        rng.uniform(1000, 1200, n_updates),
        rng.uniform(-4, 4, n_updates),
        rng.uniform(-10, 20, n_updates),
    )
    y = phi @ model.theta["main"] * 1.01 * (1 + 0.005 * rng.standard_normal(n_updates))
    return model, phi, y, (0.005 * y) ** 2


def run_imm(model, phi, y, r):
    est = ImmEstimator.from_model(model, "main")
    adv, upd = est.advance, est.update
    t = time.perf_counter()
    for i in range(len(y)):
        adv(0.5)  # one 500 m segment driven (process noise and mode mixing) ...
        upd(phi[i], y[i], r[i])  # ... and its measurement
    return time.perf_counter() - t, est


def run_filterpy_same_size(n: int, H: np.ndarray, y: np.ndarray, r: np.ndarray, q: float = 1e-8) -> float:
    kf = KalmanFilter(dim_x=n, dim_z=1)
    kf.F = np.eye(n)
    kf.Q = q * np.eye(n)
    kf.P = np.eye(n) * 1e-2
    kf.x = np.zeros((n, 1))
    t = time.perf_counter()
    for i in range(len(y)):
        kf.predict()
        kf.update(y[i], R=r[i], H=H[i][None, :])
    return time.perf_counter() - t


def run_filterpy_imm(n: int, H: np.ndarray, y: np.ndarray, r: np.ndarray) -> float:
    from filterpy.kalman import IMMEstimator

    filters = []
    for q in (1e-8, 4e-4):
        kf = KalmanFilter(dim_x=n, dim_z=1)
        kf.F = np.eye(n)
        kf.Q = q * np.eye(n)
        kf.P = np.eye(n) * 1e-2
        kf.x = np.zeros((n, 1))
        filters.append(kf)
    imm = IMMEstimator(filters, np.array([0.98, 0.02]), np.array([[0.98, 0.02], [0.10, 0.90]]))
    t = time.perf_counter()
    for i in range(len(y)):
        for f in filters:
            f.H = H[i][None, :]
            f.R = np.array([[r[i]]])
        imm.predict()
        imm.update(y[i])
    return time.perf_counter() - t


def bench_imm(n_updates: int, rounds: int) -> dict:
    model, phi, y, r = imm_problem(n_updates)
    est0 = ImmEstimator.from_model(model, "main")
    n = est0.core.n_state
    H = np.stack([est0.psi(p) for p in phi])  # the IMM's own regressors, for filterpy of the same state size
    yr = y - phi @ model.theta["main"]
    best_fp = best_us = best_imm = np.inf
    for _ in range(rounds):  # interleaved rounds, best of each
        best_fp = min(best_fp, run_filterpy_same_size(n, H, yr, r))
        t_us, est = run_imm(model, phi, y, r)
        best_us = min(best_us, t_us)
    n_imm = max(
        n_updates // 5, 1
    )  # filterpy's IMM is slow: a fifth of the updates, per-update rates compared
    for _ in range(max(1, rounds // 2)):
        best_imm = min(best_imm, run_filterpy_imm(n, H[:n_imm], yr[:n_imm], r[:n_imm]))
    truth = phi[:500] @ model.theta["main"] * 1.01
    err = float(
        np.abs(phi[:500] @ est.theta - truth).sum() / np.abs(truth).sum()
    )  # weighted: near-zero energies
    return {
        "state_size": n,
        "imm_updates_per_s": n_updates / best_us,
        "filterpy_kf_updates_per_s": n_updates / best_fp,
        "filterpy_imm_updates_per_s": n_imm / best_imm,
        "ratio_vs_kf": best_fp / best_us,
        "ratio_vs_filterpy_imm": (best_imm / n_imm) / (best_us / n_updates),
        "learnt_rel_error": err,
    }


def bench_batch(n_rows: int, rounds: int, n_check: int) -> dict:
    rng = np.random.default_rng(1)
    # realistic regressors: random segments over Table IV (main regime)
    v = rng.uniform(5, 44, n_rows)
    T = rng.uniform(-20, 50, n_rows)
    m = rng.uniform(1000, 1200, n_rows)
    g = rng.uniform(-4, 4, n_rows)
    w = rng.uniform(-10, 20, n_rows)
    t = time.perf_counter()
    Phi = regressor(v, T, m, g, w)
    t_phi = time.perf_counter() - t
    from gbe_filters.compare import reference_model
    from gbe_filters.filters import prior_from_model

    model = reference_model()
    th_true = model.theta["main"] * 1.01
    y = Phi @ th_true
    y = y * (1 + 0.005 * rng.standard_normal(n_rows))
    r = (0.01 * np.maximum(np.abs(y), 2e4)) ** 2
    theta0, P0, fixed = prior_from_model(model, "main")
    best = np.inf
    for _ in range(rounds):
        est = RLS(theta0, P0, forgetting=LAMBDA, var_bound=None, fixed=fixed)
        t = time.perf_counter()
        res = est.update_batch(Phi, y, r)
        best = min(best, time.perf_counter() - t)
    assert res.n_used == n_rows
    seq = RLS(theta0, P0, forgetting=LAMBDA, var_bound=None, fixed=fixed)
    for i in range(n_check):
        seq.update(Phi[i], y[i], r[i])
    chk = RLS(theta0, P0, forgetting=LAMBDA, var_bound=None, fixed=fixed)
    chk.update_batch(Phi[:n_check], y[:n_check], r[:n_check])
    grid = Phi[:2000]
    pred_err = float(np.abs(grid @ chk.theta / (grid @ seq.theta) - 1).max())
    return {
        "rows": n_rows,
        "segments_per_s": n_rows / best,
        "segments_per_s_incl_regressor": n_rows / (best + t_phi),
        "check_rows": n_check,
        "batch_vs_sequential_max_rel_prediction_diff": pred_err,
    }


def run(quick: bool = False) -> dict:
    """Measurements for ``python -m benchmarks`` (rows with ``name``, ``ratio`` and ``goal``)."""
    n_upd, rounds, n_rows, n_check = (500, 2, 20_000, 2_000) if quick else (10_000, 5, 1_000_000, 20_000)
    seq = bench_sequential(n_upd, rounds)
    imm = bench_imm(n_upd, rounds)
    bat = bench_batch(n_rows, 1 if quick else 3, n_check)
    ident = all(seq[k]["rel_diff_theta"] <= 1e-9 and seq[k]["rel_diff_P"] <= 1e-9 for k in seq)
    rows = [
        {
            "name": f"RLS update vs filterpy KalmanFilter predict+update, n = {N_PARAMS} ({n_upd} updates)",
            "updates_per_s": seq["rls"]["ours_updates_per_s"],
            "ratio": seq["rls"]["ratio"],
            "goal": ">= 3x, identical estimates",
        },
        {
            "name": "filterpy KalmanFilter predict+update (same data)",
            "updates_per_s": seq["rls"]["filterpy_updates_per_s"],
        },
        {
            "name": "KalmanEstimator (lean, fading memory) vs filterpy",
            "updates_per_s": seq["kf"]["ours_updates_per_s"],
            "ratio": seq["kf"]["ratio"],
        },
        {"name": "KalmanEstimator random walk vs filterpy with the same Q", "ratio": seq["kf-rw"]["ratio"]},
        {
            "name": f"imm (default) advance+update vs filterpy KalmanFilter predict+update, state size {imm['state_size']}",
            "updates_per_s": imm["imm_updates_per_s"],
            "ratio": imm["ratio_vs_kf"],
            "goal": ">= 2x",
        },
        {
            "name": "imm vs filterpy IMMEstimator over two KalmanFilters of that size",
            "updates_per_s": imm["filterpy_imm_updates_per_s"],
            "ratio": imm["ratio_vs_filterpy_imm"],
        },
        {
            "name": "max relative difference of theta and P vs filterpy (all three)",
            "rel_diff": max(max(v["rel_diff_theta"], v["rel_diff_P"]) for v in seq.values()),
            "goal": "<= 1e-9",
        },
        {
            "name": f"RLS.update_batch information form ({bat['rows']} segments)",
            "segments_per_s": bat["segments_per_s"],
            "goal": ">= 1e6 segments/s",
        },
        {
            "name": "same, including the regressor phi(v, env) of every segment",
            "segments_per_s": bat["segments_per_s_incl_regressor"],
        },
    ]
    goals = {
        "rls_ratio_ge_3": seq["rls"]["ratio"] >= 3.0,
        "identical_estimates": ident,
        "batch_ge_1M_per_s": bat["segments_per_s"] >= 1e6,
        "imm_ratio_ge_2": imm["ratio_vs_kf"] >= 2.0,
        "imm_learns": imm["learnt_rel_error"] <= 0.0025,
    }
    return {
        "benchmark": "estimators",
        "rows": rows,
        "sequential": seq,
        "imm": imm,
        "batch": bat,
        "goals": goals,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="tiny sizes (smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    out = run(args.quick)
    if args.json:
        print(json.dumps(out))
        return 0
    seq, b = out["sequential"], out["batch"]
    print(f"sequential updates, state size {N_PARAMS}, best of interleaved rounds")
    for k in ("rls", "kf"):
        s = seq[k]
        print(
            f"  {k:6s} {s['ours_updates_per_s']:10.0f} upd/s  filterpy {s['filterpy_updates_per_s']:9.0f} upd/s  "
            f"ratio {s['ratio']:.2f}x  rel diff theta {s['rel_diff_theta']:.1e} P {s['rel_diff_P']:.1e}"
        )
    s = seq["kf-rw"]
    print(
        f"  kf-rw  ratio {s['ratio']:.2f}x vs filterpy with Q  "
        f"rel diff theta {s['rel_diff_theta']:.1e} P {s['rel_diff_P']:.1e}"
    )
    im = out["imm"]
    print(
        f"  imm    {im['imm_updates_per_s']:10.0f} upd/s  filterpy KF (n = {im['state_size']}) "
        f"{im['filterpy_kf_updates_per_s']:9.0f} upd/s  ratio {im['ratio_vs_kf']:.2f}x; filterpy IMMEstimator "
        f"{im['filterpy_imm_updates_per_s']:.0f} upd/s, ratio {im['ratio_vs_filterpy_imm']:.1f}x; "
        f"learnt error {100 * im['learnt_rel_error']:.3f}%"
    )
    print(
        f"batch information form: {b['rows']} segments, {b['segments_per_s'] / 1e6:.2f} M segments/s "
        f"({b['segments_per_s_incl_regressor'] / 1e6:.2f} M/s including the regressor); "
        f"vs sequential on {b['check_rows']}: max rel prediction diff "
        f"{b['batch_vs_sequential_max_rel_prediction_diff']:.1e}"
    )
    print("goals:", ", ".join(f"{k} {'OK' if v else 'NOT MET'}" for k, v in out["goals"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
