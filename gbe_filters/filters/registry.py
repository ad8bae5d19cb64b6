"""The one list of estimator kinds, and how each is built from a fitted model and restored.

A *kind* is a short name (``"imm"``, the default, ``"rls"``, ``"kf"``, ``"kf-rw"``,
``"none"``) that the command line (``--estimator``),
:class:`~gbe_filters.online.OnlineModel` and
:func:`~gbe_filters.compare.compare_estimators` accept.  Each kind has a
factory ``(model, regime, settings) -> estimator`` and a restore function
(``state_dict -> estimator``); :func:`register_estimator` adds one (the
library's own kinds register themselves here, a package may add more).

A kind whose regimes share state (``imm``: one correction for both wind
regimes) also registers ``build_all(model, settings) -> {regime: estimator}``
and ``restore_all({regime: state_dict}) -> {regime: estimator}``;
:func:`make_estimators` and :func:`restore_estimators` (what ``OnlineModel``
uses) call them, and fall back to the per-regime functions otherwise.

``settings`` is a :class:`EstimatorSettings`: the knobs the built-in kinds
share (forgetting, saturation, prior uncertainty, random walk, variance bound).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..errors import EstimatorStateError, InputError

if TYPE_CHECKING:  # pragma: no cover - light module: ``gbe --help`` lists the kinds without numpy/scipy
    from .imm import ImmSettings
    from .protocol import Estimator

DEFAULT_PRIOR_REL_STD = 0.03
"""Default prior-uncertainty term of :func:`~gbe_filters.filters.priors.prior_from_model` (3% of each sub-parameter)."""

DEFAULT_VAR_BOUND = 10.0
"""Default bound of each sub-parameter's variance, as a multiple of its prior variance."""

DEFAULT_KIND = "imm"
"""The estimator kind used when none is named (``OnlineModel``, ``--estimator``)."""

DEFAULT_FORGETTING = 0.9999
"""The paper's lambda for model updating (Section IV.A)."""

DEFAULT_SATURATION = 0.1
"""The paper's saturation: +-10% of the prior sub-parameters."""

DEFAULT_PROCESS_NOISE_REL = 1e-4
"""Random-walk std per segment of the ``kf-rw`` estimator, in prior standard deviations.

On the ``ageing`` scenario (rolling resistance +10% over 200,000 segments) it
tracks with a lag of ~7,000 segments against ~21,600 for RLS with lambda =
0.9999 (``gbe compare --scenario ageing``): forgetting gives every direction a
memory of 1/(1 - lambda) updates, the random walk adds a fixed uncertainty.
"""


def check_saturation(saturation: float | None) -> float | None:
    """The saturation fraction (>= 0, finite) or None (off): the one check of a saturation value."""
    if saturation is None:
        return None
    try:
        sat = float(saturation)
    except (TypeError, ValueError):
        raise InputError(f"saturation must be a fraction >= 0 or None (off), got {saturation!r}") from None
    if not (sat >= 0.0 and math.isfinite(sat)):
        raise InputError(f"saturation must be a fraction >= 0 or None (off), got {saturation!r}")
    return sat


@dataclass(frozen=True)
class EstimatorSettings:
    """Settings the built-in estimator kinds share (validated on construction).

    Attributes
    ----------
    forgetting : float
        lambda in (0, 1] (the paper's 0.9999); ``kf-rw`` does not forget.
    saturation : float or None
        +-fraction of the prior each sub-parameter may move (paper: 0.1); None: off.
    prior_rel_std : float or None
        Prior-uncertainty term (:func:`~gbe_filters.filters.priors.prior_from_model`).
    process_noise_rel : float
        ``kf-rw``: random-walk std per update, in prior standard deviations.
    var_bound : float or None
        Anti wind-up bound, a multiple of each prior variance; None: off.
    imm : ImmSettings or None
        Settings of the ``imm`` kind (:class:`~gbe_filters.filters.imm.ImmSettings`; None: its defaults).
        Of the settings above only ``prior_rel_std`` applies to it: the prior
        relative s.d. of each sub-parameter's own deviation around the
        group-shaped correction (None: group corrections only).
    """

    forgetting: float = DEFAULT_FORGETTING
    saturation: float | None = DEFAULT_SATURATION
    prior_rel_std: float | None = DEFAULT_PRIOR_REL_STD
    process_noise_rel: float = DEFAULT_PROCESS_NOISE_REL
    var_bound: float | None = DEFAULT_VAR_BOUND
    imm: ImmSettings | None = None

    def __post_init__(self) -> None:
        def num(name: str, ok: Callable[[float], bool], what: str, optional: bool = False) -> None:
            v = getattr(self, name)
            if v is None and optional:
                return
            try:
                x = float(v)
            except (TypeError, ValueError):
                raise InputError(f"{name} must be {what}, got {v!r}") from None
            if not (math.isfinite(x) and ok(x)):
                raise InputError(f"{name} must be {what}, got {v!r}")
            object.__setattr__(self, name, x)

        num("forgetting", lambda x: 0.0 < x <= 1.0, "in (0, 1]")
        object.__setattr__(self, "saturation", check_saturation(self.saturation))
        num("prior_rel_std", lambda x: x >= 0.0, "a fraction >= 0 or None", optional=True)
        num("process_noise_rel", lambda x: x >= 0.0, "a fraction >= 0")
        num("var_bound", lambda x: x >= 1.0, "a multiple >= 1 of the prior variance, or None", optional=True)
        if self.imm is not None:
            from .imm import ImmSettings

            if not isinstance(self.imm, ImmSettings):
                raise InputError(f"imm must be ImmSettings or None, got {type(self.imm).__name__}")


EstimatorFactory = Callable[[Any, str, EstimatorSettings], "Estimator"]
"""``factory(model, regime, settings) -> estimator`` of a registered kind."""

JointFactory = Callable[[Any, EstimatorSettings], "dict[str, Estimator]"]
"""``build_all(model, settings) -> {regime: estimator}`` of a kind whose regimes share state."""

JointRestore = Callable[[Mapping[str, Any]], "dict[str, Estimator]"]
"""``restore_all({regime: state_dict}) -> {regime: estimator}`` (shared state restored once)."""


@dataclass(frozen=True)
class EstimatorKind:
    """A registered estimator kind: its factory, restore function and one-line description."""

    name: str
    description: str
    factory: EstimatorFactory
    restore: Callable[[dict[str, Any]], Estimator]
    build_all: JointFactory | None = None
    restore_all: JointRestore | None = None
    noise_model: str = "fixed"


_REGISTRY: dict[str, EstimatorKind] = {}


def register_estimator(
    name: str,
    factory: EstimatorFactory,
    description: str,
    restore: Callable[[dict[str, Any]], Estimator] | None = None,
    *,
    build_all: JointFactory | None = None,
    restore_all: JointRestore | None = None,
    noise_model: str = "fixed",
) -> None:
    """Add an estimator kind (``restore`` defaults to :meth:`SquareRootEstimator.from_state_dict`).

    ``build_all`` / ``restore_all``: for kinds whose regimes share state (see the module docstring).
    ``noise_model``: the segment noise model ``OnlineConfig(noise_model="auto")`` picks for the
    kind (:mod:`gbe_filters.noise`: ``"adaptive"`` or ``"fixed"``).
    """
    if noise_model not in ("adaptive", "fixed"):
        raise InputError(f"noise_model must be 'adaptive' or 'fixed', got {noise_model!r}")
    if restore is None:
        from .square_root import SquareRootEstimator

        restore = SquareRootEstimator.from_state_dict
    _REGISTRY[name] = EstimatorKind(name, description, factory, restore, build_all, restore_all, noise_model)


BUILTIN_KINDS: dict[str, str] = {
    "imm": "structured scale corrections (HVAC, rolling, gravity, aero; on trace-integrated segments also "
    "kinetic energy, regeneration and a base power) shared by both wind regimes, "
    "two-mode IMM (drift / change) advanced per km driven (the default)",
    "rls": "RLS with forgetting and saturation (eq 13-16)",
    "kf": "Kalman filter with fading memory 1/sqrt(lambda): equivalent to RLS",
    "kf-rw": "random-walk Kalman filter (process noise per update, no forgetting)",
    "none": "the offline model, never updated (baseline for comparisons)",
}
"""The library's own kinds and their descriptions (registered on first use)."""


def estimator_kinds() -> tuple[str, ...]:
    """Names of the kinds (the library's, then any registered), the CLI's ``--estimator`` choices."""
    return tuple(dict.fromkeys([*BUILTIN_KINDS, *_REGISTRY]))


def describe_kinds() -> dict[str, str]:
    """Kind name -> one-line description."""
    return {**BUILTIN_KINDS, **{k: v.description for k, v in _REGISTRY.items()}}


def _entry(kind: Any) -> EstimatorKind:
    _load_builtin()
    entry = _REGISTRY.get(kind) if isinstance(kind, str) else None
    if entry is None:
        raise InputError(f"unknown estimator {kind!r} (use one of {', '.join(_REGISTRY)})")
    return entry


def default_noise_model(kind: str) -> str:
    """The noise model of a kind under ``OnlineConfig(noise_model="auto")`` (unknown or custom kinds: ``"fixed"``)."""
    _load_builtin()
    entry = _REGISTRY.get(kind) if isinstance(kind, str) else None
    return "fixed" if entry is None else entry.noise_model


def make_estimator(
    kind: str, model: Any, regime: str = "main", settings: EstimatorSettings | None = None
) -> Estimator:
    """An estimator of ``kind`` for one wind regime of ``model``, primed by its offline fit."""
    return _entry(kind).factory(model, regime, settings or EstimatorSettings())


def make_estimators(
    kind: str,
    model: Any,
    settings: EstimatorSettings | None = None,
    regimes: Sequence[str] = ("main", "tail"),
) -> dict[str, Estimator]:
    """Estimators of ``kind`` for the regimes of ``model`` (sharing state where the kind does)."""
    entry = _entry(kind)
    s = settings or EstimatorSettings()
    if entry.build_all is not None:
        built = entry.build_all(model, s)
        return {r: built[r] for r in regimes}
    return {r: entry.factory(model, r, s) for r in regimes}


def restore_estimators(states: Mapping[str, Any]) -> dict[str, Estimator]:
    """Estimators from ``{regime: state_dict}``; a kind with ``restore_all`` restores shared state once."""
    _load_builtin()
    kinds = {d.get("kind") if isinstance(d, dict) else None for d in states.values()}
    entry = _REGISTRY.get(kinds.pop()) if len(kinds) == 1 else None
    if entry is not None and entry.restore_all is not None:
        return entry.restore_all(states)
    return {r: restore_estimator(d) for r, d in states.items()}


def restore_estimator(d: Any) -> Estimator:
    """An estimator of a registered kind from its ``state_dict`` (dispatch on ``d["kind"]``)."""
    _load_builtin()
    if not isinstance(d, dict):
        raise EstimatorStateError("estimator state is not a JSON object")
    entry = _REGISTRY.get(d.get("kind")) if isinstance(d.get("kind"), str) else None
    if entry is None:  # e.g. "kf-rw" is stored as the class kind "kf"; unknown kinds are refused there
        from .square_root import SquareRootEstimator

        return SquareRootEstimator.from_state_dict(d)
    return entry.restore(d)


def _load_builtin() -> None:
    if "rls" in _REGISTRY:
        return
    from .frozen import FrozenPrior
    from .imm import ImmEstimator
    from .kalman import KalmanEstimator
    from .rls import RLS

    def imm(model: Any, regime: str, s: EstimatorSettings) -> Estimator:
        return ImmEstimator.from_model(model, regime, s.imm, residual_std=s.prior_rel_std)

    def imm_all(model: Any, s: EstimatorSettings) -> dict[str, Estimator]:
        return dict(ImmEstimator.shared(model, s.imm, residual_std=s.prior_rel_std))

    def imm_restore_all(states: Mapping[str, Any]) -> dict[str, Estimator]:
        return dict(ImmEstimator.from_state_dicts(states))

    register_estimator(
        "imm",
        imm,
        BUILTIN_KINDS["imm"],
        ImmEstimator.from_state_dict,
        build_all=imm_all,
        restore_all=imm_restore_all,
        noise_model="adaptive",
    )

    def rls(model: Any, regime: str, s: EstimatorSettings) -> Estimator:
        return RLS.from_model(
            model,
            regime,
            forgetting=s.forgetting,
            prior_rel_std=s.prior_rel_std,
            saturation=s.saturation,
            var_bound=s.var_bound,
        )

    def kf(model: Any, regime: str, s: EstimatorSettings) -> Estimator:
        return KalmanEstimator.from_model(
            model,
            regime,
            forgetting=s.forgetting,
            prior_rel_std=s.prior_rel_std,
            saturation=s.saturation,
            var_bound=s.var_bound,
        )

    def kf_rw(model: Any, regime: str, s: EstimatorSettings) -> Estimator:
        return KalmanEstimator.from_model(
            model,
            regime,
            forgetting=1.0,
            prior_rel_std=s.prior_rel_std,
            saturation=s.saturation,
            var_bound=s.var_bound,
            process_noise_rel=s.process_noise_rel,
        )

    register_estimator("rls", rls, BUILTIN_KINDS["rls"])
    register_estimator("kf", kf, BUILTIN_KINDS["kf"])
    register_estimator("kf-rw", kf_rw, BUILTIN_KINDS["kf-rw"])

    def none(model: Any, regime: str, s: EstimatorSettings) -> Estimator:
        return FrozenPrior.from_model(model, regime, prior_rel_std=s.prior_rel_std)

    register_estimator("none", none, BUILTIN_KINDS["none"], FrozenPrior.from_state_dict)
