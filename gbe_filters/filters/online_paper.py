"""The paper's online update path, Fig. 3 steps S3-S5 (Section IV): Kriging refit, then RLS on the betas.

Segments are collected while the environment stays the same (within
``env_tol``); every ``batch`` segments -- or when the environment changes, if
at least ``min_points`` were collected -- beta is refitted by stochastic
Kriging (:func:`gbe_filters.fit.kriging.fit_kriging`, basis ``[1/v, 1, v, v^2]``,
eq 17-20, after removing the fixed tail term of the tail regime, eq 17), and
the sub-parameters are updated (S5) from ``beta = A(env) theta`` (eq 12) with
the Kriging covariance of beta as the measurement covariance, whitened into 4
scalar updates so that lambda applies per beta component.

:class:`PaperPath` holds the collected set; :class:`~gbe_filters.filters.online.OnlineModel`
(``update_path="paper"``) drives it with its estimators.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from gbe_filters.errors import GbeError
from gbe_filters.model.greybox import PARAM_NAMES, beta_design, tail_term
from gbe_filters.model.physics import air_density_ratio

ENV_FIELDS = ("temperature_c", "mass_kg", "grade_deg", "wind_ms")
"""Environment fields of a collected row ``[v, y_unit, T, m, grade, w]``, after v and y."""

DEFAULT_ENV_TOL = {"temperature_c": 1.0, "mass_kg": 10.0, "grade_deg": 0.25, "wind_ms": 1.0}
"""How far a segment's environment may differ from the collected set's first one."""

SKIP_KINDS = ("too_few_points", "kriging_failed", "rejected")


class PaperPath:
    """The collected set of one environment and the S4/S5 refit (see the module docstring).

    Parameters
    ----------
    batch : segments per Kriging refit.
    min_points : the least a flushed set needs (4 coefficients + 2 hyper-parameters).
    env_tol : tolerances of "the same environment".
    tail_basis : the model's tail term g(v + w) (removed before Kriging, eq 17).
    air_density_law : the model's vehicle's (:func:`~gbe_filters.model.greybox.beta_design`).
    """

    def __init__(
        self,
        batch: int,
        min_points: int,
        env_tol: Mapping[str, float],
        tail_basis: str,
        air_density_law: str = "constant",
    ) -> None:
        self.batch = int(batch)
        self.min_points = int(min_points)
        self.env_tol = dict(env_tol)
        self.tail_basis = tail_basis
        self.air_density_law = air_density_law
        self.buffer: list[list[float]] = []  # [v, y_unit, T, m, grade, w]
        self.skipped: dict[str, int] = dict.fromkeys(SKIP_KINDS, 0)
        self.n_refits = 0

    def _same_env(self, vals: tuple[float, ...]) -> bool:
        if not self.buffer:
            return True
        first = self.buffer[0]
        return all(abs(vals[i + 1] - first[i + 2]) <= self.env_tol[name] for i, name in enumerate(ENV_FIELDS))

    def collect(
        self,
        vals: tuple[float, ...],
        y_unit: float,
        estimators: Mapping[str, Any],
        regime_of: Callable[[float], str],
    ) -> tuple[int, bool, int]:
        """Add a segment (``vals`` = v, T, m, grade, w); refit when due.

        Returns (refits done, whether the saturation bit, segments absorbed).
        """
        n_fits, sat, used = 0, False, 0
        if not self._same_env(vals):
            n_fits, sat, used = self.flush(estimators, regime_of)
        self.buffer.append([vals[0], y_unit, *vals[1:]])
        if len(self.buffer) >= self.batch:
            k, s, u = self.flush(estimators, regime_of)
            n_fits, sat, used = n_fits + k, sat | s, used + u
        return n_fits, sat, used

    def flush(
        self, estimators: Mapping[str, Any], regime_of: Callable[[float], str]
    ) -> tuple[int, bool, int]:
        """Refit beta from the collected segments and update the regime's estimator (S4, S5).

        Returns (refits done, saturation bit, segments absorbed).  A set with
        fewer than ``min_points`` segments is dropped and counted.
        """
        buf, self.buffer = self.buffer, []
        if not buf:
            return 0, False, 0
        if len(buf) < self.min_points:
            self.skipped["too_few_points"] += 1
            return 0, False, 0
        from gbe_filters.fit.kriging import fit_kriging

        a = np.array(buf)
        v, y = a[:, 0], a[:, 1]
        env = a[:, 2:].mean(axis=0)
        regime = regime_of(float(env[3]))
        est = estimators[regime]
        if regime == "tail":  # eq (17): remove the fixed tail term g(v + w) before Kriging
            b31 = np.asarray(est.theta)[PARAM_NAMES.index("b3_1")]
            y = y - b31 * tail_term(v + a[:, 5], self.tail_basis) * air_density_ratio(
                a[:, 2], self.air_density_law
            )
        try:
            fit = fit_kriging(v, y)
            L = np.linalg.cholesky(0.5 * (fit.beta_cov + fit.beta_cov.T))
        except (GbeError, np.linalg.LinAlgError):
            self.skipped["kriging_failed"] += 1
            return 0, False, 0
        if not (np.all(np.isfinite(fit.beta)) and np.all(np.isfinite(L))):
            self.skipped["kriging_failed"] += 1
            return 0, False, 0
        t_c, m_kg, g_deg, w_ms = (float(x) for x in env)
        # beta_k = A_k(env) theta, eq (12); beta_3 stays fixed
        A = beta_design(t_c, m_kg, g_deg, w_ms, self.air_density_law)[:4]
        # Whiten: L^-1 beta = L^-1 A theta + unit-variance independent noise.
        Linv = np.linalg.inv(L)
        H = Linv @ A
        z = Linv @ fit.beta
        sat = False
        for k in range(4):  # S5: one RLS step per whitened beta component (eq 14-16)
            res = est.update(H[k], float(z[k]), 1.0)
            if not res.accepted:
                self.skipped["rejected"] += 1
            sat |= bool(getattr(res, "saturated", False))
        self.n_refits += 1
        return 1, sat, len(buf)

    def state_dict(self) -> dict[str, Any]:
        return {
            "buffer": [list(map(float, row)) for row in self.buffer],
            "skipped": dict(self.skipped),
            "n_refits": self.n_refits,
        }

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        buf = [[float(x) for x in row] for row in d["buffer"]]
        if any(len(row) != 6 for row in buf):
            raise ValueError("buffer rows must have 6 values")
        self.buffer = buf
        self.skipped.update({str(k): int(v) for k, v in d["skipped"].items()})
        self.n_refits = int(d["n_refits"])
