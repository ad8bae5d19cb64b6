"""An estimator that tracks: physically structured scale corrections, two-mode IMM (issue 13; kind ``imm``).

Instead of letting 21 sub-parameters wander (and clipping them at the
paper's +-10 %), the vehicle's deviation from the offline model is described
by a few *relative scale factors*, one per physical part of the energy:

    theta_r = theta0_r * (1 + T c)                                   (shape)

with ``theta0_r`` the offline fit of wind regime r, ``c`` (one entry per group)
the correction and ``T`` (n x G) the group loading: ``T[j, g] = 1`` if
sub-parameter j belongs to group g (:data:`DEFAULT_GROUPS`: HVAC ``b_m1_*``,
rolling ``b0_1, b0_2, b2_1, b2_2``, gravity/mass ``b0_3``, aero the rest).
Every sub-parameter of a group moves by the same fraction, so no single one
is clipped and the shape of each physical term stays the offline one.  In
regressor form (eq 10, 12) the measurement is linear in ``c``::

    E = phi^T theta0_r + psi_r^T c,   psi_r,g = sum_j phi_j theta0_r,j T[j, g]

*Shared by both wind regimes.*  ``c`` describes the vehicle, not the wind, so
one correction state serves both regimes: :meth:`ImmEstimator.shared` builds
one :class:`ImmCorrection` and one :class:`ImmEstimator` view per regime on
it (what :class:`~gbe_filters.filters.online.OnlineModel` does for ``"imm"``); each
view has its regime's ``theta0`` and follows the estimator protocol.

*Two modes (interacting multiple models).*  ``c`` follows a random walk whose
size depends on a hidden mode, a Markov chain over distance driven:

* ``drift`` -- slow ageing: ``Q = drift_std^2 I`` per ``step_km``;
* ``change`` -- a sudden change (load, tyres, HVAC setting): ``Q = change_std^2 I``.

The IMM filter (Blom & Bar-Shalom 1988) keeps one Gaussian per mode and the
mode probabilities ``mu``; per step of driving it mixes them, predicts each,
and per measurement updates each and re-weights the modes by their
likelihood.  The reported estimate is the moment-matched mixture.

*Per km driven.*  The process noise and the mode transitions advance with
distance, not with accepted updates: :meth:`ImmEstimator.advance` (an
optional member of the estimator protocol, called by ``OnlineModel`` with each
segment's distance).  ``d`` km are ``k = d / step_km`` steps: the random-walk
variances scale by ``k`` and the transition matrix is ``Pi^k`` (closed form for
two modes, any real ``k >= 0``).

*Anti wind-up.*  The random walk adds to each group's variance at most what
keeps it at ``var_cap`` times its prior variance (default 1: never less
certain than before any data).  A saturating process noise: ``P`` never
shrinks on :meth:`ImmEstimator.advance` (rescaling ``D P D`` instead would
shrink the covariances of a group at its cap).

*Observability.*  A group whose regressor is zero (gravity on a flat road:
``sin(grade) = 0``) gets no information; its correction then stays exactly
where it is (no cross-covariance builds up) and its variance at the cap.
:meth:`ImmEstimator.counters` reports each group's scale, standard deviation
and whether the data have informed it (``unobservable_groups``: its
conditional precision given the other groups, from the prior and the
information ``sum psi psi^T / r`` of every update so far, is below twice the
prior's -- the data alone said less about it than the prior), so summaries
say so instead of showing a drift.

Adding groups (e.g. drivetrain efficiency or regeneration once segments are
trace-integrated) is a change of the group table: a group is a column of
``T``; columns may overlap (an efficiency group loads every traction
sub-parameter), and a regressor split (traction / regeneration) only needs
:meth:`ImmEstimator.psi` to return the extra columns.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import blas

from gbe_filters.errors import EstimatorStateError, InputError
from gbe_filters.filters.protocol import (
    REJECT_REASONS,
    UpdateResult,
    as_regressor,
    floats,
    measurement,
    measurement_variance,
)

BASE_UNIT_W = 1000.0
"""The ``base`` link group's unit: its correction is in kW."""
STATE_VERSION = 3
"""2: link groups (version-1 states, without them, still load); 3: the ``warmup`` and ``taper`` link groups (a
version-2 state with a ``taper`` group, from a development version that learnt a scale there, is refused)."""
MODES = ("drift", "change")
DEFAULT_GROUPS: dict[str, tuple[str, ...]] = {
    "hvac": ("b_m1_1", "b_m1_2", "b_m1_3", "b_m1_4", "b_m1_5", "b_m1_6"),
    "rolling": ("b0_1", "b0_2", "b2_1", "b2_2"),
    "gravity": ("b0_3",),
    "aero": ("b0_4", "b0_5", "b0_6", "b1_1", "b1_2", "b1_3", "b2_3", "b2_4", "b2_5", "b3_1"),
}
"""Correction groups (Table III): group name -> the sub-parameters it scales."""

LINK_TERMS: dict[str, tuple[float, str]] = {
    "kinetic": (1.0, "scale"),
    "regen": (1.0, "scale"),
    "base": (BASE_UNIT_W, "kW"),
    "warmup": (1.0, "scale"),
    "taper": (1.0, "fraction"),
}
"""Link groups (trace-integrated segments, :mod:`gbe_filters.model.trace`): name -> (regressor unit, what the
correction is).  ``kinetic`` scales the traction intervals' kinetic energy
(inertia, drivetrain losses in acceleration), ``regen`` the energy of the regeneration intervals
(regeneration efficiency, friction braking), ``base`` adds a constant power in kW (auxiliaries beyond
the vehicle's nominal base power): a change of the constant device sub-parameter ``b_m1_1`` by
``1 kW * d_u`` per unit (its loading on theta), and over the time the device power was measured (where
the model's device terms are out of the regressor) its own regressor entry; ``warmup`` scales the cabin
warm-up of a device-law vehicle (:class:`~gbe_filters.model.device.WarmUp`; issue 22): its energy and the power
it is drawn at together, so that its duration stays the vehicle file's and the scale is linear in every segment's
warm-up energy (a scale on the energy alone would move the draw's end into segments the prior says are warm).
In the state only for a vehicle with a warm-up (:meth:`ImmEstimator.shared`).  ``taper`` adds ``c`` to the
fraction of the regeneration limit a state-of-charge taper leaves at its end (:mod:`gbe_filters.model.regen`;
issue 22; its regressor the energy's slope in that fraction where the tapered limit holds): the learnt model's
vehicle takes ``f + c`` within [0, 1].  In the state only for a vehicle with a taper."""
DEFAULT_LINK_GROUPS = ("kinetic", "regen", "base", "warmup", "taper")
DEFAULT_GROUP_PRIOR_STD = {"base": 0.3, "warmup": 0.3, "taper": 0.3}
"""Prior standard deviations that differ from ``prior_std``: the base power's, in kW (300 W), and the warm-up
capacity's, relative (30 %: a cabin's heat capacity over its heater's efficiency is known from a plant's
cabin model or a rough figure, 65-75 kJ/K in FASTSim's cars, not from the car at hand), and the taper's (30 %:
in fraction units: a battery's chargeable power near full charge moves with its temperature and age, and a
preset's taper is an envelope of logged regeneration, not a law)."""

DEFAULT_RESIDUAL_STD = 0.03
"""Prior relative s.d. of each sub-parameter's own deviation around the group-shaped correction."""

OBSERVED_INFO_RATIO = 2.0
"""A group counts as observable once its conditional precision (given the other state entries) is at least
this multiple of its prior precision: the data have told at least as much about it as the prior."""

_MIN_R_OVER_S = 1e-14
_daxpy = blas.daxpy
_dger = blas.dger


def _pos(name: str, x: Any, *, allow_zero: bool = False, upper: float = math.inf) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {x!r}") from None
    ok = (v >= 0.0 if allow_zero else v > 0.0) and v <= upper and math.isfinite(v)
    if not ok:
        raise InputError(
            f"{name} must be {'>= 0' if allow_zero else '> 0'}"
            f"{'' if upper == math.inf else f' and <= {upper:g}'}, got {x!r}"
        )
    return v


@dataclass(frozen=True, kw_only=True)
class ImmSettings:
    """Settings of the ``imm`` estimator (validated on construction).

    The random-walk sizes and transition probabilities are given per
    ``step_km`` of driving (the prototype's per-segment values with 500 m
    segments); :meth:`ImmCorrection.advance` converts any distance.

    Attributes
    ----------
    groups : mapping
        Group name -> sub-parameter names (default :data:`DEFAULT_GROUPS`).
    step_km : float
        Distance the per-step values below refer to (0.5 km).
    drift_std, change_std : float
        Relative random-walk standard deviation of each group per step in the
        drift and the change mode (1e-4 and 2e-2).
    p_enter_change, p_leave_change : float
        Transition probabilities per step drift -> change (0.02) and change ->
        drift (0.10), i.e. ``Pi = [[0.98, 0.02], [0.10, 0.90]]``; their sum must be <= 1.
    prior_std : float
        Prior standard deviation of each group's correction (0.10 = 10 %).
    var_cap : float
        Cap of each group's variance, a multiple (>= 1) of its prior variance (1).
    robust_dof : float or None
        Student-t degrees of freedom of the measurement noise in each mode
        (30; None: Gaussian): gross outliers (a first segment 80 % off) are
        down-weighted per mode, and one outlier does not switch the mode (see
        :meth:`ImmCorrection.update`).
    link_groups : sequence of str
        Link groups of :data:`LINK_TERMS` (default all five, ``warmup`` only
        where the vehicle has a cabin warm-up, ``taper`` only where its
        regeneration limit tapers with the state of charge; ``()``: the
        sub-parameter groups only).  They are learnt from trace-integrated
        segments (an extended regressor, :attr:`ImmEstimator.link_terms`) and
        stay at zero for mean-speed ones.
    group_prior_std : mapping
        Prior standard deviation per group where it differs from ``prior_std``
        (default :data:`DEFAULT_GROUP_PRIOR_STD`: the base power 0.3 kW).
    """

    groups: Mapping[str, Sequence[str]] = field(default_factory=lambda: dict(DEFAULT_GROUPS))
    step_km: float = 0.5
    drift_std: float = 1e-4
    change_std: float = 2e-2
    p_enter_change: float = 0.02
    p_leave_change: float = 0.10
    prior_std: float = 0.10
    var_cap: float = 1.0
    robust_dof: float | None = 30.0
    link_groups: Sequence[str] = DEFAULT_LINK_GROUPS
    group_prior_std: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_GROUP_PRIOR_STD))

    def __post_init__(self) -> None:
        g = self.groups
        if not isinstance(g, Mapping) or not g:
            raise InputError("groups must be a non-empty mapping name -> sub-parameter names")
        groups = {}
        for name, members in g.items():
            if not isinstance(name, str) or isinstance(members, str) or not members:
                raise InputError(f"group {name!r}: give a name and a non-empty list of sub-parameter names")
            groups[name] = tuple(str(m) for m in members)
        object.__setattr__(self, "groups", groups)
        object.__setattr__(self, "step_km", _pos("step_km", self.step_km))
        for k in ("drift_std", "change_std"):
            object.__setattr__(self, k, _pos(k, getattr(self, k), allow_zero=True))
        for k in ("p_enter_change", "p_leave_change"):
            object.__setattr__(self, k, _pos(k, getattr(self, k), upper=1.0))
        if self.p_enter_change + self.p_leave_change > 1.0:
            raise InputError(
                "p_enter_change + p_leave_change must be <= 1 (a transition matrix with a real k-th power)"
            )
        object.__setattr__(self, "prior_std", _pos("prior_std", self.prior_std))
        vc = _pos("var_cap", self.var_cap)
        if vc < 1.0:
            raise InputError(f"var_cap must be >= 1 (a multiple of the prior variance), got {self.var_cap!r}")
        object.__setattr__(self, "var_cap", vc)
        if self.robust_dof is not None:
            object.__setattr__(self, "robust_dof", _pos("robust_dof", self.robust_dof))
        links = self.link_groups
        if isinstance(links, str) or not all(isinstance(x, str) for x in links):
            raise InputError("link_groups must be a list of link group names")
        links = tuple(links)
        bad = [x for x in links if x not in LINK_TERMS]
        if bad or len(set(links)) != len(links):
            raise InputError(
                f"link_groups: unknown or repeated {bad or links} (known: {', '.join(LINK_TERMS)})"
            )
        clash = set(links) & set(groups)
        if clash:
            raise InputError(f"link group(s) {', '.join(sorted(clash))} clash with sub-parameter group names")
        object.__setattr__(self, "link_groups", links)
        gp = self.group_prior_std
        if not isinstance(gp, Mapping):
            raise InputError("group_prior_std must be a mapping group name -> standard deviation")
        object.__setattr__(
            self, "group_prior_std", {str(k): _pos(f"group_prior_std[{k}]", v) for k, v in gp.items()}
        )

    @property
    def all_groups(self) -> tuple[str, ...]:
        """The sub-parameter groups, then the link groups (the order of the correction state)."""
        return (*self.groups, *self.link_groups)

    def prior_stds(self) -> np.ndarray:
        """Prior standard deviation of each of :attr:`all_groups`."""
        return np.array([self.group_prior_std.get(g, self.prior_std) for g in self.all_groups])

    def to_dict(self) -> dict[str, Any]:
        return {
            "groups": {k: list(v) for k, v in self.groups.items()},
            "step_km": self.step_km,
            "drift_std": self.drift_std,
            "change_std": self.change_std,
            "p_enter_change": self.p_enter_change,
            "p_leave_change": self.p_leave_change,
            "prior_std": self.prior_std,
            "var_cap": self.var_cap,
            "robust_dof": self.robust_dof,
            "link_groups": list(self.link_groups),
            "group_prior_std": dict(self.group_prior_std),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ImmSettings:
        return cls(**dict(d))


def group_loading(groups: Mapping[str, Sequence[str]], param_names: Sequence[str]) -> np.ndarray:
    """The loading matrix ``T`` (n x G): ``T[j, g] = 1`` where sub-parameter j belongs to group g."""
    index = {p: i for i, p in enumerate(param_names)}
    T = np.zeros((len(param_names), len(groups)))
    for gi, (name, members) in enumerate(groups.items()):
        for m in members:
            if m not in index:
                raise InputError(f"group {name!r}: unknown sub-parameter {m!r}")
            T[index[m], gi] = 1.0
    return T


def transition(p_enter: float, p_leave: float, steps: float) -> tuple[float, float, float, float]:
    """``Pi^k`` of the two-mode chain ``Pi = [[1-a, a], [b, 1-b]]`` for real ``k >= 0`` (a + b <= 1).

    With ``l = 1 - a - b`` (the second eigenvalue):
    ``Pi^k = 1/(a+b) [[b + a l^k, a (1 - l^k)], [b (1 - l^k), a + b l^k]]``.
    Returns (drift->drift, drift->change, change->drift, change->change).
    """
    a, b = p_enter, p_leave
    lk = (1.0 - a - b) ** steps
    s = a + b
    return (b + a * lk) / s, a * (1.0 - lk) / s, b * (1.0 - lk) / s, (a + b * lk) / s


class ImmCorrection:
    """The shared state: a two-mode IMM filter on the correction ``x = [c, delta]`` (see the module docstring).

    Parameters
    ----------
    n_groups : int
        G: the first G state entries are the group corrections ``c`` (random
        walk per mode, variance cap).
    settings : ImmSettings
    residual_cov : array (R, R), optional
        Prior covariance of R further, static entries: the sub-parameters' own
        relative deviations ``delta`` (None: none, the state is ``c`` only).

    Notes
    -----
    Numerics: the mode-conditioned means ``X`` (2, m) and covariances ``P``
    (2, m, m) are updated in place with BLAS level-1/2 calls (``daxpy``,
    ``dger``) on persistent views and buffers, both modes' products with the
    regressor in one call, so a mixing step plus an update is about twenty
    small calls and no allocation (the speed goal of
    ``benchmarks/bench_estimators.py``).  The rank-1 updates keep each ``P_j``
    symmetric to rounding (``dger`` forms ``u_i (a u_j)``); the reported
    covariances are symmetrised.  Every quantity an update depends on is
    checked before anything is written (a rejected update leaves the state
    untouched).
    """

    def __init__(
        self,
        n_groups: int,
        settings: ImmSettings,
        residual_cov: ArrayLike | None = None,
        prior_std: ArrayLike | None = None,
    ) -> None:
        G = int(n_groups)
        self.settings = settings
        self._G = G
        sd = (
            np.full(G, settings.prior_std)
            if prior_std is None
            else np.array(prior_std, dtype=float).reshape(-1)
        )
        if sd.shape != (G,) or not (np.isfinite(sd).all() and (sd > 0).all()):
            raise InputError(f"prior_std must be {G} positive numbers")
        pv = sd**2
        self._pv = pv
        R = np.zeros((0, 0)) if residual_cov is None else np.array(residual_cov, dtype=float)
        m = G + R.shape[0]
        P0 = np.zeros((m, m))
        P0[:G, :G] = np.diag(pv)
        P0[G:, G:] = R
        self._m = m
        self._cap = pv * settings.var_cap
        a = settings.p_enter_change
        self._set_state(np.zeros((2, m)), np.repeat(P0[None], 2, axis=0), [1.0 - a, a])
        self._kq = np.array([[settings.drift_std**2], [settings.change_std**2]])  # q_j per step, (2, 1)
        self._per_km = 1.0 / settings.step_km
        self._ab = (settings.p_enter_change, settings.p_leave_change)
        self._odometer_km = 0.0
        self.n_updates = 0
        self._info = np.zeros(
            (G, G)
        )  # the data's information on the groups, sum psi_g psi_h / r (observability)

    def _set_state(self, X: np.ndarray, P: np.ndarray, mu: list[float]) -> None:
        """Install mode means, covariances (C-contiguous, updated in place) and probabilities."""
        self._X = np.ascontiguousarray(X, dtype=float)  # mode-conditioned means (2, m)
        self._P = np.ascontiguousarray(P, dtype=float)  # mode-conditioned covariances (2, m, m)
        self._mu = [float(mu[0]), float(mu[1])]  # mode probabilities [drift, change]
        m = self._m
        # persistent views and work buffers of the in-place BLAS updates (no allocation per step)
        self._x0, self._x1 = self._X[0], self._X[1]
        self._p0f, self._p1f = self._P[0].reshape(-1), self._P[1].reshape(-1)
        self._Pt = (self._P[0].T, self._P[1].T)  # Fortran-order views for dger
        self._diag = self._P.reshape(2, -1)[:, :: m + 1][:, : self._G]  # the groups' variances
        self._U = np.empty((2, m))
        self._u0, self._u1 = self._U[0], self._U[1]
        self._d = np.empty(m)
        self._D = np.empty(m * m)
        self._room = np.empty((2, self._G))

    # -- combined estimate -------------------------------------------------------
    @property
    def n_groups(self) -> int:
        return self._G

    @property
    def n_state(self) -> int:
        """Length of the state: G group corrections plus the residual entries."""
        return self._m

    @property
    def mean(self) -> np.ndarray:
        """Combined estimate of the state: ``x = sum_j mu_j x_j``."""
        m0, m1 = self._mu
        return m0 * self._X[0] + m1 * self._X[1]

    @property
    def cov(self) -> np.ndarray:
        """Combined covariance: ``P = sum_j mu_j (P_j + (x_j - x)(x_j - x)^T)`` (moment matching)."""
        m0, m1 = self._mu
        d = self._X[1] - self._X[0]
        return m0 * self._P[0] + m1 * self._P[1] + (m0 * m1) * np.outer(d, d)

    @property
    def mode_probabilities(self) -> dict[str, float]:
        return dict(zip(MODES, self._mu))

    @property
    def odometer_km(self) -> float:
        """Distance the state has been advanced by (km)."""
        return self._odometer_km

    def predict(self, psi: np.ndarray) -> tuple[float, float]:
        """Mean and variance of ``psi^T x`` under the mixture (without forming the combined covariance)."""
        h = np.matmul(self._P, psi, out=self._U) @ psi  # psi^T P_j psi
        xp = self._X @ psi
        m0, m1 = self._mu
        h0, h1 = h.tolist()
        x0, x1 = xp.tolist()
        mean = m0 * x0 + m1 * x1
        return mean, m0 * h0 + m1 * h1 + m0 * m1 * (x1 - x0) ** 2

    # -- time update ---------------------------------------------------------------
    def advance_to(self, odometer_km: float) -> None:
        """Advance the state to ``odometer_km`` (no-op if it is there already: views share one state)."""
        d = odometer_km - self._odometer_km
        if d > 0.0:
            self._advance(d)
            self._odometer_km = odometer_km

    def _advance(self, distance_km: float) -> None:
        """IMM mixing and mode-matched prediction over ``distance_km`` (``k = d / step_km`` steps)."""
        k = distance_km * self._per_km
        p00, p01, p10, p11 = transition(*self._ab, k)  # Pi^k
        m0, m1 = self._mu
        c0 = p00 * m0 + p10 * m1  # predicted mode probabilities c_j = sum_i Pi_ij mu_i
        c1 = p01 * m0 + p11 * m1
        w10 = p10 * m1 / c0  # mixing weights mu_(i|j) = Pi_ij mu_i / c_j (w00 = 1 - w10, w01 = 1 - w11)
        w11 = p11 * m1 / c1
        x0, x1, p0, p1 = self._x0, self._x1, self._p0f, self._p1f
        d = np.subtract(x1, x0, out=self._d)
        D = np.subtract(p1, p0, out=self._D)
        P0, P1 = self._Pt
        # mixed initial conditions: x0_j = x_0 + w_1j d, P0_j = P_0 + w_1j (P_1 - P_0) + w_0j w_1j d d^T
        _daxpy(d, x0, a=w10)
        _daxpy(d, x1, a=w11 - 1.0)  # x_1 + (w_11 - 1) d = x_0 + w_11 d
        _daxpy(D, p0, a=w10)
        _daxpy(D, p1, a=w11 - 1.0)
        _dger((1.0 - w10) * w10, d, d, a=P0, overwrite_a=1)
        _dger((1.0 - w11) * w11, d, d, a=P1, overwrite_a=1)
        # mode-matched prediction: random walk of the group corrections, P_j[:G, :G] += k q_j I, each variance
        # capped (anti wind-up): the walk adds at most what keeps P_gg <= cap_g (never shrinks P)
        diag, room = self._diag, self._room
        np.subtract(self._cap, diag, out=room)
        np.maximum(room, 0.0, out=room)
        np.minimum(room, self._kq * k, out=room)
        diag += room
        self._mu = [c0, c1]

    # -- measurement update ------------------------------------------------------------
    def update(self, psi: np.ndarray, y: float, r: float) -> tuple[float, float] | str:
        """One scalar measurement ``y = psi^T x + v``, ``v ~ N(0, r)`` (or Student-t), in every mode.

        With ``robust_dof`` the measurement noise is Student-t per mode: the
        mode likelihood is the t density and the update uses ``r / w_j``,
        ``w_j = min(1, (nu + 1) / (nu + e_j^2 / S_j))`` (an outlier under the
        drift mode is not one under the change mode, whose ``S_j`` is larger).
        Returns (innovation of the combined estimate, its predicted variance)
        or a rejection reason (state untouched).
        """
        U = np.matmul(self._P, psi, out=self._U)  # P_j psi, both modes (2, m)
        h0, h1 = (U @ psi).tolist()  # psi^T P_j psi
        x0, x1 = (self._X @ psi).tolist()
        e0, e1 = y - x0, y - x1  # innovations e_j = y - psi^T x_j
        s0, s1 = h0 + r, h1 + r  # innovation variances S_j = psi^T P_j psi + r
        if not (math.isfinite(s0) and math.isfinite(s1) and math.isfinite(e0) and math.isfinite(e1)):
            return "nonfinite_input"
        if not (r / s0 > _MIN_R_OVER_S and r / s1 > _MIN_R_OVER_S):
            return "ill_conditioned"
        m0, m1 = self._mu
        e_comb = m0 * e0 + m1 * e1
        var_comb = m0 * (s0 + (e0 - e_comb) ** 2) + m1 * (s1 + (e1 - e_comb) ** 2)
        dof = self.settings.robust_dof
        t0, t1 = e0 * e0 / s0, e1 * e1 / s1
        if dof is None:  # mode likelihoods N(e_j; 0, S_j): log l_j = -1/2 (log S_j + e_j^2 / S_j)
            l0 = -0.5 * (math.log(s0) + t0)
            l1 = -0.5 * (math.log(s1) + t1)
            sw0, sw1 = s0, s1
        else:  # Student-t: log l_j = -1/2 log S_j - (nu + 1)/2 log(1 + e_j^2 / (nu S_j))
            l0 = -0.5 * math.log(s0) - 0.5 * (dof + 1.0) * math.log1p(t0 / dof)
            l1 = -0.5 * math.log(s1) - 0.5 * (dof + 1.0) * math.log1p(t1 / dof)
            sw0 = h0 + r * max(1.0, (dof + t0) / (dof + 1.0))  # S_j with the weighted noise r / w_j
            sw1 = h1 + r * max(1.0, (dof + t1) / (dof + 1.0))
        lm = max(l0, l1)
        a0 = m0 * math.exp(l0 - lm)  # mu_j ~ c_j l_j
        a1 = m1 * math.exp(l1 - lm)
        tot = a0 + a1
        if not (tot > 0.0 and math.isfinite(tot)):
            return "nonfinite_state"
        # x_j += K_j e_j and P_j -= K_j psi^T P_j = u_j u_j^T / S_j, gain K_j = u_j / S_j, u_j = P_j psi
        u0, u1 = self._u0, self._u1
        _daxpy(u0, self._x0, a=e0 / sw0)
        _daxpy(u1, self._x1, a=e1 / sw1)
        P0, P1 = self._Pt
        _dger(-1.0 / sw0, u0, u0, a=P0, overwrite_a=1)
        _dger(-1.0 / sw1, u1, u1, a=P1, overwrite_a=1)
        self._mu = [a0 / tot, a1 / tot]
        g = psi[: self._G]
        _dger(1.0 / r, g, g, a=self._info.T, overwrite_a=1)
        self.n_updates += 1
        return e_comb, var_comb

    # -- reporting -----------------------------------------------------------------------
    def group_report(self, names: Sequence[str]) -> dict[str, Any]:
        """Per group: scale ``1 + c`` (an added power ``c`` kW in W, an added fraction ``c``), standard deviation,
        whether the data informed it; mode probabilities."""
        x, Pc = self.mean, self.cov
        var = np.diag(Pc)[: self._G]
        # conditional precision of each group given the others under prior + all data seen (the process noise
        # left out: it forgets, but says nothing about whether the data could tell the group apart)
        lam_all = 0.5 * (self._info + self._info.T) + np.diag(1.0 / self._pv)
        try:
            lam = 1.0 / np.diag(np.linalg.inv(lam_all))
        except np.linalg.LinAlgError:
            lam = 1.0 / self._pv
        informed = lam * self._pv >= OBSERVED_INFO_RATIO
        groups = {}
        for i, n in enumerate(names):
            unit, what = LINK_TERMS.get(n, (1.0, "scale"))
            sd = math.sqrt(max(float(var[i]), 0.0))
            if what == "scale":
                groups[n] = {"scale": 1.0 + float(x[i]), "std": sd, "observable": bool(informed[i])}
            elif what == "fraction":  # an added fraction (the taper's end fraction)
                groups[n] = {"added_fraction": float(x[i]), "std": sd, "observable": bool(informed[i])}
            else:  # an added power (kW state): report it in W
                groups[n] = {
                    "added_w": float(x[i]) * unit,
                    "std_w": sd * unit,
                    "observable": bool(informed[i]),
                }
        return {
            "groups": groups,
            "unobservable_groups": [n for i, n in enumerate(names) if not informed[i]],
            "mode_probabilities": self.mode_probabilities,
            "odometer_km": self._odometer_km,
            "at_cap": [n for i, n in enumerate(names) if var[i] >= self._cap[i] * (1.0 - 1e-9)],
        }

    # -- save / restore ------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "settings": self.settings.to_dict(),
            "n_groups": self._G,
            "n_state": self._m,
            "prior_std": np.sqrt(self._pv).tolist(),
            "x": self._X.tolist(),
            "P": self._P.tolist(),
            "mu": list(self._mu),
            "odometer_km": self._odometer_km,
            "n_updates": self.n_updates,
            "info": self._info.tolist(),
        }

    @classmethod
    def from_state_dict(cls, d: Mapping[str, Any]) -> ImmCorrection:
        G, m = int(d["n_groups"]), int(d["n_state"])
        if not 1 <= G <= m:
            raise ValueError(f"{G} groups in a state of length {m}")
        settings = {
            "link_groups": (),
            "group_prior_std": {},
            **d["settings"],
        }  # a version-1 state had neither
        obj = cls(G, ImmSettings.from_dict(settings), np.eye(m - G), d.get("prior_std"))
        X = np.array(d["x"], dtype=float)
        P = np.array(d["P"], dtype=float)
        mu = [float(x) for x in d["mu"]]
        if X.shape != (2, m) or P.shape != (2, m, m) or len(mu) != 2:
            raise ValueError(f"array shapes do not match a state of length {m} and 2 modes")
        if not (
            np.isfinite(X).all() and np.isfinite(P).all() and all(math.isfinite(v) and v >= 0 for v in mu)
        ):
            raise ValueError("NaN/inf or negative mode probability")
        if not np.allclose(P, np.swapaxes(P, 1, 2), rtol=1e-9, atol=1e-12 * float(np.abs(P).max() or 1.0)):
            raise ValueError("covariances are not symmetric")
        obj._set_state(X, P, mu)
        obj._odometer_km = float(d["odometer_km"])
        obj.n_updates = int(d["n_updates"])
        if "info" in d:  # (a version-1 state has none: observability restarts)
            info = np.array(d["info"], dtype=float)
            if info.shape != (G, G) or not np.isfinite(info).all():
                raise ValueError("group information matrix has the wrong shape or NaN/inf")
            obj._info = np.ascontiguousarray(info)
        return obj


class ImmEstimator:
    """One wind regime's view of an :class:`ImmCorrection`: the estimator protocol on 21 sub-parameters.

    Parameters
    ----------
    theta0 : array (n,)
        The regime's offline sub-parameters.
    loading : array (n, m)
        Relative loading of the state ``x = [c, delta]``: ``theta = theta0 * (1 + loading @ x)``;
        its first G columns are the group loading ``T`` (:func:`group_loading`), the
        others select the sub-parameters with a residual ``delta``.
    core : ImmCorrection
        The correction state (shared with the other regime's view, or its own).
    group_names : sequence of str
        Names of the G groups (reports).
    regime : str
        Wind regime served (reports and state).

    Notes
    -----
    ``theta = theta0 + L x`` and ``P = L P_x L^T`` with ``L = diag(theta0) loading``;
    the regressor of the state is ``psi = L^T phi``.  :meth:`advance` moves this view's odometer; the shared state
    advances to the furthest odometer of its views, so both regimes' views
    being told of the same segment advance it once.
    """

    kind: ClassVar[str] = "imm"
    noise_model: ClassVar[str] = "adaptive"
    """The segment noise model it is meant for (``OnlineConfig(noise_model="auto")``)."""

    def __init__(
        self,
        theta0: ArrayLike,
        loading: ArrayLike,
        core: ImmCorrection,
        group_names: Sequence[str],
        regime: str = "main",
        link_terms: Sequence[str] = (),
        unit_distance_m: float | None = None,
    ) -> None:
        th = np.array(theta0, dtype=float)
        T = np.array(loading, dtype=float)
        if th.ndim != 1 or not np.isfinite(th).all():
            raise InputError("theta0 must be a finite 1-D array")
        n = th.shape[0]
        if T.shape != (n, core.n_state) or not np.isfinite(T).all():
            raise InputError(f"loading must have shape ({n}, {core.n_state}), got {T.shape}")
        if len(group_names) != core.n_groups:
            raise InputError("one name per group")
        links = tuple(str(x) for x in link_terms)
        names = tuple(str(g) for g in group_names)
        if any(x not in LINK_TERMS for x in links) or names[len(names) - len(links) :] != links:
            raise InputError("link terms must be known link groups and the last groups of the state")
        self._n = n
        self._shape = (n,)
        self._theta0 = th
        self._T = T
        self._A = th[:, None] * T  # L: psi = phi @ L, theta = theta0 + L x
        m = core.n_state
        g0 = core.n_groups - len(links)
        self._unit_distance_m = None
        if "base" in links:  # the base power moves b_m1_1 (the device law's constant, W * d_u) absolutely
            if unit_distance_m is None or not (
                float(unit_distance_m) > 0 and math.isfinite(float(unit_distance_m))
            ):
                raise InputError("the base link group needs the model's unit distance")
            self._unit_distance_m = float(unit_distance_m)
            self._A[0, g0 + links.index("base")] = BASE_UNIT_W * self._unit_distance_m
        # phi @ B = [psi, phi^T theta0]; an extended regressor's link entries (rows n..) are their corrections'
        # regressors (times the unit)
        B = np.zeros((n + len(links), m + 1))
        B[:n, :m] = self._A
        B[:n, m] = th
        for i, name in enumerate(links):
            B[n + i, g0 + i] = LINK_TERMS[name][0]
        self._B_ext = B
        self._B = np.ascontiguousarray(B[:n])
        self._links = links
        self._shape_ext = (n + len(links),)
        self._G = m  # length of psi
        self._core = core
        self._names = names
        self.regime = str(regime)
        self._odometer_km = core.odometer_km
        self.n_updates = 0
        self.rejected_by: dict[str, int] = dict.fromkeys(REJECT_REASONS, 0)

    # -- construction ------------------------------------------------------------------
    @classmethod
    def shared(
        cls,
        model: Any,
        settings: ImmSettings | None = None,
        regimes: Sequence[str] | None = None,
        residual_std: float | None = DEFAULT_RESIDUAL_STD,
    ) -> dict[str, ImmEstimator]:
        """One view per regime of ``model`` on one shared correction state.

        ``residual_std``: prior relative standard deviation of each
        sub-parameter's own deviation ``delta`` (shared by the regimes; its prior
        covariance is ``residual_std^2 I`` plus the main regime's offline fit
        covariance in relative units); None or 0: group corrections only.
        """
        from gbe_filters.model.greybox import PARAM_NAMES, REGIMES

        s = settings or ImmSettings()
        idle = {"warmup": not _has_warmup(model), "taper": not _has_taper(model)}
        if any(idle.get(x, False) for x in s.link_groups):  # nothing to learn: not in the state
            s = replace(s, link_groups=tuple(x for x in s.link_groups if not idle.get(x, False)))
        regimes = tuple(regimes or REGIMES)
        for r in regimes:
            if r not in model.theta:
                raise InputError(f"unknown regime {r!r}")
        T = group_loading(s.groups, PARAM_NAMES)
        n = T.shape[0]
        T = np.hstack([T, np.zeros((n, len(s.link_groups)))])  # link groups: no loading on theta
        R = None
        if residual_std:
            rel = _pos("residual_std", residual_std)
            ref = "main" if "main" in model.theta else regimes[0]
            th = np.asarray(model.theta[ref], dtype=float)
            inv = np.where(th != 0.0, 1.0 / np.where(th != 0.0, th, 1.0), 0.0)
            C = np.asarray(model.cov[ref], dtype=float) * np.outer(inv, inv)
            R = 0.5 * (C + C.T) + rel**2 * np.eye(n)
            T = np.hstack([T, np.eye(n)])
        core = ImmCorrection(len(s.all_groups), s, R, s.prior_stds())
        names = s.all_groups
        return {
            r: cls(
                np.asarray(model.theta[r], dtype=float),
                T,
                core,
                names,
                r,
                s.link_groups,
                float(model.unit_distance_m),
            )
            for r in regimes
        }

    @classmethod
    def from_model(
        cls,
        model: Any,
        regime: str = "main",
        settings: ImmSettings | None = None,
        residual_std: float | None = DEFAULT_RESIDUAL_STD,
    ) -> ImmEstimator:
        """A view of one regime on a correction state of its own (not shared)."""
        return cls.shared(model, settings, (regime,), residual_std)[regime]

    # -- protocol -----------------------------------------------------------------------
    @property
    def n_params(self) -> int:
        return self._n

    @property
    def core(self) -> ImmCorrection:
        """The correction state (shared between the views of one OnlineModel)."""
        return self._core

    @property
    def group_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def link_terms(self) -> tuple[str, ...]:
        """Link groups learnt from an extended regressor (optional protocol member).

        ``update``/``predict`` accept ``phi`` of ``n_params`` entries (the
        protocol's) or of ``n_params + len(link_terms)``: the traction
        intervals' sub-parameter regressor followed by, per link term, the
        kinetic energy of the traction intervals (``kinetic``, J), the energy of
        the regeneration intervals at the prior (``regen``, J), the time the
        device power was measured (``base``, s), the cabin warm-up energy
        (``warmup``, J) and the energy's slope in the SOC taper's end fraction
        (``taper``, J per unit fraction) -- what
        :class:`~gbe_filters.filters.online.OnlineModel` builds from a trace-integrated
        segment: ``E = phi^T theta + known + kinetic c_k + regen c_r +
        t_measured * 1 kW * c_b + warmup c_w + taper c_f`` (and ``theta``'s ``b_m1_1`` carries ``c_b``
        where the device terms are in ``phi``; the kinetic, regeneration and warm-up
        energies are part of the known energy, the corrections scale them; ``c_f`` is added to the fraction).
        """
        return self._links

    @property
    def link_corrections(self) -> dict[str, float]:
        """The learnt link corrections, in the terms of :attr:`GreyBoxModel.link <gbe_filters.model.greybox.GreyBoxModel>`:
        ``kinetic_scale``, ``regen_scale`` (1 + c) and ``base_w`` (c_b in W; it is also in :attr:`theta`'s
        ``b_m1_1``) for the link terms learnt; ``warmup_scale`` (1 + c, the cabin warm-up's) and
        ``taper_fraction`` (c, added to the SOC taper's end fraction), which
        :meth:`~gbe_filters.filters.online.OnlineModel.current_model` puts into the vehicle."""
        c = self._core.mean
        g0 = self._core.n_groups - len(self._links)
        out = {}
        for i, n in enumerate(self._links):
            x = float(c[g0 + i])
            if n == "base":
                out["base_w"] = x * BASE_UNIT_W
            elif LINK_TERMS[n][1] == "fraction":
                out[f"{n}_fraction"] = x
            else:
                out[f"{n}_scale"] = 1.0 + x
        return out

    @property
    def correction(self) -> np.ndarray:
        """The group corrections ``c`` (combined estimate, a copy)."""
        return self._core.mean[: self._core.n_groups]

    @property
    def theta(self) -> np.ndarray:
        """``theta0 * (1 + loading @ x)`` (a copy; the base link group moves ``b_m1_1`` absolutely)."""
        return self._theta0 + self._A @ self._core.mean

    @property
    def P(self) -> np.ndarray:
        """``L P_x L^T`` with ``L = diag(theta0) loading`` (a copy, symmetrised)."""
        A = self._A
        M = A @ self._core.cov @ A.T
        return 0.5 * (M + M.T)

    @property
    def theta_ref(self) -> np.ndarray:
        """The offline sub-parameters the correction scales (a copy)."""
        return self._theta0.copy()

    def _matrix(self, width: int) -> np.ndarray:
        if width == self._n:
            return self._B
        if width == self._shape_ext[0] and self._links:
            return self._B_ext
        extra = (
            f" or {self._shape_ext[0]} (with the link terms {', '.join(self._links)})" if self._links else ""
        )
        raise InputError(f"phi must have last dimension {self._n}{extra}, got {width}")

    def psi(self, phi: np.ndarray) -> np.ndarray:
        """Regressor of the state: ``psi_g = sum_j phi_j theta0_j T[j, g]`` for a group, ``phi_j theta0_j`` for a residual."""
        ph = np.asarray(phi, dtype=float)
        return ph @ self._matrix(ph.shape[-1])[:, : self._G]

    def predict(self, phi: ArrayLike) -> tuple[Any, Any]:
        """Mean ``phi^T theta`` and variance ``psi^T P_c psi`` for one (n,) or many (..., n) regressors (or extended)."""
        ph = floats(phi, "phi")
        fa = ph @ self._matrix(ph.shape[-1] if ph.ndim else 0)
        G = self._G
        if ph.ndim == 1:
            mean, var = self._core.predict(fa[:G])
            return float(fa[G]) + mean, var
        psi = fa[..., :G]
        core = self._core
        return fa[..., G] + psi @ core.mean, np.einsum("...i,ij,...j->...", psi, core.cov, psi)

    def predict_mean(self, phi: np.ndarray) -> float:
        """``phi^T theta`` for one regressor (no checks)."""
        fa = phi @ (self._B if phi.shape[0] == self._n else self._B_ext)
        m0, m1 = self._core._mu
        x0, x1 = (self._core._X @ fa[: self._G]).tolist()
        return float(fa[self._G]) + m0 * x0 + m1 * x1

    def advance(self, distance_km: float) -> None:
        """The vehicle drove ``distance_km`` more (protocol's optional ``advance``): process noise and mode mixing.

        The shared state advances to this view's odometer (a no-op when the
        other regime's view already took it there).
        """
        d = float(distance_km)
        if not (d >= 0.0 and math.isfinite(d)):
            raise InputError(f"distance_km must be finite and >= 0, got {distance_km!r}")
        self._odometer_km += d
        self._core.advance_to(self._odometer_km)

    def update(self, phi: ArrayLike, y: float, noise_var: float | None = None) -> UpdateResult:
        """Absorb ``y = phi^T theta0 + psi^T c + v`` (``v ~ N(0, noise_var)``) in both modes."""
        if self._links and np.shape(phi) == self._shape_ext:
            ph, B = as_regressor(phi, self._shape_ext), self._B_ext
        else:
            ph, B = as_regressor(phi, self._shape), self._B
        r = measurement_variance(noise_var)
        if isinstance(r, str):  # narrows (``type(x) is str`` does not for mypy)
            return self._reject(r)
        fa = ph @ B  # [psi, phi^T theta0]
        G = self._G
        yr = measurement(y) - float(fa[G])  # what the correction must explain: y - phi^T theta0
        if not math.isfinite(yr):
            return self._reject("nonfinite_input")
        out = self._core.update(fa[:G], yr, r)
        if isinstance(out, str):  # narrows (``type(x) is str`` does not for mypy)
            return self._reject(out)
        self.n_updates += 1
        return UpdateResult(True, out[0], out[1], False, 0, False, None)

    def _reject(self, reason: str) -> UpdateResult:
        self.rejected_by[reason] = self.rejected_by.get(reason, 0) + 1
        return UpdateResult(False, math.nan, math.nan, False, 0, False, reason)

    # -- reporting ------------------------------------------------------------------------
    @property
    def n_rejected(self) -> int:
        return sum(self.rejected_by.values())

    def counters(self) -> dict[str, Any]:
        """Update counts of this view plus the shared state's group report (scales, observability, modes)."""
        return {
            "n_updates": self.n_updates,
            "n_rejected": self.n_rejected,
            "rejected_by": dict(self.rejected_by),
            "n_saturated": 0,
            "n_bounded": 0,
            **self._core.group_report(self._names),
        }

    # -- save / restore ---------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Complete state (this view and the correction state it uses), JSON-serialisable, exact."""
        return {
            "kind": self.kind,
            "version": STATE_VERSION,
            "regime": self.regime,
            "theta0": self._theta0.tolist(),
            "loading": self._T.tolist(),
            "group_names": list(self._names),
            "link_terms": list(self._links),
            "unit_distance_m": self._unit_distance_m,
            "odometer_km": self._odometer_km,
            "n_updates": self.n_updates,
            "rejected_by": dict(self.rejected_by),
            "core": self._core.state_dict(),
        }

    @classmethod
    def from_state_dict(cls, d: Any, core: ImmCorrection | None = None) -> ImmEstimator:
        """Restore a view saved by :meth:`state_dict` (on its own correction state, or on ``core``)."""
        if not isinstance(d, dict) or d.get("kind") != cls.kind:
            raise EstimatorStateError("not an imm estimator state")
        if d.get("version") not in (1, 2, STATE_VERSION):
            raise EstimatorStateError(f"unknown imm estimator state version {d.get('version')!r}")
        if d.get("version") != STATE_VERSION and "taper" in (d.get("link_terms") or ()):
            raise EstimatorStateError("its taper link group is from before the group learnt a fraction")
        try:
            if core is None:
                core = ImmCorrection.from_state_dict(d["core"])
            obj = cls(
                d["theta0"],
                d["loading"],
                core,
                d["group_names"],
                d["regime"],
                d.get("link_terms", ()),
                d.get("unit_distance_m"),
            )
            obj._odometer_km = float(d["odometer_km"])
            if not math.isfinite(obj._odometer_km):
                raise ValueError("odometer is not finite")
            obj.n_updates = int(d["n_updates"])
            obj.rejected_by.update({str(k): int(v) for k, v in d["rejected_by"].items()})
        except EstimatorStateError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError, InputError) as exc:
            raise EstimatorStateError(
                f"malformed imm estimator state ({type(exc).__name__}: {exc})"
            ) from None
        return obj

    @classmethod
    def from_state_dicts(cls, states: Mapping[str, Any]) -> dict[str, ImmEstimator]:
        """Restore several views; views saved from one shared state share one again."""
        out: dict[str, ImmEstimator] = {}
        cores: list[tuple[Any, ImmCorrection]] = []  # (saved state, restored state)
        for r, d in states.items():
            saved = d.get("core") if isinstance(d, dict) else None
            core = next((c for s, c in cores if s == saved), None)
            out[r] = cls.from_state_dict(d, core)
            if core is None:
                cores.append((saved, out[r].core))
        return out

    def __repr__(self) -> str:
        mu = self._core._mu
        return (
            f"ImmEstimator(regime={self.regime!r}, groups={len(self._names)}, updates={self.n_updates}, "
            f"p_change={mu[1]:.3g})"
        )


def _has_warmup(model: Any) -> bool:
    """Whether ``model``'s vehicle draws a cabin warm-up (a device law and a capacity above 0)."""
    veh = getattr(model, "vehicle", None)
    warm = getattr(veh, "warmup", None)
    return getattr(veh, "device", None) is not None and float(getattr(warm, "capacity_j_per_k", 0.0)) > 0.0


def _has_taper(model: Any) -> bool:
    """Whether ``model``'s regeneration link tapers with the state of charge (a finite limit and a taper)."""
    regen = getattr(model, "regen", None)
    return getattr(regen, "soc_taper_pct", None) is not None and not getattr(regen, "lossless", True)
