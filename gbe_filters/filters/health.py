"""Long-run numerical health of an estimator on poorly exciting data (issue 7).

The stream: ``n_stretches`` stretches of constant speed *and* environment
(random, main wind regime), each ``n_updates / n_stretches`` updates long, so
for a long time only one direction of the 21-dimensional parameter space is
excited while lambda < 1 inflates all the others -- the classic wind-up
setting.  The true vehicle sits ``offset`` above the model; on the last
stretch it changes again by ``change`` (a further relative deviation), and the
estimator must converge to it.  Measurements carry relative noise ``noise``.

Every ``check_every`` updates the state is checked: ``P`` symmetric, positive
definite on the free sub-parameters (Cholesky of the scaled ``P``), every
variance within the bound, ``theta`` finite and inside the saturation band.
Used by ``tests/test_filters.py`` (1e5 updates) and
``benchmarks/longrun_estimators.py`` (1e6).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from gbe_filters.filters.square_root import SquareRootEstimator, cholesky_lower
from gbe_filters.model.greybox import regressor
from gbe_filters.model.inputs import SPEED_RANGE_MS, TABLE_IV_RANGES


@dataclass
class HealthReport:
    """Outcome of :func:`longrun_health` (all checks over the whole run)."""

    n_updates: int
    n_accepted: int
    n_rejected: int
    n_bounded: int
    n_saturated: int
    n_checks: int
    n_not_symmetric: int
    n_not_spd: int
    n_over_bound: int
    n_nonfinite_theta: int
    n_outside_band: int
    max_var_ratio: float
    min_eig_scaled: float
    max_cond_scaled: float
    final_rel_error: float
    seconds: float

    @property
    def healthy(self) -> bool:
        """All checks passed at every check point."""
        return not (
            self.n_not_symmetric
            or self.n_not_spd
            or self.n_over_bound
            or self.n_nonfinite_theta
            or self.n_outside_band
        )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["healthy"] = self.healthy
        return d


def check_state(est: SquareRootEstimator) -> dict[str, Any]:
    """Symmetry, positive definiteness, variance bound, finiteness and saturation of one state."""
    P = est.P
    th = est.theta
    a = ~est.fixed
    scale = est.prior_scale
    Ps = P[np.ix_(a, a)] / np.outer(scale[a], scale[a])
    sym = bool(np.array_equal(P, P.T) or np.abs(P - P.T).max() <= 1e-12 * np.abs(P).max())
    spd = cholesky_lower(np.ascontiguousarray(Ps)) is not None
    eig = np.linalg.eigvalsh(0.5 * (Ps + Ps.T)) if a.any() else np.array([1.0])
    ratio = float(np.diag(Ps).max()) if a.any() else 0.0
    bound = est.var_bound
    out: dict[str, Any] = {
        "symmetric": sym,
        "spd": spd and bool(eig.min() > 0),
        "within_bound": bound is None or ratio <= bound * (1 + 1e-9),
        "finite": bool(np.all(np.isfinite(th)) and np.all(np.isfinite(P))),
        "var_ratio": ratio,
        "min_eig": float(eig.min()),
        "cond": float(eig.max() / eig.min()) if eig.min() > 0 else float("inf"),
    }
    sat = est.saturation
    if sat is None:
        out["in_band"] = True
    else:
        ref = est.theta_ref
        out["in_band"] = bool(np.all(np.abs(th - ref) <= sat * np.abs(ref) * (1 + 1e-12) + 1e-300))
    return out


def longrun_health(
    est: SquareRootEstimator,
    theta_true: np.ndarray,
    n_updates: int = 100_000,
    n_stretches: int = 5,
    change: float = 0.02,
    noise: float = 0.005,
    noise_rel: float = 0.01,
    check_every: int = 1000,
    seed: int = 0,
) -> HealthReport:
    """Run ``est`` (main-regime sub-parameters) on the poorly exciting stream described above.

    ``theta_true`` is the true vehicle before the change; on the last stretch
    the true energy is ``(1 + change)`` times that.  The measurement variance
    passed to the estimator is ``(noise_rel * y_true)^2``.  Returns a
    :class:`HealthReport`; ``final_rel_error`` is the error at the last
    stretch's (speed, environment) after it.
    """
    rng = np.random.default_rng(seed)
    n_updates = int(n_updates)
    stretch = max(1, n_updates // n_stretches)
    counts = {k: 0 for k in ("checks", "sym", "spd", "bound", "finite", "band")}
    max_ratio, min_eig, max_cond = 0.0, np.inf, 0.0
    accepted = 0
    t0 = time.perf_counter()
    done = 0
    phi = np.zeros(theta_true.shape[0])
    y_true = 0.0
    while done < n_updates:
        v = rng.uniform(*SPEED_RANGE_MS)
        t_c, m_kg, g_deg = (
            rng.uniform(*TABLE_IV_RANGES[k]) for k in ("temperature_c", "mass_kg", "grade_deg")
        )
        w = rng.uniform(-10.0, TABLE_IV_RANGES["wind_ms"][1])
        phi = regressor(v, t_c, m_kg, g_deg, w)
        last = done + stretch >= n_updates
        y_true = float(phi @ theta_true) * ((1.0 + change) if last else 1.0)
        r = (noise_rel * y_true) ** 2
        m = min(stretch, n_updates - done)
        ys = y_true * (1.0 + noise * rng.standard_normal(m))
        for i in range(m):
            accepted += est.update(phi, ys[i], r).accepted
            if (done + i + 1) % check_every == 0:
                c = check_state(est)
                counts["checks"] += 1
                counts["sym"] += not c["symmetric"]
                counts["spd"] += not c["spd"]
                counts["bound"] += not c["within_bound"]
                counts["finite"] += not c["finite"]
                counts["band"] += not c["in_band"]
                max_ratio = max(max_ratio, c["var_ratio"])
                min_eig = min(min_eig, c["min_eig"])
                max_cond = max(max_cond, c["cond"])
        done += m
    final = abs(est.predict(phi)[0] / y_true - 1.0)
    return HealthReport(
        n_updates,
        accepted,
        est.n_rejected,
        est.n_bounded,
        est.n_saturated,
        counts["checks"],
        counts["sym"],
        counts["spd"],
        counts["bound"],
        counts["finite"],
        counts["band"],
        max_ratio,
        float(min_eig),
        max_cond,
        float(final),
        time.perf_counter() - t0,
    )
