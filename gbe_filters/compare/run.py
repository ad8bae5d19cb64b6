"""``compare_estimators``: several online estimators on the same scenario stream, through the public API only.

Each estimator is an :class:`~gbe_filters.filters.online.OnlineModel`; the stream's
regressors are computed once (vectorised) and fed with
:meth:`OnlineModel.update_regressor` (the paper path with
:meth:`OnlineModel.update_values` and :meth:`OnlineModel.flush`); the grid
errors use :meth:`OnlineModel.theta`.  So any estimator that follows the
protocol (:mod:`gbe_filters.filters.protocol`) can be compared.
"""

from __future__ import annotations

import copy
import os
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any, cast

import numpy as np

from gbe_filters.compare.report import ComparisonResult, EstimatorRun
from gbe_filters.compare.scenarios import TRACKED, Scenario, make_scenario, reference_model
from gbe_filters.errors import InputError
from gbe_filters.filters.online import OnlineModel
from gbe_filters.filters.protocol import is_estimator
from gbe_filters.filters.registry import estimator_kinds
from gbe_filters.model.greybox import PARAM_NAMES, GreyBoxModel

PAPER_ESTIMATOR = "paper"
"""Name of the paper-faithful path (Kriging refit + RLS, :class:`~gbe_filters.filters.online.OnlineModel` ``update_path="paper"``)."""

EstimatorSpec = str | OnlineModel | Callable[[GreyBoxModel, str, Any], Any] | Any
"""A kind name (or ``"paper"``), an :class:`~gbe_filters.filters.online.OnlineModel`, an estimator factory ``(model, regime,
settings) -> estimator`` (the one factory signature, as ``OnlineModel(estimator=...)`` and
:func:`~gbe_filters.filters.registry.register_estimator` take it), or an estimator object (main regime;
see :class:`~gbe_filters.filters.online.OnlineModel`)."""


def comparison_names() -> tuple[str, ...]:
    """Estimator names ``compare_estimators`` (and ``gbe compare``) accept: the kinds and ``"paper"``."""
    return (*estimator_kinds(), PAPER_ESTIMATOR)


def _build(spec: EstimatorSpec, model: GreyBoxModel, online_kwargs: dict[str, Any]) -> OnlineModel:
    """The estimator to run; an object given (an OnlineModel or an estimator) is copied, so that the caller's is
    left as it was and the same call gives the same comparison."""
    if isinstance(spec, OnlineModel):
        return own_copy(spec)
    if isinstance(spec, str):
        if spec == PAPER_ESTIMATOR:
            return OnlineModel(model, estimator="rls", update_path="paper", **online_kwargs)
        if spec in estimator_kinds():
            return OnlineModel(model, estimator=spec, **online_kwargs)
        raise InputError(f"unknown estimator {spec!r} (use {', '.join(comparison_names())})")
    if is_estimator(spec):  # an estimator object (main regime): a copy of it
        return OnlineModel(model, estimator=own_copy(spec), **online_kwargs)
    if callable(spec):  # a factory (model, regime, settings)
        return OnlineModel(model, estimator=spec, **online_kwargs)
    raise InputError(
        f"cannot compare {spec!r}: give a kind name, an OnlineModel, an estimator or a factory "
        "(model, regime, settings) -> estimator"
    )


def own_copy(obj: Any) -> Any:
    """A deep copy of an object given to a comparison, so that the caller's is left as it was; an object that
    cannot be copied (a lock, an open bus) runs as itself, with a warning that it will have learnt."""
    try:
        return copy.deepcopy(obj)
    except Exception as exc:  # noqa: BLE001 - a third party's object: any failure to copy
        warnings.warn(
            f"cannot copy {type(obj).__name__} ({type(exc).__name__}: {exc}): it runs as itself and will have "
            "learnt after the comparison (give a factory (model, regime, settings) to build one per run)",
            stacklevel=3,
        )
        return obj


def _grid_errors(pred: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    rel = np.abs(pred - truth) / np.abs(truth)
    return float(rel.mean()), float(rel.max())


LOG_COMPARISON_GROUP = "gbe_filters.log_comparison"
"""Entry-point group of the runner of comparisons on logs (``compare_estimators(logs=...)``).

The core reads no logs: the package's replay layer registers
``gbe_filters.replay.compare_logs:compare_estimators_on_logs`` under the name ``logs``."""


def _log_runner() -> Callable[..., Any]:
    from importlib.metadata import entry_points

    for ep in entry_points(group=LOG_COMPARISON_GROUP, name="logs"):
        return cast(Callable[..., Any], ep.load())
    raise InputError(
        f"comparisons on logs need the entry point 'logs' of {LOG_COMPARISON_GROUP} (reinstall gbe-filters)"
    )


def compare_estimators(
    estimators: Sequence[EstimatorSpec] | Mapping[str, EstimatorSpec] | None = None,
    scenario: str | Scenario = "fig6",
    model: GreyBoxModel | None = None,
    n_segments: int | None = None,
    seed: int = 0,
    noise: float | None = None,
    n_eval: int = 200,
    *,
    logs: Sequence[Any] | None = None,
    **online_kwargs: Any,
) -> Any:
    """Run several estimators on the same segment stream and compare them.

    With ``logs=`` (one car's log files, in order) the stream is those logs' segments:
    ``compare_estimators(["imm", "rls"], logs=files, profile="tum-i3", vehicle="bmw-i3-60ah")`` returns
    a :class:`~gbe_filters.replay.compare_logs.LogComparison` (segment WAPE, trip-ahead error, coverage
    ...; :func:`~gbe_filters.replay.compare_logs.compare_estimators_on_logs` takes the keywords:
    ``profile``, ``vehicle``, ``model``, ``config``, ``workers``, ``timing`` and OnlineConfig fields).
    ``scenario``, ``n_segments``, ``seed``, ``noise`` and ``n_eval`` are for scenarios.

    Parameters
    ----------
    estimators : sequence or mapping
        See :data:`EstimatorSpec`; a mapping gives them display names.  Default: ``imm``, ``rls``,
        ``kf``, ``kf-rw`` (on logs also ``none``).
    scenario : str or Scenario
        One of :data:`~gbe_filters.compare.scenarios.SCENARIOS` or a prepared :class:`~gbe_filters.compare.scenarios.Scenario`.
    model : GreyBoxModel, optional
        Offline model (default :func:`~gbe_filters.compare.scenarios.reference_model`).
    n_segments, seed, noise :
        Scenario size, random seed and segment noise (relative, 1 sigma).
    n_eval : int
        Number of evaluation points along the stream.
    **online_kwargs :
        :class:`~gbe_filters.filters.online.OnlineConfig` fields for estimators given by
        name or as objects (``forgetting``, ``saturation``, ``prior_rel_std`` ...).

    Returns
    -------
    ComparisonResult (LogComparison with ``logs``)
    """
    if isinstance(estimators, str):  # one kind name, not its letters
        estimators = (estimators,)
    if logs is not None:
        if isinstance(logs, (str, os.PathLike)):  # one log, not its characters
            logs = [logs]
        if (scenario, n_segments, seed, noise, n_eval) != ("fig6", None, 0, None, 200):
            raise InputError("scenario, n_segments, seed, noise and n_eval are for scenarios, not with logs=")
        return _log_runner()(logs, estimators, model=model, **online_kwargs)
    if estimators is None:
        estimators = ("imm", "rls", "kf", "kf-rw")
    model = reference_model() if model is None else model
    sc = (
        scenario
        if isinstance(scenario, Scenario)
        else make_scenario(scenario, model, n_segments, seed, noise, n_eval)
    )
    items = (
        list(estimators.items())
        if isinstance(estimators, Mapping)
        else [(s if isinstance(s, str) else f"est{i}", s) for i, s in enumerate(estimators)]
    )
    if not items:
        raise InputError("no estimators to compare")
    v, t, m, g, w = sc.env
    phi = model.phi(v, t, m, g, w)
    regimes = model.regime(w)
    gphi = model.phi(*sc.grid)
    gtail = model.regime(sc.grid[4]) == "tail"
    truths = {int(k): sc.truth_grid(int(k)) for k in sc.eval_at}
    frozen = np.array([_grid_errors(model.energy(*sc.grid), truths[int(k)])[0] for k in sc.eval_at])
    result = ComparisonResult(
        sc.name, sc.description, sc.n_segments, sc.seed, sc.noise, sc.target, sc.eval_at, frozen, ramp=sc.ramp
    )
    tracked_idx = {p: PARAM_NAMES.index(p) for p in TRACKED.get(sc.name, ("b0_1",))}
    for name, spec in items:
        om = _build(spec, model, online_kwargs)
        if (om.model.wind_switch_ms, om.model.tail_basis) != (model.wind_switch_ms, model.tail_basis):
            raise InputError(
                f"estimator {name!r} wraps a model with another wind switch or tail basis than "
                f"the comparison's model; pass that model as model="
            )
        result.runs[name] = _run_one(name, om, sc, phi, regimes, gphi, gtail, truths, tracked_idx)
    return result


def _run_one(
    name: str,
    om: OnlineModel,
    sc: Scenario,
    phi: np.ndarray,
    regimes: np.ndarray,
    gphi: np.ndarray,
    gtail: np.ndarray,
    truths: dict[int, np.ndarray],
    tracked_idx: dict[str, int],
) -> EstimatorRun:
    errs, maxs = [], []
    th0 = om.theta("main")
    tracked: dict[str, list[float]] = {p: [] for p in tracked_idx}
    paper = om.config.update_path == "paper"
    v, t, m, g, w = sc.env
    y = sc.energy
    elapsed = 0.0
    done = 0
    perf = time.perf_counter
    update = om.update_regressor

    def evaluate(k: int) -> None:
        th_m, th_t = om.theta("main"), om.theta("tail")
        pred = np.where(gtail, gphi @ th_t, gphi @ th_m)
        e, mx = _grid_errors(pred, truths[k])
        errs.append(e)
        maxs.append(mx)
        for p, i in tracked_idx.items():
            tracked[p].append(th_m[i] / th0[i] - 1.0 if th0[i] != 0 else th_m[i] - th0[i])

    for k in sc.eval_at:
        k = int(k)
        t0 = perf()
        if paper:
            for i in range(done, k):
                om.update_values(v[i], t[i], m[i], g[i], w[i], y[i])
            if k == sc.n_segments:
                om.flush()
        else:
            for i in range(done, k):
                update(regimes[i], phi[i], y[i])
        elapsed += perf() - t0
        done = k
        evaluate(k)
    stats = om.stats()
    return EstimatorRun(
        name,
        np.array(errs),
        np.array(maxs),
        {p: np.array(a) for p, a in tracked.items()},
        1e6 * elapsed / max(sc.n_segments, 1),
        stats,
        sc.eval_at,
        sc.target,
        sc.n_segments,
    )
