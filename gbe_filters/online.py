"""Online updating of a fitted grey-box model from driven segments (paper Section IV).

:class:`OnlineModel` holds one estimator per wind regime (``"main"`` / ``"tail"``,
picked by the segment's mean wind through :meth:`GreyBoxModel.regime`) and
updates it from :class:`~gbe_filters.segment.Segment` s.  It is what the replay,
streaming and SUMO drivers and the comparison API use.

Two update paths
----------------
``update_path="direct"`` (default, live streaming)
    Each segment is one measurement of eq (10)/(12):
    ``y = E_seg * d_u / d_seg = phi(v, env)^T theta + noise`` with ``v`` the
    segment's mean speed and ``env`` its mean environment.  The measurement
    variance is ``(noise_rel * max(|phi^T theta|, noise_floor_j))^2`` unless
    ``noise_var`` is given.

``update_path="paper"`` (paper-faithful, Fig. 3 steps S3-S5)
    Segments are collected while the environment stays the same (within
    ``env_tol``); every ``paper_batch`` segments -- or when the environment
    changes, if at least ``paper_min_points`` were collected -- beta is refitted
    by stochastic Kriging (:func:`gbe_filters.kriging.fit_kriging`, basis
    ``[1/v, 1, v, v^2]``, eq 17-20, after removing the fixed cubic term of the
    tail regime, eq 17), and the sub-parameters are RLS-updated (S5) from
    ``beta = A(env) theta`` (eq 12) with the Kriging covariance of beta as the
    measurement covariance (whitened into 4 scalar updates, so lambda applies
    per beta component).

Segments that cannot be used -- NaN/inf, distance or duration <= 0, an
environment outside Table IV, a mean speed outside ``speed_range`` (the
steady-state model is fitted on 5-44 m/s), or (optionally) unsteady -- are
counted by reason in :attr:`OnlineModel.skipped` and skipped; they never raise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import EstimatorStateError

from .errors import GbeError, InputError
from .filters.base import DEFAULT_PRIOR_REL_STD, DEFAULT_VAR_BOUND, Estimator, UpdateResult
from .filters.kalman import KalmanEstimator
from .filters.rls import RLS
from .greybox import N_PARAMS, PARAM_NAMES, REGIMES, GreyBoxModel, beta_design, tail_term
from .inputs import SPEED_RANGE_MS, TABLE_IV_RANGES
from .segment import Segment

ESTIMATORS = ("rls", "kf", "kf-rw")
"""Estimator names: RLS (eq 13-16), its Kalman equivalent, the random-walk Kalman filter."""

UPDATE_PATHS = ("direct", "paper")

DEFAULT_FORGETTING = 0.9999
"""The paper's lambda for model updating (Section IV.A)."""
DEFAULT_SATURATION = 0.1
"""The paper's saturation: +-10% of the prior sub-parameters."""
DEFAULT_NOISE_REL = 0.01
"""Assumed relative measurement noise of one segment's energy (1 sigma)."""
DEFAULT_NOISE_FLOOR_J = 20e3
"""Floor (J per unit distance) of the energy the relative noise applies to (near-zero energies downhill)."""
DEFAULT_PROCESS_NOISE_REL = 1e-4
"""Random-walk std per segment of the ``kf-rw`` estimator, in prior standard deviations.

On the ``ageing`` scenario (rolling resistance +10% over 200,000 segments) it
tracks with a lag of ~7,000 segments against ~21,600 for RLS with lambda =
0.9999 (``gbe compare --scenario ageing``): forgetting gives every direction a
memory of 1/(1-lambda) = 10^4 updates *of its regime* (13,000 stream segments
for the main regime, 40,000 for the tail one), while the random walk's memory
shrinks where the data are informative (about sqrt(R / (Q * information)))."""
DEFAULT_ENV_TOL = {"temperature_c": 1.0, "mass_kg": 10.0, "grade_deg": 0.25, "wind_ms": 1.0}
"""Paper path: how far a segment's environment may differ from the collected set's first one."""

SKIP_REASONS = ("nonfinite", "bad_distance", "out_of_range", "speed_out_of_range", "unsteady")
STATE_FORMAT = "gbe-filters/online-state"
STATE_VERSION = 1

_ENV_FIELDS = ("temperature_c", "mass_kg", "grade_deg", "wind_ms")


@dataclass(frozen=True)
class SegmentUpdate:
    """What :meth:`OnlineModel.update` did with one segment.

    Attributes
    ----------
    status : str
        ``"updated"``, ``"rejected"`` (the estimator refused it, state
        untouched), ``"skipped"`` (unusable segment, counted) or ``"buffered"``
        (paper path: collected for the next Kriging refit).
    regime : str or None
        Wind regime of the segment.
    measured_j, predicted_j : float
        Segment energy and the model's prediction before the update (J, for the
        segment's own distance; NaN if skipped).
    reason : str or None
        Skip or rejection reason.
    saturated : bool
        The saturation clipped a sub-parameter in this update.
    n_refits : int
        Paper path: Kriging refits (and S5 updates) triggered by this segment.
    result : UpdateResult or None
        The estimator's result (direct path).
    """

    status: str
    regime: str | None
    measured_j: float = math.nan
    predicted_j: float = math.nan
    reason: str | None = None
    saturated: bool = False
    n_refits: int = 0
    result: UpdateResult | None = None

    @property
    def accepted(self) -> bool:
        """True if the segment changed (or will change, when buffered) the model."""
        return self.status in ("updated", "buffered")

    @property
    def innovation_j(self) -> float:
        """Measured minus predicted energy (J)."""
        return self.measured_j - self.predicted_j


def make_estimator(
    kind: str,
    model: GreyBoxModel,
    regime: str,
    forgetting: float = DEFAULT_FORGETTING,
    saturation: float | None = DEFAULT_SATURATION,
    prior_rel_std: float | None = DEFAULT_PRIOR_REL_STD,
    process_noise_rel: float = DEFAULT_PROCESS_NOISE_REL,
    var_bound: float | None = DEFAULT_VAR_BOUND,
) -> Estimator:
    """One estimator for one regime of ``model``.

    ``"rls"``: :class:`RLS` with ``forgetting``; ``"kf"``: :class:`KalmanEstimator`
    with fading memory ``alpha = 1/sqrt(forgetting)`` (equivalent to RLS);
    ``"kf-rw"``: :class:`KalmanEstimator` without forgetting and a random walk of
    ``process_noise_rel`` prior standard deviations per segment.
    """
    common = {"prior_rel_std": prior_rel_std, "saturation": saturation, "var_bound": var_bound}
    if kind == "rls":
        return RLS.from_model(model, regime, forgetting=forgetting, **common)
    if kind == "kf":
        return KalmanEstimator.from_model(model, regime, forgetting=forgetting, **common)
    if kind == "kf-rw":
        return KalmanEstimator.from_model(
            model, regime, forgetting=1.0, process_noise_rel=process_noise_rel, **common
        )
    raise InputError(f"unknown estimator {kind!r} (use one of {', '.join(ESTIMATORS)})")


class OnlineModel:
    """A grey-box model updated online, one estimator per wind regime.

    Parameters
    ----------
    model : GreyBoxModel
        The offline fit; its theta and covariance are the priors.
    estimator : {"rls", "kf", "kf-rw"}
        See :func:`make_estimator`.
    forgetting : float
        lambda (0.9999, the paper's value for updating); not used by ``kf-rw``.
    saturation : float or None
        +-fraction of the prior each sub-parameter may move (paper: 0.1).
    prior_rel_std : float or None
        Prior-uncertainty term added to the fit covariance
        (see :func:`~gbe_filters.filters.base.prior_from_model`).
    noise_rel : float
        Assumed relative noise (1 sigma) of a segment's energy.
    noise_floor_j : float
        Energy (J per unit distance) below which the noise no longer shrinks.
    process_noise_rel : float
        ``kf-rw``: random-walk std per segment, in prior standard deviations.
    var_bound : float or None
        Anti wind-up bound, multiple of each prior variance.
    update_path : {"direct", "paper"}
        See the module docstring.
    speed_range : (float, float) or None
        Mean speeds outside it are skipped (None: only ``v > 0`` is required).
    skip_unsteady : bool
        Skip segments flagged ``steady=False``.
    paper_batch, paper_min_points : int
        Paper path: segments per Kriging refit, and the least a flushed set needs.
    env_tol : dict, optional
        Paper path: tolerances of "the same environment" (see ``DEFAULT_ENV_TOL``).
    """

    def __init__(
        self,
        model: GreyBoxModel,
        estimator: str = "rls",
        forgetting: float = DEFAULT_FORGETTING,
        saturation: float | None = DEFAULT_SATURATION,
        prior_rel_std: float | None = DEFAULT_PRIOR_REL_STD,
        noise_rel: float = DEFAULT_NOISE_REL,
        noise_floor_j: float = DEFAULT_NOISE_FLOOR_J,
        process_noise_rel: float = DEFAULT_PROCESS_NOISE_REL,
        var_bound: float | None = DEFAULT_VAR_BOUND,
        update_path: str = "direct",
        speed_range: tuple[float, float] | None = SPEED_RANGE_MS,
        skip_unsteady: bool = False,
        paper_batch: int = 20,
        paper_min_points: int = 8,
        env_tol: dict[str, float] | None = None,
    ) -> None:
        if estimator not in ESTIMATORS:
            raise InputError(f"unknown estimator {estimator!r} (use one of {', '.join(ESTIMATORS)})")
        if update_path not in UPDATE_PATHS:
            raise InputError(f"unknown update_path {update_path!r} (use 'direct' or 'paper')")
        if not (float(noise_rel) > 0 and math.isfinite(float(noise_rel))):
            raise InputError(f"noise_rel must be > 0, got {noise_rel!r}")
        if not (float(noise_floor_j) >= 0 and math.isfinite(float(noise_floor_j))):
            raise InputError(f"noise_floor_j must be >= 0, got {noise_floor_j!r}")
        if paper_min_points < 6 or paper_batch < paper_min_points:
            raise InputError(
                "paper path needs paper_batch >= paper_min_points >= 6 (4 coefficients + 2 hyper-parameters)"
            )
        self.model = model
        self.config: dict[str, Any] = {
            "estimator": estimator,
            "forgetting": float(forgetting),
            "saturation": None if saturation is None else float(saturation),
            "prior_rel_std": None if prior_rel_std is None else float(prior_rel_std),
            "noise_rel": float(noise_rel),
            "noise_floor_j": float(noise_floor_j),
            "process_noise_rel": float(process_noise_rel),
            "var_bound": None if var_bound is None else float(var_bound),
            "update_path": update_path,
            "speed_range": None if speed_range is None else [float(speed_range[0]), float(speed_range[1])],
            "skip_unsteady": bool(skip_unsteady),
            "paper_batch": int(paper_batch),
            "paper_min_points": int(paper_min_points),
            "env_tol": dict(DEFAULT_ENV_TOL if env_tol is None else env_tol),
        }
        cfg = self.config
        self.estimators: dict[str, Estimator] = {
            r: make_estimator(
                estimator,
                model,
                r,
                cfg["forgetting"],
                cfg["saturation"],
                cfg["prior_rel_std"],
                cfg["process_noise_rel"],
                cfg["var_bound"],
            )  # fmt: skip
            for r in REGIMES
        }
        self.n_segments = 0
        self.n_updated = 0
        self.n_refits = 0
        self.skipped: dict[str, int] = dict.fromkeys(SKIP_REASONS, 0)
        self.paper_skipped: dict[str, int] = {"too_few_points": 0, "kriging_failed": 0, "rejected": 0}
        self._buffer: list[list[float]] = []  # paper path: [v, y_unit, T, m, grade, w]

    # -- helpers ----------------------------------------------------------------
    @property
    def unit_distance_m(self) -> float:
        return self.model.unit_distance_m

    @property
    def estimator(self) -> str:
        """Estimator name (``"rls"``, ``"kf"`` or ``"kf-rw"``)."""
        return self.config["estimator"]

    def _check_values(
        self, speed: float, temperature: float, mass: float, grade: float, wind: float
    ) -> str | None:
        """Skip reason for a (speed, environment), or None if usable."""
        vals = (speed, temperature, mass, grade, wind)
        if not all(math.isfinite(x) for x in vals):
            return "nonfinite"
        for x, name in zip(vals[1:], _ENV_FIELDS):
            lo, hi = TABLE_IV_RANGES[name]
            if not (lo - 1e-9 <= x <= hi + 1e-9):
                return "out_of_range"
        sr = self.config["speed_range"]
        if speed <= 0.0 or (sr is not None and not (sr[0] <= speed <= sr[1])):
            return "speed_out_of_range"
        return None

    def _segment_values(self, seg: Segment) -> tuple[str | None, tuple[float, ...], float]:
        """(skip reason, (v, T, m, grade, w), distance scale d_seg / d_u)."""
        try:
            vals = tuple(
                float(x) for x in (seg.speed_ms, seg.temperature_c, seg.mass_kg, seg.grade_deg, seg.wind_ms)
            )
            dist, dur, energy = float(seg.distance_m), float(seg.duration_s), float(seg.energy_j)
        except (TypeError, ValueError, AttributeError):
            return "nonfinite", (), math.nan
        if not (math.isfinite(dist) and math.isfinite(dur) and math.isfinite(energy)):
            return "nonfinite", vals, math.nan
        if dist <= 0.0 or dur <= 0.0:
            return "bad_distance", vals, math.nan
        reason = self._check_values(*vals)
        if reason is None and self.config["skip_unsteady"] and not bool(getattr(seg, "steady", True)):
            reason = "unsteady"
        return reason, vals, dist / self.model.unit_distance_m

    def regime_of(self, wind: float) -> str:
        """``"tail"`` for winds below the model's switch, else ``"main"``."""
        return "tail" if wind < self.model.wind_switch_ms else "main"

    def noise_var(self, predicted_unit_j: float) -> float:
        """Measurement variance (J^2, unit distance) assumed for a segment predicted at ``predicted_unit_j``."""
        e = max(abs(predicted_unit_j), self.config["noise_floor_j"])
        return (self.config["noise_rel"] * e) ** 2

    # -- prediction ---------------------------------------------------------------
    def predict(self, seg: Segment) -> tuple[float, float]:
        """Predicted energy (J) of the segment over its distance, and its variance (J^2).

        The variance is that of the current estimate (parameter uncertainty).
        Raises :class:`~gbe_filters.errors.InputError` for an unusable segment
        (outside Table IV, NaN ...); :meth:`update` counts and skips those instead.
        """
        reason, vals, scale = self._segment_values(seg)
        if reason is not None:
            raise InputError(f"segment not usable for prediction ({reason})")
        regime = self.regime_of(vals[4])
        phi = self.model.phi(*vals)
        mean, var = self.estimators[regime].predict(phi)
        return mean * scale, var * scale * scale

    def predict_values(
        self,
        speed: ArrayLike,
        temperature: ArrayLike,
        mass: ArrayLike,
        grade_deg: ArrayLike,
        wind: ArrayLike,
        distance: float | None = None,
    ) -> np.ndarray:
        """Vectorised predicted energy (J) of the current model (see :meth:`GreyBoxModel.energy`)."""
        return self.current_model().energy(speed, temperature, mass, grade_deg, wind, distance)

    # -- updating ---------------------------------------------------------------------
    def update(self, seg: Segment, noise_var: float | None = None) -> SegmentUpdate:
        """Update the model from one segment (direct or paper path).

        ``noise_var``: measurement variance in J^2 of the unit-distance energy
        (default from ``noise_rel``).  Never raises for a bad segment: it is
        counted in :attr:`skipped` and reported.
        """
        self.n_segments += 1
        reason, vals, scale = self._segment_values(seg)
        if reason is not None:
            self.skipped[reason] += 1
            return SegmentUpdate("skipped", None, reason=reason)
        y_unit = float(seg.energy_j) / scale
        return self._update_unit(vals, y_unit, scale, noise_var)

    def update_values(
        self,
        speed: float,
        temperature: float,
        mass: float,
        grade_deg: float,
        wind: float,
        energy_unit_j: float,
        noise_var: float | None = None,
    ) -> SegmentUpdate:
        """As :meth:`update` for one unit-distance segment given by plain numbers."""
        self.n_segments += 1
        vals = (float(speed), float(temperature), float(mass), float(grade_deg), float(wind))
        reason = "nonfinite" if not math.isfinite(float(energy_unit_j)) else self._check_values(*vals)
        if reason is not None:
            self.skipped[reason] += 1
            return SegmentUpdate("skipped", None, reason=reason)
        return self._update_unit(vals, float(energy_unit_j), 1.0, noise_var)

    def _update_unit(
        self, vals: tuple[float, ...], y_unit: float, scale: float, noise_var: float | None
    ) -> SegmentUpdate:
        regime = self.regime_of(vals[4])
        est = self.estimators[regime]
        phi = self.model.phi(*vals)
        pred, _ = est.predict(phi)
        if self.config["update_path"] == "paper":
            n_fits, sat = self._paper_collect(vals, y_unit)
            return SegmentUpdate("buffered", regime, y_unit * scale, pred * scale, None, sat, n_fits)
        r = self.noise_var(pred) if noise_var is None else noise_var
        res = est.update(phi, y_unit, r)
        if not res.accepted:
            return SegmentUpdate("rejected", regime, y_unit * scale, pred * scale, res.reason, False, 0, res)
        self.n_updated += 1
        return SegmentUpdate("updated", regime, y_unit * scale, pred * scale, None, res.saturated, 0, res)

    def update_prepared(self, regime: str, phi: np.ndarray, y_unit: float) -> UpdateResult:
        """Direct-path update from an already validated regressor (fast path of the comparison API)."""
        est = self.estimators[regime]
        mean = est.predict_mean(phi)
        res = est.update(phi, y_unit, self.noise_var(mean))
        self.n_segments += 1
        if res.accepted:
            self.n_updated += 1
        return res

    # -- paper path (S3-S5) -------------------------------------------------------
    def _same_env(self, vals: tuple[float, ...]) -> bool:
        if not self._buffer:
            return True
        first = self._buffer[0]
        tol = self.config["env_tol"]
        return all(abs(vals[i + 1] - first[i + 2]) <= tol[name] for i, name in enumerate(_ENV_FIELDS))

    def _paper_collect(self, vals: tuple[float, ...], y_unit: float) -> tuple[int, bool]:
        n_fits, sat = 0, False
        if not self._same_env(vals):
            n_fits, sat = self.flush()
        self._buffer.append([vals[0], y_unit, *vals[1:]])
        if len(self._buffer) >= self.config["paper_batch"]:
            k, s = self.flush()
            n_fits += k
            sat |= s
        return n_fits, sat

    def flush(self) -> tuple[int, bool]:
        """Paper path: refit beta from the collected segments and update (S4, S5).

        Returns (number of refits done, whether the saturation bit).  A set with
        fewer than ``paper_min_points`` segments is dropped and counted.
        """
        buf, self._buffer = self._buffer, []
        if not buf:
            return 0, False
        if len(buf) < self.config["paper_min_points"]:
            self.paper_skipped["too_few_points"] += 1
            return 0, False
        from .kriging import fit_kriging

        a = np.array(buf)
        v, y = a[:, 0], a[:, 1]
        env = a[:, 2:].mean(axis=0)
        regime = self.regime_of(float(env[3]))
        est = self.estimators[regime]
        tail = regime == "tail"
        if tail:  # eq (17): remove the fixed tail term g(v + w) before Kriging
            y = y - est.theta[PARAM_NAMES.index("b3_1")] * tail_term(v + a[:, 5], self.model.tail_basis)
        try:
            fit = fit_kriging(v, y)
            L = np.linalg.cholesky(0.5 * (fit.beta_cov + fit.beta_cov.T))
        except (GbeError, np.linalg.LinAlgError):
            self.paper_skipped["kriging_failed"] += 1
            return 0, False
        if not (np.all(np.isfinite(fit.beta)) and np.all(np.isfinite(L))):
            self.paper_skipped["kriging_failed"] += 1
            return 0, False
        A = beta_design(*env)[:4]  # beta_k = A_k(env) theta, eq (12); beta_3 stays fixed
        # Whiten: L^-1 beta = L^-1 A theta + unit-variance independent noise.
        Linv = np.linalg.inv(L)
        H = Linv @ A
        z = Linv @ fit.beta
        sat = False
        for k in range(4):
            res = est.update(H[k], float(z[k]), 1.0)
            if not res.accepted:
                self.paper_skipped["rejected"] += 1
            sat |= res.saturated
        self.n_refits += 1
        self.n_updated += len(buf)
        return 1, sat

    # -- output -------------------------------------------------------------------------
    def current_model(self) -> GreyBoxModel:
        """The updated model (theta and covariance of each regime), e.g. for the router."""
        theta = {r: self.estimators[r].theta for r in REGIMES}
        cov = {}
        for r in REGIMES:
            P = self.estimators[r].P
            cov[r] = 0.5 * (P + P.T)
        meta = dict(self.model.metadata)
        meta["online"] = {
            "estimator": self.estimator,
            "update_path": self.config["update_path"],
            **self.stats(),
        }
        return GreyBoxModel(
            theta, cov, self.model.unit_distance_m, self.model.wind_switch_ms, self.model.hysteresis_ms, meta,
            self.model.tail_basis,
        )

    def stats(self) -> dict[str, Any]:
        """Counters: segments seen, updated, skipped by reason, estimator counters per regime."""
        return {
            "n_segments": self.n_segments,
            "n_updated": self.n_updated,
            "n_skipped": sum(self.skipped.values()),
            "skipped": dict(self.skipped),
            "n_refits": self.n_refits,
            "paper_skipped": dict(self.paper_skipped),
            "estimators": {r: self.estimators[r].counters() for r in REGIMES},
        }

    # -- save / restore ---------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Complete state (JSON-serialisable); :meth:`from_state_dict` continues bit-identically."""
        from .modelfile import model_to_dict

        return {
            "format": STATE_FORMAT,
            "version": STATE_VERSION,
            "config": {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.config.items()},
            "model": model_to_dict(self.model),
            "estimators": {r: self.estimators[r].state_dict() for r in REGIMES},
            "counters": {
                "n_segments": self.n_segments,
                "n_updated": self.n_updated,
                "n_refits": self.n_refits,
                "skipped": dict(self.skipped),
                "paper_skipped": dict(self.paper_skipped),
            },
            "buffer": [list(map(float, row)) for row in self._buffer],
        }

    @classmethod
    def from_state_dict(cls, d: Any) -> OnlineModel:
        """Restore from :meth:`state_dict`; raises :class:`EstimatorStateError` if malformed."""
        from .modelfile import model_from_dict

        if not isinstance(d, dict) or d.get("format") != STATE_FORMAT:
            raise EstimatorStateError("not a gbe-filters online-model state")
        if d.get("version") != STATE_VERSION:
            raise EstimatorStateError(f"unknown online-model state version {d.get('version')!r}")
        try:
            model = model_from_dict(d["model"], "online state")
            cfg = dict(d["config"])
            sr = cfg.get("speed_range")
            obj = cls(
                model,
                estimator=cfg["estimator"],
                forgetting=cfg["forgetting"],
                saturation=cfg["saturation"],
                prior_rel_std=cfg["prior_rel_std"],
                noise_rel=cfg["noise_rel"],
                noise_floor_j=cfg["noise_floor_j"],
                process_noise_rel=cfg["process_noise_rel"],
                var_bound=cfg["var_bound"],
                update_path=cfg["update_path"],
                speed_range=None if sr is None else (sr[0], sr[1]),
                skip_unsteady=cfg["skip_unsteady"],
                paper_batch=cfg["paper_batch"],
                paper_min_points=cfg["paper_min_points"],
                env_tol=cfg["env_tol"],
            )
            obj.estimators = {r: Estimator.from_state_dict(d["estimators"][r]) for r in REGIMES}
            c = d["counters"]
            obj.n_segments = int(c["n_segments"])
            obj.n_updated = int(c["n_updated"])
            obj.n_refits = int(c["n_refits"])
            obj.skipped.update({str(k): int(v) for k, v in c["skipped"].items()})
            obj.paper_skipped.update({str(k): int(v) for k, v in c["paper_skipped"].items()})
            buf = [[float(x) for x in row] for row in d["buffer"]]
            if any(len(row) != 6 for row in buf):
                raise ValueError("buffer rows must have 6 values")
            obj._buffer = buf
        except EstimatorStateError:
            raise
        except (GbeError, KeyError, TypeError, ValueError, AttributeError) as exc:
            raise EstimatorStateError(f"malformed online-model state ({type(exc).__name__}: {exc})") from None
        for r in REGIMES:
            if obj.estimators[r].n_params != N_PARAMS:
                raise EstimatorStateError(
                    f"online-model state: regime {r!r} has the wrong number of parameters"
                )
        return obj

    def __repr__(self) -> str:
        return (
            f"OnlineModel(estimator={self.estimator!r}, path={self.config['update_path']!r}, "
            f"segments={self.n_segments}, updated={self.n_updated})"
        )
