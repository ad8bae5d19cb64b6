"""The one list of estimator kinds, and how each is built from a fitted model and restored.

A *kind* is a short name (``"imm"``, the default, ``"rls"``, ``"kf"``, ``"kf-rw"``,
``"none"``) that the command line (``--estimator``),
:class:`~gbe_filters.filters.online.OnlineModel` and
:func:`~gbe_filters.compare.run.compare_estimators` accept.  Each kind has a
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

One factory signature everywhere: ``factory(model, regime, settings) -> estimator``
is what :func:`register_estimator` takes, what ``OnlineModel(model,
estimator=factory)``, :func:`~gbe_filters.compare.run.compare_estimators`,
:func:`~gbe_filters.replay.logreplay.replay_logs` and the fleet call, and what a plug-in's
entry point names.

Plug-ins: a package makes its estimator a ``--estimator NAME`` choice of every
``gbe`` command by declaring an entry point in the group :data:`ENTRY_POINT_GROUP`
(``gbe_filters.estimators``), e.g. in its ``pyproject.toml``::

    [project.entry-points."gbe_filters.estimators"]
    textbook-kf = "my_package.kf:TextbookKF"

The entry point's object is a class with ``from_model(model, regime, settings)``
(and ``from_state_dict`` to resume checkpoints; its docstring's first line is the
description; an optional ``noise_model`` class attribute), or a factory function
``(model, regime, settings) -> estimator`` (``restore``/``description``/``noise_model``
attributes optional). Entry points are listed without importing them (``gbe --help``
stays fast) and loaded when their kind is first used; one that fails to load, or
that names a built-in kind, is refused with a one-line :class:`~gbe_filters.errors.EstimatorError`
when chosen. Registering a name that exists is an error unless ``replace=True``; the library's own
kinds cannot be replaced.
"""

from __future__ import annotations

import inspect
import logging
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

from gbe_filters.errors import EstimatorError, EstimatorStateError, InputError
from gbe_filters.filters.settings import EstimatorSettings

if TYPE_CHECKING:  # pragma: no cover - light module: ``gbe --help`` lists the kinds without numpy/scipy
    from gbe_filters.filters.protocol import Estimator

logger = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "gbe_filters.estimators"
"""The entry-point group through which installed packages add estimator kinds."""

RESERVED_NAMES = ("custom", "paper")
"""Names that are not kinds: ``custom`` (estimator objects) and ``paper`` (``gbe compare``'s Kriging path)."""

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*\Z")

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
_BUILTIN_LOADED = False
_PLUGIN_FAILURES: dict[str, str] = {}


def register_estimator(
    name: str,
    factory: EstimatorFactory,
    description: str,
    restore: Callable[[dict[str, Any]], Estimator] | None = None,
    *,
    build_all: JointFactory | None = None,
    restore_all: JointRestore | None = None,
    noise_model: str = "fixed",
    replace: bool = False,
) -> None:
    """Add an estimator kind (``restore`` defaults to :meth:`SquareRootEstimator.from_state_dict`).

    Parameters
    ----------
    name : str
        The kind's name (letters, digits, ``_ . + -``; not ``custom`` or ``paper``).
    factory : callable
        ``factory(model, regime, settings) -> estimator`` (checked: it must accept three arguments).
    description : str
        One line, shown by ``gbe ... --help``.
    restore : callable, optional
        ``restore(state_dict) -> estimator``, for checkpoints.
    build_all, restore_all : callable, optional
        For kinds whose regimes share state (see the module docstring).
    noise_model : {"fixed", "adaptive"}
        The segment noise model ``OnlineConfig(noise_model="auto")`` picks for the kind.
    replace : bool
        Replace a registered kind of that name (default: an existing name is an error). The library's
        own kinds (:data:`BUILTIN_KINDS`) are never replaced.

    Raises
    ------
    InputError
        A bad name or noise model, a factory of another signature, a name that exists, or a built-in name.
    """
    _load_builtin()
    if name in BUILTIN_KINDS:  # as for a plug-in that names one: --estimator rls means the library's RLS
        raise InputError(
            f"estimator kind {name!r} is one of the library's own; register yours under another name"
        )
    _add(name, factory, description, restore, build_all, restore_all, noise_model, replace)


def _add(
    name: str,
    factory: EstimatorFactory,
    description: str,
    restore: Callable[[dict[str, Any]], Estimator] | None,
    build_all: JointFactory | None,
    restore_all: JointRestore | None,
    noise_model: str,
    replace: bool,
) -> None:
    if not isinstance(name, str) or not _NAME.match(name) or name in RESERVED_NAMES:
        raise InputError(
            f"estimator kind name must be letters, digits and _ . + - (not {', '.join(RESERVED_NAMES)}), "
            f"got {name!r}"
        )
    if noise_model not in ("adaptive", "fixed"):
        raise InputError(f"noise_model must be 'adaptive' or 'fixed', got {noise_model!r}")
    check_factory(factory, f"estimator kind {name!r}")
    if name in _REGISTRY and not replace:
        raise InputError(
            f"estimator kind {name!r} is already registered ({_REGISTRY[name].description}); "
            "pass replace=True to replace it"
        )
    if restore is None:
        from gbe_filters.filters.square_root import SquareRootEstimator

        restore = SquareRootEstimator.from_state_dict
    _REGISTRY[name] = EstimatorKind(name, description, factory, restore, build_all, restore_all, noise_model)


def check_factory(factory: Any, what: str) -> None:
    """Refuse (one line) a factory that cannot be called as ``factory(model, regime, settings)``."""
    if not callable(factory):
        raise InputError(f"{what}: the factory must be callable as factory(model, regime, settings)")
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):  # builtins and C callables without a signature: trust them
        return
    try:
        sig.bind(None, "main", None)
    except TypeError:
        name = getattr(factory, "__qualname__", type(factory).__name__)
        raise InputError(
            f"{what}: the factory {name}{sig} cannot be called as factory(model, regime, settings) -> estimator"
        ) from None


_ENTRY_POINTS: dict[tuple[str, ...], dict[str, Any]] = {}


def _entry_points() -> dict[str, Any]:
    """The installed plug-ins' entry points by name (not loaded).

    Scanning the installed distributions takes tens of milliseconds and every command's parser asks
    (the ``--estimator`` help): the scan is kept per ``sys.path``, so a path added later is scanned.
    """
    import sys

    key = tuple(sys.path)
    found = _ENTRY_POINTS.get(key)
    if found is None:
        from importlib.metadata import entry_points

        found = {}
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            found.setdefault(ep.name, ep)  # the first one found wins, as importlib.metadata orders them
        _ENTRY_POINTS[key] = found
    return dict(found)


def _load_plugin(name: str) -> None:
    """Register the installed plug-in ``name`` (if there is one and it is not loaded yet)."""
    if name in _REGISTRY or name in _PLUGIN_FAILURES:
        return
    ep = _entry_points().get(name)
    if ep is None:
        return
    if name in BUILTIN_KINDS or name in RESERVED_NAMES:
        _PLUGIN_FAILURES[name] = f"the plug-in {ep.value} names the built-in kind {name!r}"
        return
    try:
        obj = ep.load()
        if isinstance(obj, EstimatorKind):
            kind = obj
        elif inspect.isclass(obj):
            make = getattr(obj, "from_model", None)
            if make is None:
                raise InputError(f"{obj.__qualname__} has no from_model(model, regime, settings)")
            restore = getattr(obj, "from_state_dict", None) or _cannot_resume(name)
            kind = EstimatorKind(
                name, _first_line(obj), make, restore, noise_model=getattr(obj, "noise_model", "fixed")
            )
        else:
            description = getattr(obj, "description", None) or _first_line(obj)
            restore = getattr(obj, "restore", None) or _cannot_resume(name)
            kind = EstimatorKind(
                name, description, obj, restore, noise_model=getattr(obj, "noise_model", "fixed")
            )
        _add(
            name,
            kind.factory,
            kind.description,
            kind.restore,
            kind.build_all,
            kind.restore_all,
            kind.noise_model,
            False,
        )
    except Exception as exc:  # a broken third-party package: refused when chosen, never a traceback
        _PLUGIN_FAILURES[name] = f"the plug-in {ep.value} cannot be loaded: {type(exc).__name__}: {exc}"
        logger.warning("estimator plug-in %s: %s", name, _PLUGIN_FAILURES[name])


def _cannot_resume(name: str) -> Callable[[dict[str, Any]], Estimator]:
    def restore(d: dict[str, Any]) -> Estimator:
        raise EstimatorStateError(
            f"estimator plug-in {name!r} has no from_state_dict: its state cannot be resumed"
        )

    return restore


def _first_line(obj: Any) -> str:
    doc = inspect.getdoc(obj) or ""
    return doc.strip().splitlines()[0] if doc.strip() else f"plug-in {getattr(obj, '__qualname__', obj)}"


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
    """Names of the kinds -- the library's, the registered, the installed plug-ins' -- the ``--estimator`` choices.

    Plug-ins are listed by their entry-point names, without importing them.
    """
    plugins = [n for n in _entry_points() if n not in BUILTIN_KINDS and n not in RESERVED_NAMES]
    return tuple(dict.fromkeys([*BUILTIN_KINDS, *_REGISTRY, *plugins]))


def describe_kinds() -> dict[str, str]:
    """Kind name -> one-line description (an installed plug-in not loaded yet: its entry point)."""
    out = {**BUILTIN_KINDS, **{k: v.description for k, v in _REGISTRY.items()}}
    for k, ep in _entry_points().items():
        if k not in out and k not in RESERVED_NAMES:
            out[k] = f"plug-in {ep.value}"
    return out


def _entry(kind: Any) -> EstimatorKind:
    _load_builtin()
    if isinstance(kind, str):
        _load_plugin(kind)
        if kind in _PLUGIN_FAILURES and kind not in _REGISTRY:
            raise EstimatorError(f"estimator {kind!r}: {_PLUGIN_FAILURES[kind]}")
    entry = _REGISTRY.get(kind) if isinstance(kind, str) else None
    if entry is None:
        raise InputError(f"unknown estimator {kind!r} (use one of {', '.join(estimator_kinds())})")
    return entry


def default_noise_model(kind: str) -> str:
    """The noise model of a kind under ``OnlineConfig(noise_model="auto")`` (unknown or custom kinds: ``"fixed"``)."""
    _load_builtin()
    if isinstance(kind, str):
        _load_plugin(kind)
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


def restore_estimators(states: Mapping[str, Any], kind: str | None = None) -> dict[str, Estimator]:
    """Estimators from ``{regime: state_dict}``; a kind with ``restore_all`` restores shared state once.

    The states name their class kind (``d["kind"]``, as the library's estimators write it);
    a state without one (a plug-in's) is restored by the registered ``kind`` it ran as.
    """
    _load_builtin()
    named = {d.get("kind") if isinstance(d, dict) else None for d in states.values()}
    if kind is not None and None in named:
        entry = _entry(kind)
        if entry.restore_all is not None:
            return entry.restore_all(states)
        return {r: entry.restore(d) for r, d in states.items()}
    entry_ = _REGISTRY.get(named.pop()) if len(named) == 1 else None  # type: ignore[arg-type]
    if entry_ is not None and entry_.restore_all is not None:
        return entry_.restore_all(states)
    return {r: restore_estimator(d) for r, d in states.items()}


def restore_estimator(d: Any) -> Estimator:
    """An estimator of a registered kind from its ``state_dict`` (dispatch on ``d["kind"]``)."""
    _load_builtin()
    if not isinstance(d, dict):
        raise EstimatorStateError("estimator state is not a JSON object")
    entry = (
        _REGISTRY.get(cast(str, d.get("kind"))) if isinstance(d.get("kind"), str) else None
    )  # a str: checked
    if entry is None:  # e.g. "kf-rw" is stored as the class kind "kf"; unknown kinds are refused there
        from gbe_filters.filters.square_root import SquareRootEstimator

        return SquareRootEstimator.from_state_dict(d)
    return entry.restore(d)


def _load_builtin() -> None:
    global _BUILTIN_LOADED
    if _BUILTIN_LOADED:
        return
    _BUILTIN_LOADED = True
    from gbe_filters.filters.frozen import FrozenPrior
    from gbe_filters.filters.imm import ImmEstimator
    from gbe_filters.filters.kalman import KalmanEstimator
    from gbe_filters.filters.rls import RLS

    def imm(model: Any, regime: str, s: EstimatorSettings) -> Estimator:
        return ImmEstimator.from_model(model, regime, s.imm, residual_std=s.prior_rel_std)

    def imm_all(model: Any, s: EstimatorSettings) -> dict[str, Estimator]:
        return dict(ImmEstimator.shared(model, s.imm, residual_std=s.prior_rel_std))

    def imm_restore_all(states: Mapping[str, Any]) -> dict[str, Estimator]:
        return dict(ImmEstimator.from_state_dicts(states))

    _add(
        "imm",
        imm,
        BUILTIN_KINDS["imm"],
        ImmEstimator.from_state_dict,
        imm_all,
        imm_restore_all,
        "adaptive",
        False,
    )

    def forgetting_kind(cls: Any) -> EstimatorFactory:
        """``rls`` and ``kf`` (equivalent up to numerics): forgetting, saturation, prior, variance bound."""

        def make(model: Any, regime: str, s: EstimatorSettings) -> Estimator:
            return cls.from_model(
                model,
                regime,
                forgetting=s.forgetting,
                prior_rel_std=s.prior_rel_std,
                saturation=s.saturation,
                var_bound=s.var_bound,
            )

        return make

    rls, kf = forgetting_kind(RLS), forgetting_kind(KalmanEstimator)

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

    _add("rls", rls, BUILTIN_KINDS["rls"], None, None, None, "fixed", False)
    _add("kf", kf, BUILTIN_KINDS["kf"], None, None, None, "fixed", False)
    _add("kf-rw", kf_rw, BUILTIN_KINDS["kf-rw"], None, None, None, "fixed", False)

    def none(model: Any, regime: str, s: EstimatorSettings) -> Estimator:
        return FrozenPrior.from_model(model, regime, prior_rel_std=s.prior_rel_std)

    _add("none", none, BUILTIN_KINDS["none"], FrozenPrior.from_state_dict, None, None, "fixed", False)
