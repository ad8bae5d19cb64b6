"""The grey-box energy model, paper Section III (eq 9, 10, 12; Table III).

For a given speed x = v and environment (T, m, grade th, wind w) the unit-distance
energy is (eq 10)::

    E = b_-1 / x + b_0 + b_1 x + b_2 x^2 + b_3 (x + w)^3

with the coefficients linear in 21 sub-parameters (eq 12)::

    b_-1 = b_-11 + b_-12 T + ... + b_-16 T^5
    b_0  = m (b_01 + b_02 T + b_03 sin th) + b_04 + b_05 w + b_06 w^2
    b_1  = b_11 + b_12 w + b_13 w^2
    b_2  = m (b_21 + b_22 T) + b_23 + b_24 w + b_25 w^2
    b_3  = b_31

So E = phi(v, env)^T theta with the regressor of :func:`regressor`.  The
online estimators update theta through it.

Two wind regimes (Section III): the *main* regime w >= -10 m/s uses b_3 = 0
(the paper's second surrogate, built on physics); the *tail* regime
w < -10 m/s keeps the cubic term.  Each regime has its own theta vector of the
same 21 names (in the main regime b_31 is structurally zero and never
excited).  The hysteresis band [-12, -10] is handled in training
(:mod:`gbe_filters.fit.training`), so the two surrogates agree at the switch.
"""

from __future__ import annotations

import copy
import dataclasses
import os
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import InputError
from gbe_filters.model import modelfile
from gbe_filters.model.inputs import check_environment
from gbe_filters.model.parameters import (
    AIR_COLUMNS,
    DEFAULT_LINK,
    LINK_BASE_RANGE_W,
    LINK_SCALE_RANGE,
    N_DEVICE,
    N_PARAMS,
    PARAM_NAMES,
    REGIMES,
    TAIL_BASES,
    WIND_SWITCH_MS,
    check_link,
    range_tol,
)
from gbe_filters.model.physics import UNIT_DISTANCE_M, air_density_ratio
from gbe_filters.model.regen import LOSSLESS, RegenLimits
from gbe_filters.model.vehicle import PAPER, RANGE_KEYS, Vehicle

__all__ = [
    "GreyBoxModel",
    "beta_design",
    "is_tail",
    "regressor",
    "speed_basis",
    "tail_term",
    # the parameters' names and bounds (defined in :mod:`gbe_filters.model.parameters`)
    "DEFAULT_LINK",
    "LINK_BASE_RANGE_W",
    "LINK_SCALE_RANGE",
    "N_DEVICE",
    "N_PARAMS",
    "PARAM_NAMES",
    "REGIMES",
    "TAIL_BASES",
    "WIND_SWITCH_MS",
    "check_link",
]


def beta_design(
    temperature: ArrayLike,
    mass: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    air_density_law: str = "constant",
) -> np.ndarray:
    """Matrix A(env) with ``[b_-1, b_0, b_1, b_2, b_3] = A(env) @ theta``, eq (12).

    Returns an array of shape ``env_shape + (5, 21)``.  ``air_density_law``: the vehicle's
    (:attr:`~gbe_filters.model.vehicle.Vehicle.air_density_law`); ``"ideal-gas"`` multiplies the
    aerodynamic columns (:data:`~gbe_filters.model.parameters.AIR_COLUMNS`) by rho(T) / rho(15 C).
    """
    t = np.asarray(temperature, dtype=float)
    m = np.asarray(mass, dtype=float)
    s = np.sin(np.deg2rad(np.asarray(grade_deg, dtype=float)))
    w = np.asarray(wind, dtype=float)
    shape = np.broadcast_shapes(t.shape, m.shape, s.shape, w.shape)
    t, m, s, w = (np.broadcast_to(a, shape) for a in (t, m, s, w))
    a = np.zeros(shape + (5, N_PARAMS))
    one = np.ones(shape)
    for i in range(6):  # b_-1 = sum b_-1i T^(i-1)
        a[..., 0, i] = t**i
    a[..., 1, 6:12] = np.stack([m, m * t, m * s, one, w, w * w], axis=-1)  # b_0
    a[..., 2, 12:15] = np.stack([one, w, w * w], axis=-1)  # b_1
    a[..., 3, 15:20] = np.stack([m, m * t, one, w, w * w], axis=-1)  # b_2
    a[..., 4, 20] = 1.0  # b_3
    if air_density_law != "constant":  # our extension: the drag's sub-parameters at the reference air
        a[..., list(AIR_COLUMNS)] *= air_density_ratio(t, air_density_law)[..., None, None]
    return a


def tail_term(relative_speed: ArrayLike, tail_basis: str = "cubic") -> np.ndarray:
    """The tail regime's extra term g(v_r).

    ``"cubic"`` is the paper's (x + w)^3 (eq 10).  ``"signed-square"`` is
    ``v_r |v_r|``, the drag law itself (eq 3 with the physical sign): with it the
    tail surrogate is exact up to cos(th) = 1 -- our option beside the paper's.
    """
    vr = np.asarray(relative_speed, dtype=float)
    if tail_basis == "cubic":
        return vr**3
    if tail_basis == "signed-square":
        return vr * np.abs(vr)
    raise InputError(f"unknown tail basis {tail_basis!r} (use one of {TAIL_BASES})")


def speed_basis(speed: ArrayLike, wind: ArrayLike, tail: ArrayLike, tail_basis: str = "cubic") -> np.ndarray:
    """f(x, w) = [1/x, 1, x, x^2, g(x+w)] of eq (10); g is 0 outside the tail regime."""
    v = np.asarray(speed, dtype=float)
    w = np.asarray(wind, dtype=float)
    tl = np.asarray(tail, dtype=bool)
    shape = np.broadcast_shapes(v.shape, w.shape, tl.shape)
    v, w, tl = (np.broadcast_to(a, shape) for a in (v, w, tl))
    g = np.where(tl, tail_term(v + w, tail_basis), 0.0)
    return np.stack([1.0 / v, np.ones(shape), v, v * v, g], axis=-1)


def is_tail(wind: ArrayLike, switch: float = WIND_SWITCH_MS) -> np.ndarray:
    """True where the tail (cubic) surrogate applies, i.e. w < switch."""
    return np.asarray(wind, dtype=float) < switch


def regressor(
    speed: ArrayLike,
    temperature: ArrayLike,
    mass: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    switch: float = WIND_SWITCH_MS,
    tail_basis: str = "cubic",
    air_density_law: str = "constant",
) -> np.ndarray:
    """phi(v, env) with E_unit = phi^T theta (eq 10 with eq 12 substituted).

    No validation (see :meth:`GreyBoxModel.regressor` for the checked form).
    Shape ``broadcast_shape + (21,)``.  The last entry, (v+w)^3, is zero in the
    main regime.  ``air_density_law``: as :func:`beta_design`.
    """
    tail = is_tail(wind, switch)
    f = speed_basis(speed, wind, tail, tail_basis)  # (..., 5)
    a = beta_design(temperature, mass, grade_deg, wind, air_density_law)  # (..., 5, 21)
    return np.einsum("...k,...kp->...p", f, a)


def _parameters(
    theta: Mapping[str, ArrayLike], cov: Mapping[str, ArrayLike]
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """theta and covariance of both regimes, checked: 21 finite numbers, a finite symmetric 21 x 21 matrix with
    no negative variance (raises InputError naming what is wrong; a model file's load checks more)."""
    raw = {}
    for r in REGIMES:
        try:
            raw[r] = (theta[r], cov[r])
        except (KeyError, IndexError, TypeError):
            raise InputError(
                f"theta and cov must map both regimes {REGIMES} to their values (missing {r!r})"
            ) from None
    th, cv = {}, {}
    for r, (raw_t, raw_c) in raw.items():
        try:
            t = np.array(raw_t, dtype=float)
            c = np.array(raw_c, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"regime {r!r}: theta and cov must be numbers") from None
        if t.size != N_PARAMS or c.size != N_PARAMS * N_PARAMS:
            raise InputError(
                f"regime {r!r}: theta must be {N_PARAMS} numbers and cov {N_PARAMS}x{N_PARAMS} "
                f"(got {t.size} and shape {c.shape})"
            )
        t, c = t.reshape(N_PARAMS), c.reshape(N_PARAMS, N_PARAMS)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(c))):
            raise InputError(f"regime {r!r}: NaN or inf in theta or cov")
        big = float(np.abs(c).max()) if c.size else 0.0
        if not np.allclose(c, c.T, rtol=1e-8, atol=1e-12 * big):
            raise InputError(f"regime {r!r}: cov is not symmetric")
        if np.any(np.diag(c) < -1e-12 * big):  # a rounding's -1e-20 next to variances of 1 is none
            raise InputError(f"regime {r!r}: cov has a negative variance")
        th[r], cv[r] = t, c
    return th, cv


class GreyBoxModel:
    """A fitted grey-box model: theta and its covariance for each wind regime.

    Parameters
    ----------
    theta : dict
        Regime name (``"main"``, ``"tail"``) -> sub-parameter vector (21,).
    cov : dict
        Regime name -> covariance (21, 21) of theta (from the offline fit).
    unit_distance_m : float
        Distance d_u the energy refers to (500 m in the paper).
    wind_switch_ms : float
        Winds below this use the tail regime.
    hysteresis_ms : tuple of float
        Band in which tail-regime training data was blended with the main model.
    metadata : dict
        Training settings and provenance (kept in the model file).
    tail_basis : {"cubic", "signed-square"}
        The tail regime's extra term (see :func:`tail_term`); the paper's cubic by default.
    vehicle : Vehicle, optional
        The vehicle the model describes (default: the paper's, :data:`gbe_filters.model.vehicle.PAPER`).
    ranges : dict, optional
        Validity ranges name -> (lo, hi) for ``temperature_c``, ``mass_kg``,
        ``grade_deg``, ``wind_ms``, ``speed_ms`` (default: the vehicle's).
    plant : str
        What the training data came from: ``"physics"`` (the battery-side
        baseline, :mod:`gbe_filters.model.battery`) or ``"fastsim"``.
    link : dict, optional
        Corrections learnt online on the drivetrain link (``{"kinetic_scale": s_k,
        "regen_scale": s_r, "base_w": P_b}``, default 1, 1, 0;
        :meth:`~gbe_filters.filters.online.OnlineModel.current_model`): ``s_k``
        multiplies the kinetic energy of a trace in traction
        (:mod:`gbe_filters.model.trace`), ``s_r`` the regeneration efficiency of
        :attr:`regen`, and ``P_b`` (W) is drawn beside a measured HVAC/aux power
        (where the device terms are not measured it is part of ``b_m1_1``).

    Attributes
    ----------
    vehicle : Vehicle
    ranges : dict[str, tuple[float, float]]
        The domain the model was trained on; :meth:`energy` and friends refuse
        environments outside it unless ``allow_extrapolation`` is set (see
        :func:`gbe_filters.model.inputs.check_environment`), and :meth:`in_range`
        tells without raising.
    plant : str
    """

    def __init__(
        self,
        theta: Mapping[str, ArrayLike],
        cov: Mapping[str, ArrayLike],
        unit_distance_m: float = UNIT_DISTANCE_M,
        wind_switch_ms: float = WIND_SWITCH_MS,
        hysteresis_ms: tuple[float, float] = (-12.0, -10.0),
        metadata: dict | None = None,
        tail_basis: str = "cubic",
        vehicle: Vehicle | None = None,
        ranges: dict[str, tuple[float, float]] | None = None,
        plant: str = "physics",
        link: dict[str, float] | None = None,
    ) -> None:
        self.theta, self.cov = _parameters(theta, cov)
        self.unit_distance_m = float(unit_distance_m)
        self.wind_switch_ms = float(wind_switch_ms)
        self.hysteresis_ms = (float(hysteresis_ms[0]), float(hysteresis_ms[1]))
        self.metadata = dict(metadata or {})
        tail_term(1.0, tail_basis)  # validates the name
        self.tail_basis = tail_basis
        self.vehicle = PAPER if vehicle is None else vehicle
        src = self.vehicle.ranges if ranges is None else ranges
        missing = [k for k in RANGE_KEYS if k not in src]
        if missing:
            raise InputError(f"ranges lack {', '.join(missing)}")
        self.ranges: dict[str, tuple[float, float]] = {
            k: (float(src[k][0]), float(src[k][1])) for k in RANGE_KEYS
        }
        self.plant = str(plant)
        self.link = check_link(link)
        self.regen = _regen_link(self.vehicle, self.metadata, self.link["regen_scale"])

    # -- evaluation --------------------------------------------------------
    def regressor(
        self,
        speed: ArrayLike,
        temperature: ArrayLike,
        mass: ArrayLike,
        grade_deg: ArrayLike,
        wind: ArrayLike,
        allow_extrapolation: bool = False,
    ) -> np.ndarray:
        """Validated regressor phi (..., 21) for one unit distance."""
        v, t, m, g, w = self._checked(speed, temperature, mass, grade_deg, wind, allow_extrapolation)
        return self.phi(v, t, m, g, w)

    def _checked(self, speed, temperature, mass, grade_deg, wind, allow_extrapolation):
        return check_environment(speed, temperature, mass, grade_deg, wind, allow_extrapolation, self.ranges)

    def in_range(
        self, speed: ArrayLike, temperature: ArrayLike, mass: ArrayLike, grade_deg: ArrayLike, wind: ArrayLike
    ) -> np.ndarray:
        """True where (speed, environment) lies inside :attr:`ranges` (speed included).

        Never raises for numbers (NaN is outside); inputs that are not numbers or whose shapes do not
        broadcast are an :class:`~gbe_filters.errors.InputError`.
        """
        vals = dict(zip(RANGE_KEYS, (temperature, mass, grade_deg, wind, speed)))
        arrs = {}
        for k, x in vals.items():
            try:
                arrs[k] = np.asarray(x, dtype=float)
            except (TypeError, ValueError):
                raise InputError(f"{k}: not numeric (got {type(x).__name__})") from None
        try:
            shape = np.broadcast_shapes(*(a.shape for a in arrs.values()))
        except ValueError:
            raise InputError(
                "input shapes do not broadcast: " + ", ".join(f"{k}{a.shape}" for k, a in arrs.items())
            ) from None
        ok = np.ones(shape, dtype=bool)
        for k, a in arrs.items():
            lo, hi = self.ranges[k]
            tol = range_tol(lo, hi)
            ok &= (a >= lo - tol) & (a <= hi + tol)
        return ok

    def phi(
        self, speed: ArrayLike, temperature: ArrayLike, mass: ArrayLike, grade_deg: ArrayLike, wind: ArrayLike
    ) -> np.ndarray:
        """Unchecked regressor (..., 21) with this model's wind switch and tail basis (hot paths)."""
        return regressor(
            speed,
            temperature,
            mass,
            grade_deg,
            wind,
            self.wind_switch_ms,
            self.tail_basis,
            self.vehicle.air_density_law,
        )

    def regime(self, wind: ArrayLike) -> np.ndarray:
        """Regime name per wind value (array of ``"main"``/``"tail"``), the rule of :func:`is_tail`."""
        return np.where(is_tail(wind, self.wind_switch_ms), "tail", "main")

    def regime_of(self, wind: float) -> str:
        """Regime name of one mean headwind (``"tail"`` below the wind switch, else ``"main"``).

        A wind that is not a finite number is an :class:`~gbe_filters.errors.InputError`.
        """
        try:
            w = float(wind)
        except (TypeError, ValueError):
            w = np.nan
        if not np.isfinite(w):
            raise InputError(f"wind must be a finite number (m/s), got {wind!r}")
        return "tail" if w < self.wind_switch_ms else "main"  # is_tail for one value

    def theta_at(self, wind: ArrayLike) -> np.ndarray:
        """theta of the regime each wind value falls into, shape (..., 21)."""
        tail = is_tail(wind, self.wind_switch_ms)[..., None]
        return np.where(tail, self.theta["tail"], self.theta["main"])

    def energy(
        self,
        speed: ArrayLike,
        temperature: ArrayLike,
        mass: ArrayLike,
        grade_deg: ArrayLike,
        wind: ArrayLike,
        distance: ArrayLike | None = None,
        allow_extrapolation: bool = False,
    ) -> np.ndarray:
        """Predicted steady-state battery energy (J) for ``distance`` (default d_u).

        E = phi^T theta (eq 10, 12), the road-load part passed through the
        regeneration link :attr:`regen` (the identity for a lossless vehicle),
        plus the device law's energy where the vehicle has one (:meth:`device_energy`).
        """
        v, t, m, g, w = self._checked(speed, temperature, mass, grade_deg, wind, allow_extrapolation)
        phi = self.phi(v, t, m, g, w)
        th = self.theta_at(w)
        if self.regen.lossless:
            e = np.einsum("...p,...p->...", phi, th)
        else:
            dev = np.einsum("...p,...p->...", phi[..., :N_DEVICE], th[..., :N_DEVICE])
            road = np.einsum("...p,...p->...", phi[..., N_DEVICE:], th[..., N_DEVICE:])
            e = dev + self.regen.bound(road, self.unit_distance_m / v, v)
        e = e + self.device_energy(v, t)
        return e * self._scale(distance, np.shape(e))

    def device_energy(self, speed: ArrayLike, temperature: ArrayLike) -> np.ndarray:
        """Unit-distance energy (J) of a device law (HVAC law + auxiliary base power) at steady ``speed``; 0 without one.

        A vehicle with a device law (:mod:`gbe_filters.model.device`) keeps its HVAC and auxiliary power out
        of the sub-parameters: ``(aux_w + P_hvac(T, v)) d_u / v`` is added to ``phi^T theta``.
        """
        veh = self.vehicle
        v = np.asarray(speed, dtype=float)
        if veh.device is None:
            return np.zeros(np.broadcast_shapes(v.shape, np.shape(temperature)))
        return (veh.aux_w + veh.device.power(temperature, v)) * self.unit_distance_m / v

    def energy_std(
        self,
        speed: ArrayLike,
        temperature: ArrayLike,
        mass: ArrayLike,
        grade_deg: ArrayLike,
        wind: ArrayLike,
        distance: ArrayLike | None = None,
        allow_extrapolation: bool = False,
    ) -> np.ndarray:
        """Standard deviation (J) of the predicted energy from the theta covariance (linearised link)."""
        v, t, m, g, w = self._checked(speed, temperature, mass, grade_deg, wind, allow_extrapolation)
        phi = self.phi(v, t, m, g, w)
        if not self.regen.lossless:
            road = np.einsum("...p,...p->...", phi[..., N_DEVICE:], self.theta_at(w)[..., N_DEVICE:])
            phi = phi.copy()
            phi[..., N_DEVICE:] *= self.regen.slope(road, self.unit_distance_m / v, v)[..., None]
        tail = is_tail(w, self.wind_switch_ms)
        var = np.where(
            tail,
            np.einsum("...p,pq,...q->...", phi, self.cov["tail"], phi),
            np.einsum("...p,pq,...q->...", phi, self.cov["main"], phi),
        )
        sd = np.sqrt(np.maximum(var, 0.0))
        return sd * self._scale(distance, np.shape(sd))

    def linearise(self, phi: np.ndarray, theta: np.ndarray, speed: float) -> tuple[np.ndarray, float]:
        """One unit-distance regressor through the regeneration link, linearised at ``theta``.

        Returns ``(phi_eff, offset)`` with ``E = phi_eff^T theta + offset`` at
        ``theta`` and the same slope around it: in traction the regressor is
        unchanged, in regeneration its road-load part is scaled by the link's
        efficiency, where the power limit or the cut-off holds it is 0 and
        the offset carries the bound.  The online update stays linear in the
        sub-parameters.  Identity for a lossless link.
        """
        if self.regen.lossless:
            return phi, 0.0
        road = float(np.dot(phi[N_DEVICE:], theta[N_DEVICE:]))
        t = self.unit_distance_m / speed
        s = float(self.regen.slope(np.array(road), np.array(t), np.array(speed)))
        if s == 1.0:
            return phi, 0.0
        out = phi.copy()
        out[N_DEVICE:] *= s
        return out, float(self.regen.bound(np.array(road), np.array(t), np.array(speed))) - s * road

    def coefficients(
        self, temperature: ArrayLike, mass: ArrayLike, grade_deg: ArrayLike, wind: ArrayLike
    ) -> np.ndarray:
        """``[b_-1, b_0, b_1, b_2, b_3]`` per environment (eq 12), shape (..., 5)."""
        a = beta_design(temperature, mass, grade_deg, wind, self.vehicle.air_density_law)
        beta = np.einsum("...kp,...p->...k", a, self.theta_at(np.asarray(wind, dtype=float)))
        beta[..., 4] = np.where(is_tail(wind, self.wind_switch_ms), beta[..., 4], 0.0)
        return beta

    def _scale(self, distance: ArrayLike | None, shape: tuple[int, ...] = ()) -> float | np.ndarray:
        """``distance`` in unit distances (1 without one), for energies of ``shape``; a distance that is not finite
        and > 0, or an array that does not go with the energies (one per energy, or one for all), is an
        InputError."""
        if distance is None:
            return 1.0
        try:
            d = np.asarray(distance, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"distance must be a number of metres, got {distance!r}") from None
        if not np.all(np.isfinite(d) & (d > 0.0)):
            raise InputError(f"distance must be finite and > 0 m, got {distance!r}")
        if d.ndim:
            try:
                fits = np.broadcast_shapes(shape, d.shape) == tuple(shape)
            except ValueError:
                fits = False
            if not fits:
                raise InputError(f"distance of shape {d.shape} does not go with {tuple(shape)} energies")
            return d / self.unit_distance_m
        return float(d) / self.unit_distance_m

    # -- construction ------------------------------------------------------
    def with_theta(self, regime: str, theta: ArrayLike, cov: ArrayLike | None = None) -> GreyBoxModel:
        """A copy with one regime's theta (and optionally covariance) replaced."""
        if regime not in REGIMES:
            raise InputError(f"unknown regime {regime!r} (use one of {REGIMES})")
        th: dict[str, ArrayLike] = dict(self.theta)
        cv: dict[str, ArrayLike] = dict(self.cov)
        th[regime] = theta
        if cov is not None:
            cv[regime] = cov
        return self.with_parameters(th, cv)

    def with_parameters(
        self, theta: Mapping[str, ArrayLike], cov: Mapping[str, ArrayLike], metadata: dict | None = None
    ) -> GreyBoxModel:
        """A copy with theta and covariance of both regimes replaced (everything else kept).

        Unit distance, wind switch, hysteresis, tail basis, vehicle, ranges and
        plant are kept (what an online model's ``current_model()`` returns).
        """
        new = copy.copy(self)
        new.theta, new.cov = _parameters(theta, cov)
        new.metadata = dict(self.metadata if metadata is None else metadata)
        return new

    def with_link(self, link: dict[str, float]) -> GreyBoxModel:
        """A copy with other :attr:`link` corrections (and the regeneration link they give)."""
        new = copy.copy(self)
        new.link = check_link(link)
        new.regen = _regen_link(self.vehicle, self.metadata, new.link["regen_scale"])
        return new

    def with_vehicle(self, vehicle: Vehicle) -> GreyBoxModel:
        """A copy describing another :class:`~gbe_filters.model.vehicle.Vehicle` (e.g. a learnt device law); ranges kept."""
        new = copy.copy(self)
        new.vehicle = vehicle
        new.regen = _regen_link(vehicle, self.metadata, self.link["regen_scale"])
        return new

    def theta_dict(self, regime: str = "main") -> dict[str, float]:
        """theta of one regime by sub-parameter name."""
        if regime not in REGIMES:
            raise InputError(f"unknown regime {regime!r} (use one of {REGIMES})")
        return {n: float(x) for n, x in zip(PARAM_NAMES, self.theta[regime])}

    def to_dict(self) -> dict[str, Any]:
        """The model as a model file's JSON object (:func:`gbe_filters.model.modelfile.model_to_dict`)."""
        return modelfile.model_to_dict(self)

    @classmethod
    def from_dict(cls, d: object, src: str = "model") -> GreyBoxModel:
        """The model of a parsed model file; raises :class:`~gbe_filters.errors.ModelFileError`."""
        return cls(**modelfile.model_fields(d, src))

    def save(self, path: str | os.PathLike, online_state: dict | None = None) -> None:
        """Write the model file (JSON, atomically; see :mod:`gbe_filters.model.modelfile`).

        ``online_state``: the state of the online model that learnt this one, to be continued from it.
        """
        modelfile.save_model(self, path, online_state)

    @classmethod
    def load(cls, path: str | os.PathLike) -> GreyBoxModel:
        """Read a model file; raises :class:`~gbe_filters.errors.ModelFileError`."""
        return cls(**modelfile.read_model_file(path))

    @classmethod
    def default(cls) -> GreyBoxModel:
        """The model shipped with the package (``gbe fit`` with its defaults)."""
        return cls(**modelfile.read_default_model())

    def __repr__(self) -> str:
        return (
            f"GreyBoxModel(vehicle={self.vehicle.name!r}, plant={self.plant!r}, "
            f"unit_distance_m={self.unit_distance_m:g}, regimes={list(REGIMES)})"
        )


def _regen_link(vehicle: Vehicle, metadata: dict, regen_scale: float = 1.0) -> RegenLimits:
    """The link a model applies: its vehicle's, unless the vehicle is lossless or the fit spanned regeneration.

    A fit with ``regen_sets="include"`` put the least-squares compromise of
    both slopes into the polynomial itself; linking it again would count the
    drivetrain twice.  A learnt ``regen_scale`` multiplies the efficiency (at most 1).
    """
    cfg = metadata.get("config") if isinstance(metadata, dict) else None
    if vehicle.lossless or (isinstance(cfg, dict) and cfg.get("regen_sets") == "include"):
        link = LOSSLESS
    else:
        link = RegenLimits.from_vehicle(vehicle)
    if regen_scale == 1.0:
        return link
    return dataclasses.replace(link, efficiency=min(1.0, link.efficiency * regen_scale))  # the taper kept
