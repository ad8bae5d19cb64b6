"""Online updating of a fitted grey-box model from driven segments (paper Section IV).

:class:`OnlineModel` holds one estimator per wind regime (``"main"`` / ``"tail"``,
picked by the segment's mean wind with :meth:`GreyBoxModel.regime_of`) and
updates it from :class:`~gbe_filters.model.segment.Segment` s.  It is what replay,
streaming, the SUMO co-simulation and the comparison API use; they go through
its public methods only (:meth:`OnlineModel.step`, :meth:`OnlineModel.step_many`,
:meth:`OnlineModel.update_regressor`), so any estimator that follows the
protocol of :mod:`gbe_filters.filters.protocol` plugs in: a kind name of the
registry (``"imm"``, the default, ``"rls"``, ``"kf"``, ``"kf-rw"``, ``"none"``), a
factory ``(model, regime, settings) -> estimator``, a mapping regime -> estimator, or one
instance (used for the main regime; the tail regime then keeps its prior).
Kinds whose regimes share state (``imm``: one correction of the vehicle for
both wind regimes) are built and restored together
(:func:`~gbe_filters.filters.registry.make_estimators`).

Distance driven
---------------
Every segment passed to :meth:`OnlineModel.step` (or :meth:`~OnlineModel.step_many`,
:meth:`~OnlineModel.update_regressor`) was driven, whether or not it updates
the model: before its prediction each estimator with the protocol's optional
``advance(distance_km)`` member is advanced by the segment's distance, so
process noise grows per km driven, not per accepted update (:meth:`OnlineModel.advance`
for distance without a segment).  :meth:`OnlineModel.predict` is a pure query.

Measurement noise
-----------------
The variance of a segment's measurement comes from the noise model of
:mod:`gbe_filters.filters.noise` (``OnlineConfig.noise_model``): ``"adaptive"`` (the
default with ``imm``) learns the relative scatter online with Student-t
outlier weighting, ``"fixed"`` keeps ``noise_rel`` (the former 1 %, the
default of the paper's estimators).

A segment that knows the sampling variance ``q`` of its own measurement
(``Segment.sampling_var_j2``: the trapezoid of sparse power samples,
:mod:`gbe_filters.drivers.segmenter`) adds it to the *predictive* variance of
the measured energy, ``var(P) + r + q`` (:attr:`SegmentUpdate.predictive_var_j2`,
and summed over a trip's segments in :meth:`OnlineModel.segment_terms`); the
update's variance stays the learnt noise's ``r``.  Measured on the shared real
drives (Leaf at LeafSpy's 4-14 s rows, the i3 cut to 5 s rows): with ``q`` in
the update's variance the segments of high power variation -- which the model
under-predicts -- count less and every trip-ahead prediction moved low (bias
-4 to -7 %); learning the noise net of ``q`` left the low-``q`` segments'
interval too narrow; the predictive variance with ``q`` on top of the noise
learnt as before covered the segments' 90 % interval 91-94 % (83-85 % without).

Two update paths (:class:`OnlineConfig`)
----------------------------------------
``update_path="direct"`` (default, live streaming)
    Each segment is one measurement of eq (10)/(12):
    ``y = E_seg * d_u / d_seg = phi(v, env)^T theta + noise`` with ``v`` the
    segment's mean speed and ``env`` its mean environment.  The measurement
    variance is ``(sigma * max(|phi^T theta|, noise_floor_j))^2`` with ``sigma``
    from the noise model.
``update_path="paper"`` (paper-faithful, Fig. 3 steps S3-S5)
    Kriging refit of beta per collected environment, then RLS on the
    sub-parameters: :mod:`gbe_filters.filters.online_paper`.

Segments that cannot be used are counted by reason in :attr:`OnlineModel.skipped`
and skipped -- they never raise: NaN/inf or distance/duration <= 0 (no
prediction either), an environment outside the model's ranges or a mean speed
outside ``speed_range`` (predicted, flagged ``extrapolated``, not used for an
update unless ``update_outside_ranges``), or (optionally) unsteady.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from functools import partial
from typing import Any, NamedTuple, TypedDict, cast

import numpy as np

from gbe_filters.checks import number
from gbe_filters.errors import EstimatorError, EstimatorStateError, GbeError, InputError
from gbe_filters.filters.device_law import DeviceLawLearner
from gbe_filters.filters.frozen import FrozenPrior
from gbe_filters.filters.imm import ImmSettings
from gbe_filters.filters.noise import (
    DEFAULT_NOISE_FLOOR_J,
    DEFAULT_NOISE_REL,
    NOISE_MODELS,
    NoiseConfig,
    SegmentNoise,
)
from gbe_filters.filters.online_paper import DEFAULT_ENV_TOL, PaperPath
from gbe_filters.filters.protocol import PROTOCOL_MEMBERS, Estimator, UpdateResult, is_estimator
from gbe_filters.filters.registry import (
    check_factory,
    default_noise_model,
    make_estimators,
    restore_estimators,
)
from gbe_filters.filters.settings import (
    DEFAULT_FORGETTING,
    DEFAULT_KIND,
    DEFAULT_PRIOR_REL_STD,
    DEFAULT_PROCESS_NOISE_REL,
    DEFAULT_SATURATION,
    DEFAULT_VAR_BOUND,
    EstimatorSettings,
)
from gbe_filters.model.device import WARMUP_MAX_J_PER_K, WARMUP_MAX_W
from gbe_filters.model.greybox import LINK_BASE_RANGE_W, LINK_SCALE_RANGE, N_PARAMS, REGIMES, GreyBoxModel
from gbe_filters.model.inputs import SPEED_RANGE_MS, TABLE_IV_RANGES
from gbe_filters.model.parameters import range_tol
from gbe_filters.model.segment import Segment

logger = logging.getLogger(__name__)

UPDATE_PATHS = ("direct", "paper")
DEFAULT_ESTIMATOR = DEFAULT_KIND

SKIP_REASONS = ("nonfinite", "bad_distance", "out_of_range", "speed_out_of_range", "unsteady")
EXTRAPOLATION_REASONS = ("out_of_range", "speed_out_of_range")
"""Skip reasons for which a prediction is still made (flagged ``extrapolated``)."""
STATE_FORMAT = "gbe-filters/online-state"
STATE_VERSION = 3
_V2_DEFAULTS = {"noise_model": "fixed"}
"""Settings a version-2 state (before the noise model) lacks that are not the defaults: it ran with fixed noise."""
CUSTOM = "custom"
"""``OnlineConfig.estimator`` of an OnlineModel built from estimator objects or a factory."""

_ENV_FIELDS = ("temperature_c", "mass_kg", "grade_deg", "wind_ms")

EstimatorSpec = (
    str | Estimator | Callable[[GreyBoxModel, str, EstimatorSettings], Estimator] | Mapping[str, Estimator]
)
"""What :class:`OnlineModel` accepts as its estimator (see the module docstring)."""


@dataclass(frozen=True, kw_only=True)
class OnlineConfig:
    """Settings of an :class:`OnlineModel` (validated on construction; JSON-serialisable).

    Attributes
    ----------
    estimator : str
        Kind name of the registry (:func:`~gbe_filters.filters.registry.estimator_kinds`;
        default ``"imm"``); ``"custom"`` when the OnlineModel was given estimator objects.
    forgetting, saturation, prior_rel_std, process_noise_rel, var_bound :
        The estimator settings (:class:`~gbe_filters.filters.registry.EstimatorSettings`).
    imm : mapping or None
        Settings of the ``imm`` kind (fields of :class:`~gbe_filters.filters.imm.ImmSettings`,
        e.g. ``{"prior_std": 0.3}``); None: its defaults.
    noise_model : {"auto", "adaptive", "fixed"}
        Segment noise model (:mod:`gbe_filters.filters.noise`): learnt online or fixed;
        ``"auto"`` (default) is the estimator kind's own choice -- ``adaptive``
        for ``imm``, ``fixed`` for the paper's ``rls``/``kf``/``kf-rw`` (which
        model no change: with a learnt noise a step change looks like noise
        to them, and they stop tracking) and for estimator objects without a
        ``noise_model`` attribute.
    noise_rel : float
        ``fixed``: relative noise (1 sigma) of a segment's energy.
    noise_floor_j : float
        Floor of the energy (J per unit distance) the relative noise applies to.
    noise_initial_rel, noise_prior_segments, noise_memory_segments, noise_dof :
        ``adaptive``: starting guess, its weight in segments, memory in segments and
        Student-t degrees of freedom (None: no outlier weighting); see
        :class:`~gbe_filters.filters.noise.NoiseConfig`.
    update_path : {"direct", "paper"}
        See the module docstring.
    speed_range : (float, float), "model" or None
        Mean speeds outside it are not used for updates (``"model"``, the
        default: the model's own speed range; None: only ``v > 0``).
    skip_unsteady : bool
        Skip segments flagged ``steady=False``.
    update_outside_ranges : bool
        Also update from segments outside the model's ranges (extrapolated).
    regressor : {"auto", "trace", "mean-speed"}
        Use a segment's trace-integrated regressor when it has one (``auto``,
        ``trace``), or always the paper's mean-speed regressor.
    paper_batch, paper_min_points : int
        Paper path: segments per Kriging refit, and the least a flushed set needs.
    env_tol : dict
        Paper path: tolerances of "the same environment".
    """

    estimator: str = DEFAULT_ESTIMATOR
    forgetting: float = DEFAULT_FORGETTING
    saturation: float | None = DEFAULT_SATURATION
    prior_rel_std: float | None = DEFAULT_PRIOR_REL_STD
    process_noise_rel: float = DEFAULT_PROCESS_NOISE_REL
    var_bound: float | None = DEFAULT_VAR_BOUND
    imm: Mapping[str, Any] | None = None
    noise_model: str = "auto"
    noise_rel: float = DEFAULT_NOISE_REL
    noise_floor_j: float = DEFAULT_NOISE_FLOOR_J
    noise_initial_rel: float = NoiseConfig.initial_rel
    noise_prior_segments: float = NoiseConfig.prior_segments
    noise_memory_segments: float = NoiseConfig.memory_segments
    noise_dof: float | None = NoiseConfig.dof
    update_path: str = "direct"
    speed_range: tuple[float, float] | str | None = "model"
    skip_unsteady: bool = False
    update_outside_ranges: bool = False
    regressor: str = "auto"
    paper_batch: int = 20
    paper_min_points: int = 8
    env_tol: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_ENV_TOL))

    def __post_init__(self) -> None:
        if not isinstance(self.estimator, str):
            raise InputError(
                f"OnlineConfig.estimator must be a kind name, got {type(self.estimator).__name__}"
            )
        if self.update_path not in UPDATE_PATHS:
            raise InputError(f"unknown update_path {self.update_path!r} (use 'direct' or 'paper')")
        if self.regressor not in ("auto", "trace", "mean-speed"):
            raise InputError(f"unknown regressor {self.regressor!r} (use 'auto', 'trace' or 'mean-speed')")
        if self.imm is not None:
            if not isinstance(self.imm, Mapping):
                raise InputError(
                    f"imm settings must be a mapping of ImmSettings fields, got {type(self.imm).__name__}"
                )
            try:
                object.__setattr__(self, "imm", ImmSettings(**self.imm).to_dict())
            except TypeError as exc:
                raise InputError(f"imm settings: {exc}") from None
        s = self.settings  # validates the estimator settings
        for k in ("forgetting", "saturation", "prior_rel_std", "process_noise_rel", "var_bound"):
            object.__setattr__(self, k, getattr(s, k))
        if self.noise_model not in ("auto", *NOISE_MODELS):
            raise InputError(
                f"unknown noise_model {self.noise_model!r} (use auto, {', '.join(NOISE_MODELS)})"
            )
        n = self.noise_config("adaptive")  # validates the noise settings
        for k in ("rel", "floor_j", "initial_rel", "prior_segments", "memory_segments", "dof"):
            object.__setattr__(self, f"noise_{k}", getattr(n, k))
        if self.speed_range is not None and self.speed_range != "model":
            try:
                lo_v, hi_v = (float(x) for x in self.speed_range)
            except (TypeError, ValueError):
                raise InputError(
                    f"speed_range must be (lo, hi) in m/s or None, got {self.speed_range!r}"
                ) from None
            if not (0 <= lo_v < hi_v and math.isfinite(hi_v)):
                raise InputError(f"speed_range must satisfy 0 <= lo < hi, got {self.speed_range!r}")
            object.__setattr__(self, "speed_range", (lo_v, hi_v))
        if not (isinstance(self.paper_batch, int) and isinstance(self.paper_min_points, int)) or not (
            6 <= self.paper_min_points <= self.paper_batch
        ):
            raise InputError(
                "paper path needs paper_batch >= paper_min_points >= 6 (4 coefficients + 2 hyper-parameters)"
            )
        tol = dict(self.env_tol)
        if set(tol) != set(_ENV_FIELDS) or not all(number(v, "env_tol") >= 0 for v in tol.values()):
            raise InputError(f"env_tol needs the keys {', '.join(_ENV_FIELDS)} with values >= 0")
        object.__setattr__(self, "env_tol", {k: float(v) for k, v in tol.items()})

    @property
    def settings(self) -> EstimatorSettings:
        """The estimator settings part (what the registry's factories take)."""
        imm = None if self.imm is None else ImmSettings(**self.imm)
        return EstimatorSettings(
            forgetting=self.forgetting,
            saturation=self.saturation,
            prior_rel_std=self.prior_rel_std,
            process_noise_rel=self.process_noise_rel,
            var_bound=self.var_bound,
            imm=imm,
        )

    def noise_config(self, model: str | None = None) -> NoiseConfig:
        """The noise-model part (:class:`~gbe_filters.filters.noise.NoiseConfig`); ``model`` resolves ``"auto"``."""
        model = model or (
            self.noise_model if self.noise_model != "auto" else default_noise_model(self.estimator)
        )
        return NoiseConfig(
            model=model,
            rel=self.noise_rel,
            floor_j=self.noise_floor_j,
            initial_rel=self.noise_initial_rel,
            prior_segments=self.noise_prior_segments,
            memory_segments=self.noise_memory_segments,
            dof=self.noise_dof,
        )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["speed_range"] = self.speed_range if self.speed_range in (None, "model") else list(self.speed_range)
        if self.imm is not None:
            d["imm"] = ImmSettings(**self.imm).to_dict()
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], complete: bool = False) -> OnlineConfig:
        """From :meth:`to_dict` output; ``complete``: every field must be given (a saved state)."""
        if not isinstance(d, Mapping):
            raise InputError(f"online settings must be a mapping, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise InputError(
                f"unknown online setting(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})"
            )
        if complete and set(d) != known:
            raise InputError(f"online settings lack {', '.join(sorted(known - set(d)))}")
        kw = dict(d)
        if isinstance(kw.get("speed_range"), list):  # JSON's pair; anything else is checked as given
            kw["speed_range"] = tuple(kw["speed_range"])
        return cls(**kw)


@dataclass(frozen=True)
class SegmentUpdate:
    """What :meth:`OnlineModel.step` did with one segment.

    Attributes
    ----------
    status : str
        ``"updated"``, ``"rejected"`` (the estimator refused it, state
        untouched), ``"skipped"`` (not usable for an update, counted),
        ``"buffered"`` (paper path: collected for the next Kriging refit) or
        ``"predicted"`` (asked for a prediction only).
    regime : str or None
        Wind regime of the segment.
    measured_j, predicted_j : float
        Segment energy and the model's prediction *before* the update (J, for
        the segment's own distance; NaN where not available).
    predicted_var_j2 : float
        Variance of that prediction from the parameter uncertainty (J^2; NaN where not computed).
    noise_var_j2 : float
        The learnt segment noise's variance for this segment (J^2, the noise model's before it learnt from
        the segment; NaN where not computed): :attr:`predictive_var_j2` is the variance of the *measured*
        energy the prediction is for.
    sampling_var_j2 : float
        The segment's own sampling variance (J^2, ``Segment.sampling_var_j2``; 0 where unknown or where the
        caller gave the noise variance): what the measurement adds by being a trapezoid of samples.
    reason : str or None
        Skip or rejection reason.
    extrapolated : bool
        The segment is outside the model's ranges (the prediction extrapolates).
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
    predicted_var_j2: float = math.nan
    reason: str | None = None
    extrapolated: bool = False
    saturated: bool = False
    n_refits: int = 0
    result: Any = None
    noise_var_j2: float = math.nan
    sampling_var_j2: float = 0.0

    @property
    def predictive_var_j2(self) -> float:
        """Variance of the measured energy predicted (J^2): parameter uncertainty, segment noise, sampling."""
        return self.predicted_var_j2 + self.noise_var_j2 + self.sampling_var_j2

    @property
    def accepted(self) -> bool:
        """True if the segment changed (or will change, when buffered) the model."""
        return self.status in ("updated", "buffered")

    @property
    def innovation_j(self) -> float:
        """Measured minus predicted energy (J)."""
        return self.measured_j - self.predicted_j


class PreparedSegment(NamedTuple):
    """A segment checked by :meth:`OnlineModel.prepare`.

    Skip reason, (v, T, m, grade, w), d_seg / d_u, the unit-distance
    regressor, the known unit-distance energy, whether the regressor is
    trace-integrated (the regeneration link already applied per interval)
    and, for a trace-integrated segment, its split by traction/regeneration
    (unit distance: regeneration regressor, traction kinetic energy,
    regeneration known energy, time with measured devices, gross energy).
    """

    reason: str | None
    vals: tuple[float, ...]
    scale: float
    phi: np.ndarray | None
    known: float = 0.0
    traced: bool = False
    split: tuple | None = None


class _RegimeCounts(TypedDict):
    """Update counts of one regime's estimator, kept by :class:`OnlineModel`."""

    accepted: int
    rejected_by: dict[str, int]


def _run(est: Any, method: str, *args: Any) -> Any:
    """``est.method(*args)``; an exception that is not the project's is one :class:`EstimatorError` naming the
    estimator and the method (a plug-in's bug: one line, never a traceback from deep inside)."""
    try:
        return getattr(est, method)(*args)
    except GbeError:
        raise
    except Exception as exc:
        raise EstimatorError(
            f"estimator {type(est).__name__}.{method} failed: {type(exc).__name__}: {exc}"
        ) from exc


def _checked(est: Any, where: str) -> Any:
    if not is_estimator(est):
        missing = [m for m in PROTOCOL_MEMBERS if not hasattr(est, m)]
        raise InputError(f"{where} does not follow the estimator protocol (missing {', '.join(missing)})")
    n = np.shape(est.theta)
    if n != (N_PARAMS,):
        raise InputError(f"{where} has theta of shape {n}, the grey-box model has {N_PARAMS} sub-parameters")
    return est


class OnlineModel:
    """A grey-box model updated online, one estimator per wind regime.

    Parameters
    ----------
    model : GreyBoxModel
        The offline fit; its theta and covariance are the priors, its ranges the validity.
    config : OnlineConfig, optional
        Settings (default :class:`OnlineConfig()`); ``**settings`` override single fields.
    estimator : str, estimator, factory or mapping, optional
        A kind name (sets ``config.estimator``), a factory ``(model, regime, settings) ->
        estimator`` (``settings``: :class:`~gbe_filters.filters.registry.EstimatorSettings`, the
        config's), a mapping regime -> estimator, or one estimator instance
        (main regime; the tail regime keeps its prior).
    """

    def __init__(
        self,
        model: GreyBoxModel,
        config: OnlineConfig | None = None,
        *,
        estimator: EstimatorSpec | None = None,
        **settings: Any,
    ) -> None:
        if not isinstance(model, GreyBoxModel):
            raise InputError(
                f"model must be a GreyBoxModel (GreyBoxModel.load(path) reads a model file), got {type(model).__name__}"
            )
        if config is not None and not isinstance(config, OnlineConfig):
            raise InputError(
                f"config must be an OnlineConfig (settings as keywords: OnlineModel(model, estimator=...)), "
                f"got {type(config).__name__}"
            )
        cfg = config or OnlineConfig()
        if isinstance(estimator, str):
            settings["estimator"] = estimator
            estimator = None
        elif estimator is not None:
            settings["estimator"] = CUSTOM
        if settings:
            unknown = sorted(set(settings) - {f.name for f in fields(OnlineConfig)})
            if unknown:
                raise InputError(f"unknown online setting(s): {', '.join(unknown)}")
            cfg = replace(cfg, **settings)
        if cfg.estimator == CUSTOM and estimator is None:
            raise InputError("OnlineConfig(estimator='custom') needs the estimator objects or factory")
        self.model = model
        self.config = cfg
        self._spec = estimator
        self.estimators: dict[str, Estimator] = self._build(estimator)
        self.noise: SegmentNoise = cfg.noise_config(self._noise_model()).build()
        self.distance_km = 0.0
        ranges = getattr(model, "ranges", None)
        self.ranges: dict[str, tuple[float, float]] = dict(ranges) if ranges else dict(TABLE_IV_RANGES)
        sr = cfg.speed_range
        # OnlineConfig leaves (lo, hi), "model" or None: "model" is replaced here
        self.speed_range = cast(
            tuple[float, float] | None, self.ranges.get("speed_ms", SPEED_RANGE_MS) if sr == "model" else sr
        )
        self.n_segments = 0
        self.n_updated = 0
        self.n_extrapolated = 0
        self.skipped: dict[str, int] = dict.fromkeys(SKIP_REASONS, 0)
        self._counts: dict[str, _RegimeCounts] = {r: {"accepted": 0, "rejected_by": {}} for r in REGIMES}
        self._paper = PaperPath(
            cfg.paper_batch,
            cfg.paper_min_points,
            cfg.env_tol,
            model.tail_basis,
            model.vehicle.air_density_law,
        )
        device = getattr(getattr(model, "vehicle", None), "device", None)
        # a device law learns from measured HVAC power, in its own group (frozen with estimator "none")
        self.law: DeviceLawLearner | None = (
            DeviceLawLearner(device.temperature_coeffs) if device is not None else None
        )

    def _law_offset(self, seg: Segment, scale: float) -> float:
        """Unit-distance correction of a segment's law energy by the learnt law (0 without one)."""
        if self.law is None or scale <= 0:
            return 0.0
        return self.law.correction_j(getattr(seg, "law_regressor", None)) / scale

    def _learn_law(self, seg: Segment) -> None:
        """The device law learns from the segment's measured HVAC power (after the segment was predicted)."""
        if self.law is None or self.config.estimator == "none":
            return
        phi = getattr(seg, "law_measured_regressor", None)
        if phi is not None:
            self.law.update(phi, float(getattr(seg, "law_measured_j", math.nan)))

    def _noise_model(self) -> str:
        """The noise model ``config.noise_model`` names (``"auto"``: the kind's, or the estimator class's)."""
        nm = self.config.noise_model
        if nm != "auto":
            return nm
        if self.config.estimator != CUSTOM:
            return default_noise_model(self.config.estimator)
        own = getattr(type(self.estimators["main"]), "noise_model", "fixed")
        return own if own in NOISE_MODELS else "fixed"

    def _build(self, spec: EstimatorSpec | None) -> dict[str, Estimator]:
        model = self.model
        if spec is None:
            kind = self.config.estimator
            built = make_estimators(kind, model, self.config.settings, REGIMES)
            return {r: _checked(e, f"estimator kind {kind!r} (regime {r!r})") for r, e in built.items()}
        if isinstance(spec, Mapping):
            unknown = set(spec) - set(REGIMES)
            if unknown:
                raise InputError(f"estimator mapping has unknown regime(s) {sorted(unknown)} (use {REGIMES})")
            out = {r: _checked(spec[r], f"estimator for regime {r!r}") for r in spec}
        elif is_estimator(spec):
            out = {"main": _checked(spec, f"estimator {type(spec).__name__}")}
        elif callable(spec):
            name = getattr(spec, "__qualname__", type(spec).__name__)
            check_factory(spec, "OnlineModel(estimator=...)")
            out = {
                r: _checked(
                    spec(model, r, self.config.settings), f"estimator factory {name!r} (regime {r!r})"
                )
                for r in REGIMES
            }
        else:
            raise InputError(
                f"estimator must be a kind name, an estimator, a factory or a mapping, got {spec!r}"
            )
        for r in REGIMES:
            if r not in out:
                logger.info("no estimator given for the %s regime: it keeps the offline prior", r)
                out[r] = FrozenPrior.from_model(model, r, self.config.prior_rel_std)
        return out

    # -- helpers ----------------------------------------------------------------
    @property
    def unit_distance_m(self) -> float:
        return self.model.unit_distance_m

    @property
    def estimator(self) -> str:
        """Estimator kind name (``"custom"`` for estimator objects)."""
        return self.config.estimator

    @property
    def estimator_spec(self) -> EstimatorSpec | None:
        """The estimator objects or factory this model was built from (None for a kind name)."""
        return self._spec

    def regime_of(self, wind: float) -> str:
        """The model's wind regime of a mean headwind (:meth:`GreyBoxModel.regime_of`)."""
        return self.model.regime_of(wind)

    def theta(self, regime: str = "main") -> np.ndarray:
        """Current sub-parameters of one regime."""
        return np.asarray(self.estimators[self._regime(regime)].theta, dtype=float)

    def _regime(self, regime: str) -> str:
        """``regime`` if it is one of :data:`REGIMES` (InputError otherwise)."""
        if regime not in self.estimators:
            raise InputError(f"unknown regime {regime!r} (use one of {REGIMES})")
        return regime

    def noise_var(self, predicted_unit_j: float) -> float:
        """Measurement variance (J^2, unit distance) the noise model assumes at ``predicted_unit_j`` (no outlier weight)."""
        return self.noise.variance(predicted_unit_j)

    def advance(self, distance_m: float) -> None:
        """The vehicle drove ``distance_m`` (m): advance every estimator that has the protocol's ``advance``.

        :meth:`step` calls it for each segment; call it directly for distance
        driven without a segment.  Non-finite or non-positive distances are ignored.
        """
        try:
            d = float(distance_m)
        except (TypeError, ValueError):
            raise InputError(f"distance must be a number of metres, got {distance_m!r}") from None
        if not (d > 0.0 and math.isfinite(d)):
            return
        d_km = d / 1000.0
        self.distance_km += d_km
        for est in self.estimators.values():
            adv = getattr(est, "advance", None)
            if adv is not None:
                try:
                    adv(d_km)
                except GbeError:
                    raise
                except Exception as exc:  # a plug-in's bug: one line naming it, never a silent "updated"
                    raise EstimatorError(
                        f"estimator {type(est).__name__}.advance({d_km:g} km) failed: {type(exc).__name__}: {exc}"
                    ) from exc

    def _range_reason(self, vals: tuple[float, ...], skip: tuple[str, ...] = ()) -> str | None:
        """Why a finite (speed, environment) is outside the model's validity, or None (``skip``: fields not checked).

        A trace-integrated segment is not checked for its mean grade: the
        grade enters its regressor sample by sample through ``sin(grade)``,
        in which eq (10)/(12) is linear (the potential energy), so a steep
        segment is the model's own physics, not an extrapolation of the fit.
        """
        for x, name in zip(vals[1:], _ENV_FIELDS):
            if name in skip:
                continue
            lo, hi = self.ranges[name]
            tol = range_tol(lo, hi)
            if not (lo - tol <= x <= hi + tol):
                return "out_of_range"
        sr = self.speed_range
        if sr is not None and not (sr[0] <= vals[0] <= sr[1]):
            return "speed_out_of_range"
        return None

    def outside_ranges(self, seg: Segment) -> list[str]:
        """The environment fields (``temperature_c``, ``mass_kg``, ``grade_deg``, ``wind_ms``) of a segment's means
        that lie outside the model's ranges (what ``out_of_range`` means for it); [] for one that cannot be checked."""
        try:
            vals = [float(getattr(seg, k)) for k in ("temperature_c", "mass_kg", "grade_deg", "wind_ms")]
        except (TypeError, ValueError, AttributeError):
            return []
        out = []
        for x, name in zip(vals, _ENV_FIELDS):
            lo, hi = self.ranges[name]
            tol = range_tol(lo, hi)
            if math.isfinite(x) and not (lo - tol <= x <= hi + tol):
                out.append(name)
        return out

    def check_segment(self, seg: Segment) -> tuple[str | None, tuple[float, ...], float]:
        """(skip reason, (v, T, m, grade, w), distance scale d_seg / d_u) of a segment.

        A segment with reason ``"nonfinite"`` or ``"bad_distance"``, or a mean
        speed <= 0, cannot even be predicted (``vals`` is empty then).
        """
        try:
            vals = tuple(
                float(x) for x in (seg.speed_ms, seg.temperature_c, seg.mass_kg, seg.grade_deg, seg.wind_ms)
            )
            dist, dur, energy = float(seg.distance_m), float(seg.duration_s), float(seg.energy_j)
        except (TypeError, ValueError, AttributeError):
            return "nonfinite", (), math.nan
        if not (
            all(math.isfinite(x) for x in vals)
            and math.isfinite(dist)
            and math.isfinite(dur)
            and math.isfinite(energy)
        ):
            return "nonfinite", (), math.nan
        if dist <= 0.0 or dur <= 0.0:
            return "bad_distance", (), math.nan
        if vals[0] <= 0.0:
            return "speed_out_of_range", (), math.nan
        traced = getattr(seg, "regressor", None) is not None and self.config.regressor != "mean-speed"
        reason = self._range_reason(vals, skip=("grade_deg",) if traced else ())
        if reason == "speed_out_of_range" and traced:
            reason = None  # a trace-integrated segment holds at any mean speed (stops, stop-and-go)
        if reason is None and self.config.skip_unsteady and not bool(getattr(seg, "steady", True)):
            reason = "unsteady"
        return reason, vals, dist / self.model.unit_distance_m

    # -- prediction ---------------------------------------------------------------
    def predict(self, seg: Segment) -> tuple[float, float]:
        """Predicted energy (J) of the segment over its distance, and its variance (J^2).

        Outside the model's ranges the prediction extrapolates (see
        :meth:`step` for the flag).  Raises
        :class:`~gbe_filters.errors.InputError` only for a segment that cannot
        be predicted (NaN/inf, distance or duration <= 0, speed <= 0).
        """
        p = self.prepare([seg])[0]
        if p.phi is None:
            raise InputError(f"segment cannot be predicted ({p.reason})")
        regime = self.regime_of(p.vals[4])
        est = self.estimators[regime]
        phi, offset, _ = self._regressor(p, est, regime)
        offset += self._law_offset(seg, p.scale)
        mean, var = _run(est, "predict", phi)
        return (float(mean) + offset) * p.scale, float(var) * p.scale * p.scale

    def segment_terms(self, seg: Segment) -> tuple[str, np.ndarray, float, float] | None:
        """A segment's prediction as terms that add up over a trip: (regime, regressor, offset J, noise variance J^2).

        The noise variance is the learnt segment noise's plus the segment's own sampling variance
        (``Segment.sampling_var_j2``): a trip's measured energy is the sum of its segments' measurements.

        ``regressor`` is the estimator's regressor times the segment's distance scale, so that the trip's
        energy is ``sum over regimes est.predict(sum of regressors)[0] + sum of offsets`` and its
        parameter variance ``est.predict(sum of regressors)[1]`` -- the segments' parameter errors are
        the same parameters' and add up correlated (:meth:`predict_sum`).  None for a segment that cannot
        be predicted.
        """
        p = self.prepare([seg])[0]
        if p.phi is None:
            return None
        regime = self.regime_of(p.vals[4])
        est = self.estimators[regime]
        phi, offset, gross = self._regressor(p, est, regime)
        offset += self._law_offset(seg, p.scale)
        mean, var = _run(est, "predict", phi)
        nvar = (
            float(self.noise.variance(float(mean) + offset, float(var), math.nan, gross)) * p.scale * p.scale
        )
        nvar += _sampling_var(seg)  # a trip's measured energy is the sum of its segments' measurements
        return regime, np.asarray(phi, dtype=float) * p.scale, offset * p.scale, nvar

    def predict_sum(
        self, regressors: Mapping[str, np.ndarray], offset_j: float = 0.0, noise_var_j2: float = 0.0
    ) -> tuple[float, float]:
        """Energy (J) and variance (J^2) of summed :meth:`segment_terms` (a trip): mean, parameter + noise variance."""
        mean, var = float(offset_j), float(noise_var_j2)
        for regime, phi in regressors.items():
            m, v = _run(self.estimators[regime], "predict", np.asarray(phi, dtype=float))
            mean, var = mean + float(m), var + float(v)
        return mean, var

    def _regressor(self, p: PreparedSegment, est: Estimator, regime: str) -> tuple[np.ndarray, float, float]:
        """(regressor, known unit-distance energy, gross energy or NaN) of a prepared segment for ``est``.

        Mean-speed segments go through the regeneration link (linearised);
        trace-integrated ones bring theirs, extended for an estimator with
        link terms (:meth:`_link_terms`).
        """
        phi = cast(np.ndarray, p.phi)  # callers have skipped the segments without a regressor
        if not p.traced:
            phi_eff, offset = self._link(phi, est, p.vals[0])
            return phi_eff, offset + p.known, math.nan  # p.known: a device law's energy (0 without one)
        gross = p.split[4] if p.split is not None else math.nan
        links = getattr(est, "link_terms", ())
        if p.split is not None and links:
            return (*self._link_terms(phi, p.known, p.split, regime, links), gross)
        return phi, p.known, gross

    def _link_terms(
        self, phi: np.ndarray, known: float, split: tuple, regime: str, links: Sequence[str]
    ) -> tuple[np.ndarray, float]:
        """The extended regressor of an estimator with link terms (``link_terms``); the known energy is unchanged.

        Per link term the regressor of its correction: ``kinetic``, the
        traction intervals' kinetic energy; ``regen``, the regeneration
        intervals' energy at the offline prior (linearised: the road-load
        groups still act on those intervals through ``phi``); ``base``, the
        time with measured device power; ``warmup``, the cabin warm-up energy
        at the vehicle's capacity; ``taper``, the energy's slope in the SOC
        taper's end fraction.  With no correction the prediction
        is the one without link terms.
        """
        phi_r, kinetic, regen_known, device_s, _, warmup, taper = split
        values = {
            "kinetic": kinetic,
            "regen": float(phi_r @ self.model.theta[regime]) + regen_known,
            "base": device_s,
            "warmup": warmup,
            "taper": taper,
        }
        try:
            ext = [values[name] for name in links]
        except KeyError as exc:
            raise InputError(f"unknown link term {exc.args[0]!r} (known: {', '.join(values)})") from None
        return np.concatenate([phi, ext]), known

    def _link(self, phi: np.ndarray, est: Estimator, speed: float) -> tuple[np.ndarray, float]:
        """The regressor through the model's regeneration link, linearised at the estimator's theta.

        ``E = phi_eff^T theta + offset`` (unit distance); the identity for a
        lossless vehicle (the paper's), so its figures are unchanged.
        """
        if self.model.regen.lossless:
            return phi, 0.0
        return self.model.linearise(phi, np.asarray(est.theta, dtype=float), speed)

    # -- updating ---------------------------------------------------------------------
    def step(
        self,
        seg: Segment,
        *,
        update: bool = True,
        noise_var: float | None = None,
        prepared: PreparedSegment | None = None,
    ) -> SegmentUpdate:
        """Predict the segment, then (``update=True``) update the model from it.

        The prediction is made *before* the update.  Never raises for a bad
        segment: it is counted in :attr:`skipped` and reported.  ``noise_var``:
        measurement variance in J^2 of the unit-distance energy (default from
        ``noise_rel``).  ``prepared``: the segment's entry of :meth:`prepare`
        (saves the regressor computation).
        """
        if prepared is None:
            prepared = self.prepare([seg])[0]
        return self._step(seg, prepared, update, noise_var)

    def prepare(self, segs: Sequence[Segment]) -> list[PreparedSegment]:
        """Check the segments and compute their regressors (mean-speed ones in one vectorised call) for :meth:`step`.

        A trace-integrated segment (``seg.regressor``, :mod:`gbe_filters.model.trace`)
        brings its own regressor and known energy, used when the config's
        ``regressor`` is ``"auto"`` or ``"trace"``.
        """
        checked = [self.check_segment(s) for s in segs]
        use_trace = self.config.regressor != "mean-speed"
        out: list[PreparedSegment | None] = [None] * len(segs)
        mean_speed = []
        for i, (c, seg) in enumerate(zip(checked, segs)):
            reg = getattr(seg, "regressor", None)
            if c[1] and use_trace and reg is not None:
                phi = np.asarray(reg, dtype=float) / c[2]
                known = float(seg.known_j) / c[2]
                if phi.shape != (N_PARAMS,) or not (np.isfinite(phi).all() and math.isfinite(known)):
                    out[i] = PreparedSegment("nonfinite", (), math.nan, None)
                else:
                    out[i] = PreparedSegment(*c, phi, known, True, _split(seg, c[2]))
            elif c[1]:
                mean_speed.append(i)
            else:
                out[i] = PreparedSegment(*c, None)
        if mean_speed:
            cols = np.array([checked[i][1] for i in mean_speed], dtype=float).T
            phi = self.model.phi(*cols)
            dev = self.model.device_energy(cols[0], cols[1])  # a device law's energy (0 without one)
            for k, i in enumerate(mean_speed):
                out[i] = PreparedSegment(*checked[i], phi[k], float(dev[k]))
        return out  # type: ignore[return-value]

    def step_many(self, segs: Sequence[Segment], update: bool | Sequence[bool] = True) -> list[SegmentUpdate]:
        """:meth:`step` for several segments in order, regressors from one :meth:`prepare` (same results)."""
        flags = [bool(update)] * len(segs) if isinstance(update, bool) else [bool(u) for u in update]
        if len(flags) != len(segs):
            raise InputError("step_many: one update flag per segment")
        return [self._step(s, p, f, None) for s, p, f in zip(segs, self.prepare(segs), flags)]

    def _step(
        self, seg: Segment, prepared: PreparedSegment, update: bool, noise_var: float | None
    ) -> SegmentUpdate:
        reason, vals, scale, phi, known, traced, split = prepared
        meas = _energy(seg)
        try:
            driven = float(seg.distance_m)
        except (TypeError, ValueError, AttributeError):  # a malformed segment drove no known distance
            driven = math.nan
        self.advance(driven)  # driven, whether or not it updates (module docstring); estimator errors surface
        if update:
            self.n_segments += 1
        if phi is None:
            assert reason is not None  # prepare() gives a segment without a regressor a skip reason
            if update:
                self.skipped[reason] += 1
            return SegmentUpdate("skipped", None, meas, reason=reason)
        regime = self.regime_of(vals[4])
        est = self.estimators[regime]
        phi, offset, gross = self._regressor(prepared, est, regime)
        offset += self._law_offset(seg, scale)
        mean, var = _run(est, "predict", phi)
        mean = float(mean) + offset
        pred, pvar = mean * scale, float(var) * scale * scale
        r_unit = self.noise.variance(mean, float(var), math.nan, gross) if noise_var is None else noise_var
        nvar = (
            float(r_unit) * scale * scale
        )  # the segment noise the measurement carries (before it is learnt)
        qvar = _sampling_var(seg) if noise_var is None else 0.0  # the measurement's own sampling variance
        if update:
            self._learn_law(seg)
        extrap = reason in EXTRAPOLATION_REASONS
        if extrap and update:
            self.n_extrapolated += 1
        made = partial(
            SegmentUpdate,
            regime=regime,
            measured_j=meas,
            predicted_j=pred,
            predicted_var_j2=pvar,
            extrapolated=extrap,
            noise_var_j2=nvar,
            sampling_var_j2=qvar,
        )
        if not update:
            return made("predicted")
        if reason is not None and not (extrap and self.config.update_outside_ranges):
            self.skipped[reason] += 1
            return made("skipped", reason=reason)
        y_unit = meas / scale - offset
        if self.config.update_path == "paper":  # Kriging refits beta of mean-speed points (the paper's S3-S5)
            n_fits, sat, used = self._paper.collect(vals, meas / scale, self.estimators, self.regime_of)
            self.n_updated += used
            return made("buffered", saturated=sat, n_refits=n_fits)
        res = self._update(regime, est, phi, y_unit, mean, float(var), noise_var, offset, gross)
        if not res.accepted:
            return made("rejected", reason=getattr(res, "reason", None) or "rejected", result=res)
        self.n_updated += 1
        return made("updated", saturated=bool(getattr(res, "saturated", False)), result=res)

    def _update(
        self,
        regime: str,
        est: Estimator,
        phi: np.ndarray,
        y_unit: float,
        mean: float,
        var: float,
        noise_var: float | None,
        offset: float = 0.0,
        gross: float = math.nan,
    ) -> Any:
        """One estimator update; the noise model gives the variance and learns from an accepted update.

        ``mean``/``var``: the prediction of the unit-distance energy before the update (``offset``
        included; ``y_unit`` is the measurement without it, as the estimator sees it); ``gross``:
        a trace-integrated segment's gross energy (noise scale).  The segment's sampling variance is not
        part of ``r`` (module docstring, *Measurement noise*).
        """
        r = self.noise.variance(mean, var, y_unit + offset, gross) if noise_var is None else noise_var
        res = _run(est, "update", phi, y_unit, r)
        c = self._counts[regime]
        if res.accepted:
            c["accepted"] += 1
            if noise_var is None:
                self.noise.observe(mean, var, y_unit + offset, gross)
        else:
            why = getattr(res, "reason", None) or "rejected"
            c["rejected_by"][why] = c["rejected_by"].get(why, 0) + 1
        return res

    def update(self, seg: Segment, noise_var: float | None = None) -> SegmentUpdate:
        """:meth:`step` with ``update=True``."""
        return self.step(seg, update=True, noise_var=noise_var)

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
        """:meth:`update` for one unit-distance segment given by plain numbers."""
        d = self.model.unit_distance_m
        v = float(speed)
        seg = Segment(
            distance_m=d,
            duration_s=d / v if v > 0 else math.nan,
            speed_ms=v,
            energy_j=float(energy_unit_j),
            temperature_c=float(temperature),
            mass_kg=float(mass),
            grade_deg=float(grade_deg),
            wind_ms=float(wind),
        )
        return self.step(seg, update=True, noise_var=noise_var)

    def update_regressor(
        self,
        regime: str,
        phi: np.ndarray,
        y_unit: float,
        noise_var: float | None = None,
        distance_m: float | None = None,
    ) -> Any:
        """Direct-path update from an already computed regressor (callers that vectorise, e.g. comparisons).

        ``phi`` must be this model's regressor of a usable segment of
        ``distance_m`` (default: the unit distance; the estimators are advanced
        by it first); returns the estimator's result.  Counted like :meth:`step`.
        """
        est = self.estimators[self._regime(regime)]
        self.advance(self.model.unit_distance_m if distance_m is None else distance_m)
        if noise_var is None:
            mean, var = _run(est, "predict", phi)
        else:
            fast = getattr(est, "predict_mean", None)
            mean, var = (
                (_run(est, "predict_mean", phi) if fast is not None else _run(est, "predict", phi)[0]),
                math.nan,
            )
        res = self._update(regime, est, phi, y_unit, float(mean), float(var), noise_var)
        self.n_segments += 1
        self.n_updated += bool(res.accepted)
        return res

    def flush(self) -> tuple[int, bool]:
        """Paper path: refit beta from the segments collected so far (S4, S5); (refits, saturation bit)."""
        n_fits, sat, used = self._paper.flush(self.estimators, self.regime_of)
        self.n_updated += used
        return n_fits, sat

    @property
    def n_refits(self) -> int:
        return self._paper.n_refits

    @property
    def paper_skipped(self) -> dict[str, int]:
        return dict(self._paper.skipped)

    # -- output -------------------------------------------------------------------------
    def current_model(self) -> GreyBoxModel:
        """The updated model (theta and covariance of each regime), e.g. for the router."""
        theta = {r: self.theta(r) for r in REGIMES}
        cov = {}
        for r in REGIMES:
            P = np.asarray(self.estimators[r].P, dtype=float)
            cov[r] = 0.5 * (P + P.T)
        meta = dict(self.model.metadata)
        meta["online"] = {"estimator": self.estimator, "update_path": self.config.update_path, **self.stats()}
        meta["predictive"] = self.predictive_terms()
        out = self.model.with_parameters(theta, cov, meta)
        learnt = getattr(self.estimators["main"], "link_corrections", None)
        if learnt:  # into the model: the trace's kinetic energy, the regeneration link, the base power
            learnt = dict(learnt)
            warm, taper = learnt.pop("warmup_scale", None), learnt.pop("taper_fraction", None)
            link = dict(self.model.link)
            for k, v in learnt.items():
                lo, hi = LINK_BASE_RANGE_W if k == "base_w" else LINK_SCALE_RANGE
                link[k] = min(max(link[k] + v if k == "base_w" else link[k] * v, lo), hi)
            out = out.with_link(link)
            if warm is not None:  # the learnt cabin warm-up into the model's vehicle: energy and power scaled
                veh, (lo, hi) = out.vehicle, LINK_SCALE_RANGE
                w = veh.warmup
                # one factor within the warm-up's own bounds: energy and power together (the duration kept)
                k = min(max(warm, lo), hi, WARMUP_MAX_J_PER_K / w.capacity_j_per_k, WARMUP_MAX_W / w.power_w)
                scaled = replace(w, capacity_j_per_k=w.capacity_j_per_k * k, power_w=w.power_w * k)
                out = out.with_vehicle(veh.with_changes(warmup=scaled))
            if taper is not None:  # the fraction of the limit the taper leaves at its end, within [0, 1]
                veh = out.vehicle
                f = min(max(veh.regen_soc_taper_fraction + taper, 0.0), 1.0)
                out = out.with_vehicle(veh.with_changes(regen_soc_taper_fraction=f))
        if self.law is not None and self.law.n_updates:  # the learnt device law into the model's vehicle
            veh = out.vehicle
            assert veh.device is not None  # the learner exists for a device-law vehicle only
            g = [float(x) for x in self.law.g]
            law = replace(veh.device, temperature_coeffs=(g[0], g[1], g[2], g[3]))
            out = out.with_vehicle(veh.with_changes(device=law))
        return out

    def predictive_terms(self) -> dict[str, float]:
        """What a prediction off the online path needs beside theta's covariance (the router's ``energy_std_j``).

        ``segment_noise_rel``: the relative std of one segment's measured energy about its prediction, as the
        noise model uses it (relative to the segment's gross energy, with the small-sample inflation);
        ``segment_length_m``: the mean distance of the segments it was learnt on (0 before any).  Independent
        segments' noises add up over a drive of gross energy G and distance D to
        ``segment_noise_rel * G * sqrt(segment_length_m / D)``; a replay's saved model adds how neighbouring
        segments' innovations correlate (``segment_correlation``,
        :meth:`gbe_filters.replay.tracker.OnlineTracker.segment_correlation`), which the router takes into a
        route's sum.
        """
        n = self.n_segments
        scale = max(
            1.0e6, 10.0 * self.noise.config.floor_j
        )  # above the floor the variance is (sigma s)^2 x inflation
        rel = math.sqrt(max(self.noise.variance(scale), 0.0)) / scale
        return {
            "segment_noise_rel": float(rel),
            "segment_length_m": float(self.distance_km * 1000.0 / n) if n else 0.0,
        }

    def estimator_counters(self, regime: str) -> dict[str, Any]:
        """Update counts of one regime's estimator (its own ``counters()`` when it has one)."""
        c = self._counts[regime]
        own = {
            "n_updates": c["accepted"],
            "n_rejected": sum(c["rejected_by"].values()),
            "rejected_by": dict(c["rejected_by"]),
            "n_saturated": 0,
            "n_bounded": 0,
        }
        counters = getattr(self.estimators[regime], "counters", None)
        return {**own, **counters()} if callable(counters) else own

    def stats(self) -> dict[str, Any]:
        """Counters: segments seen, updated, skipped by reason, extrapolated, estimator counters per regime."""
        est = {r: self.estimator_counters(r) for r in REGIMES}
        unobservable = sorted({g for c in est.values() for g in c.get("unobservable_groups", ())})
        return {
            "n_segments": self.n_segments,
            "n_updated": self.n_updated,
            "n_skipped": sum(self.skipped.values()),
            "skipped": dict(self.skipped),
            "n_extrapolated": self.n_extrapolated,
            "n_refits": self.n_refits,
            "paper_skipped": self.paper_skipped,
            "distance_km": self.distance_km,
            "noise": self.noise.stats(),
            "unobservable_groups": unobservable,
            "estimators": est,
            **({"device_law": self.law.stats()} if self.law is not None else {}),
        }

    # -- save / restore ---------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Complete state (JSON-serialisable); :meth:`from_state_dict` continues bit-identically."""
        return {
            "format": STATE_FORMAT,
            "version": STATE_VERSION,
            "config": self.config.to_dict(),
            "model": self.model.to_dict(),
            "estimators": {r: self.estimators[r].state_dict() for r in REGIMES},
            "noise": self.noise.state_dict(),
            "counters": {
                "n_segments": self.n_segments,
                "n_updated": self.n_updated,
                "distance_km": self.distance_km,
                "n_extrapolated": self.n_extrapolated,
                "skipped": dict(self.skipped),
                "per_regime": {
                    r: {"accepted": c["accepted"], "rejected_by": dict(c["rejected_by"])}
                    for r, c in self._counts.items()
                },
            },
            "paper": self._paper.state_dict(),
            **({"law": self.law.state_dict()} if self.law is not None else {}),
        }

    @classmethod
    def from_state_dict(cls, d: Any, *, estimator: EstimatorSpec | None = None) -> OnlineModel:
        """Restore from :meth:`state_dict`; raises :class:`~gbe_filters.errors.EstimatorStateError` if malformed.

        A state of estimator objects (``config.estimator == "custom"``) needs
        ``estimator``: the same factory, mapping or instance as before, whose
        class restores each regime with its ``from_state_dict``.
        """
        if not isinstance(d, dict) or d.get("format") != STATE_FORMAT:
            raise EstimatorStateError("not a gbe-filters online-model state")
        version = d.get("version")
        if version not in (2, STATE_VERSION):
            raise EstimatorStateError(
                f"unknown online-model state version {version!r} (this version reads 2 and {STATE_VERSION})"
            )
        try:
            model = GreyBoxModel.from_dict(d["model"], "online state")
            saved = d["config"]
            if version == 2 and isinstance(saved, dict):  # before the noise model: it ran with fixed noise
                known = {f.name for f in fields(OnlineConfig)}
                saved = {
                    **{k: getattr(OnlineConfig, k) for k in known - set(saved) if k != "env_tol"},
                    **_V2_DEFAULTS,
                    **saved,
                }
            cfg = OnlineConfig.from_dict(saved, complete=True)
            custom = cfg.estimator == CUSTOM
            if custom and estimator is None:
                raise EstimatorStateError(
                    "this state was made with estimator objects: pass estimator= to restore it"
                )
            obj = cls(model, cfg, estimator=estimator if custom else None)
            obj.estimators.update(obj._restore_estimators(d["estimators"], custom))
            if version == STATE_VERSION:
                obj.noise = SegmentNoise.from_state_dict(d["noise"])
            c = d["counters"]
            obj.distance_km = float(c.get("distance_km", 0.0))
            obj.n_segments, obj.n_updated = int(c["n_segments"]), int(c["n_updated"])
            obj.n_extrapolated = int(c["n_extrapolated"])
            obj.skipped.update({str(k): int(v) for k, v in c["skipped"].items()})
            for r in REGIMES:
                pr = c["per_regime"][r]
                obj._counts[r] = {
                    "accepted": int(pr["accepted"]),
                    "rejected_by": {str(k): int(v) for k, v in pr["rejected_by"].items()},
                }
            obj._paper.load_state_dict(d["paper"])
            if obj.law is not None and "law" in d:
                obj.law = DeviceLawLearner.from_state_dict(d["law"])
        except EstimatorStateError:
            raise
        except (GbeError, KeyError, TypeError, ValueError, AttributeError) as exc:
            raise EstimatorStateError(f"malformed online-model state ({type(exc).__name__}: {exc})") from None
        return obj

    def _restore_estimators(self, states: Mapping[str, Any], custom: bool) -> dict[str, Estimator]:
        """The regimes' estimators from their states: by kind, or (custom) by the classes built now."""
        states = {r: states[r] for r in REGIMES}
        if not custom:
            out = restore_estimators(states, kind=self.config.estimator)
        else:
            classes = {type(self.estimators[r]) for r in REGIMES}
            joint = getattr(next(iter(classes)), "from_state_dicts", None) if len(classes) == 1 else None
            if joint is not None:  # estimators that share state are restored together
                out = joint(states)
            else:
                out = {}
                for r in REGIMES:
                    restore = getattr(type(self.estimators[r]), "from_state_dict", None)
                    if restore is None:
                        raise EstimatorStateError(
                            f"estimator {type(self.estimators[r]).__name__} has no from_state_dict: cannot resume"
                        )
                    out[r] = restore(states[r])
        return {r: _checked(out[r], f"restored estimator of regime {r!r}") for r in REGIMES}

    def __repr__(self) -> str:
        return (
            f"OnlineModel(estimator={self.estimator!r}, path={self.config.update_path!r}, "
            f"segments={self.n_segments}, updated={self.n_updated})"
        )


def _split(seg: Segment, scale: float) -> tuple | None:
    """A trace-integrated segment's split by traction/regeneration at unit distance (None without one, or non-finite)."""
    rr = getattr(seg, "regen_regressor", None)
    if rr is None:
        return None
    try:
        phi_r = np.asarray(rr, dtype=float) / scale
        vals = tuple(
            float(getattr(seg, k)) / scale for k in ("kinetic_j", "regen_known_j", "device_s", "gross_j")
        ) + tuple(  # a segment from before the warm-up and taper rows: none
            float(getattr(seg, k, 0.0)) / scale for k in ("warmup_j", "taper_j")
        )
    except (TypeError, ValueError, AttributeError):
        return None
    if phi_r.shape != (N_PARAMS,) or not (
        np.isfinite(phi_r).all() and all(math.isfinite(x) for x in (*vals[:3], *vals[4:]))
    ):
        return None
    return (phi_r, *vals)


def _sampling_var(seg: Segment) -> float:
    """A segment's own sampling variance (J^2; 0 where it has none, or a non-finite or negative one)."""
    try:
        q = float(getattr(seg, "sampling_var_j2", 0.0))
    except (TypeError, ValueError):
        return 0.0
    return q if q > 0.0 and math.isfinite(q) else 0.0


def _energy(seg: Segment) -> float:
    try:
        return float(seg.energy_j)
    except (TypeError, ValueError, AttributeError):
        return math.nan


__all__ = ["OnlineConfig", "OnlineModel", "SegmentUpdate", "SKIP_REASONS", "UPDATE_PATHS", "UpdateResult"]
