"""``check_estimator``: prove that an object follows the estimator protocol (like scikit-learn's).

A third party writing an estimator (or a factory of estimators) runs::

    from gbe_filters.filters import check_estimator
    check_estimator(MyEstimator(theta0, P0))          # raises EstimatorCheckError listing what failed

Each check runs on a fresh copy (a zero-argument factory is called again,
an instance is deep-copied), so the object passed in is never changed.
The checks (names as reported):

=====================  ===================================================================================
``members``            the five protocol members exist (:data:`~.protocol.PROTOCOL_MEMBERS`)
``shapes``             ``theta`` is (n,) finite, ``P`` is (n, n) finite, symmetric, positive semi-definite
``state_not_shared``   changing the returned ``theta`` / ``P`` arrays does not change the estimator
``predict``            ``predict(phi)`` gives a finite mean equal to ``phi . theta`` and a variance >= 0
``update_result``      ``update`` returns a result with a boolean ``accepted``
``inputs_untouched``   ``update`` and ``predict`` do not modify the regressor passed in
``rejects_bad_input``  NaN/inf regressors or measurements and non-positive variances are rejected
                       (``accepted`` False) or raise a :class:`~gbe_filters.errors.GbeError`,
                       and leave ``theta`` and ``P`` exactly as they were
``learns``             on noise-free data from a vehicle 5 % above the estimate (every
                       sub-parameter scaled by 1.05), the prediction error on held-out
                       regressors falls by at least half within 200 updates, ``theta``
                       stays finite and ``P`` positive semi-definite (skip with ``learns=False``,
                       e.g. for a frozen prior)
``advance``            if the object has ``advance``: ``advance(0)`` changes nothing, ``advance(1)``
                       keeps ``theta`` and does not shrink ``P``, a negative or NaN distance
                       is refused (:class:`~gbe_filters.errors.GbeError`) with the state untouched
``state_dict``         ``state_dict()`` is JSON-serialisable (no NaN/inf)
``restore``            if the class has ``from_state_dict``: a restored copy has the same
                       ``theta``, ``P`` and continues with the same estimates
=====================  ===================================================================================
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gbe_filters.errors import EstimatorCheckError, GbeError
from gbe_filters.filters.protocol import PROTOCOL_MEMBERS


@dataclass
class CheckReport:
    """Outcome of :func:`check_estimator`: ``results`` maps check name -> (passed, detail)."""

    n_params: int = 0
    results: dict[str, tuple[bool, str]] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(ok for ok, _ in self.results.values())

    @property
    def failed(self) -> list[str]:
        return [k for k, (ok, _) in self.results.items() if not ok]

    def __str__(self) -> str:
        return "; ".join(f"{k}: {'ok' if ok else 'FAILED ' + why}" for k, (ok, why) in self.results.items())


def _fail(why: str) -> tuple[bool, str]:
    return False, why


def _spd(P: np.ndarray) -> bool:
    if P.size == 0:
        return True
    sym = np.allclose(P, P.T, rtol=1e-9, atol=1e-12 * float(np.abs(P).max() or 1.0))
    eig = np.linalg.eigvalsh(0.5 * (P + P.T))
    return bool(sym and eig.min() >= -1e-9 * max(float(eig.max()), 1e-300))


class _Probe:
    """Regressors scaled to the estimator's prior: phi_j = z_j / sqrt(P_jj) (0 where P_jj = 0)."""

    def __init__(self, est: Any, rng: np.random.Generator) -> None:
        d = np.diag(np.asarray(est.P, dtype=float)).copy()
        self.inv_s = np.where(d > 0, 1.0 / np.sqrt(np.where(d > 0, d, 1.0)), 0.0)
        self.rng = rng

    def phi(self, m: int | None = None) -> np.ndarray:
        n = self.inv_s.shape[0]
        z = self.rng.standard_normal(n if m is None else (m, n))
        return z * self.inv_s


def _state(est: Any) -> tuple[np.ndarray, np.ndarray]:
    return np.array(est.theta, dtype=float, copy=True), np.array(est.P, dtype=float, copy=True)


def check_estimator(
    estimator: Any | Callable[[], Any], *, learns: bool = True, seed: int = 0, raise_on_failure: bool = True
) -> CheckReport:
    """Run the protocol checks (module docstring) on an estimator or a factory.

    A factory is the one factory signature, ``factory(model, regime, settings) -> estimator`` (as
    ``OnlineModel(estimator=...)`` and :func:`~gbe_filters.filters.registry.register_estimator` take it; called
    with the shipped default model, ``"main"`` and default settings), or takes no argument.  Returns the
    :class:`CheckReport`; raises :class:`~gbe_filters.errors.EstimatorCheckError` if a check fails (unless
    ``raise_on_failure=False``), also when the factory itself raises.
    """
    is_factory = callable(estimator) and not all(hasattr(estimator, m) for m in PROTOCOL_MEMBERS)
    rep = CheckReport()
    res = rep.results
    build: Callable[[], Any] | None = None
    if is_factory:
        try:
            build = _factory_call(estimator)
        except EstimatorCheckError as exc:
            res["members"] = _fail(str(exc).removeprefix("not a conforming estimator (").removesuffix(")"))
            return _finish(rep, raise_on_failure)

    def fresh() -> Any:
        return build() if build is not None else copy.deepcopy(estimator)

    try:
        obj = fresh()
    except Exception as exc:  # noqa: BLE001 - a third party's code: report, do not crash
        res["members"] = _fail(f"the factory raised {type(exc).__name__}: {exc}")
    if "members" in res:  # outside the handler: the report's error does not chain the factory's
        return _finish(rep, raise_on_failure)
    missing = [m for m in PROTOCOL_MEMBERS if not hasattr(obj, m)]
    not_callable = [
        m for m in ("update", "predict", "state_dict") if hasattr(obj, m) and not callable(getattr(obj, m))
    ]
    if missing or not_callable:
        res["members"] = _fail(f"missing {missing}, not callable {not_callable}")
        return _finish(rep, raise_on_failure)
    res["members"] = (True, "")
    try:
        th, P = _state(obj)
    except Exception as exc:  # noqa: BLE001 - a third party's code: report, do not crash
        res["shapes"] = _fail(f"theta/P not arrays ({type(exc).__name__}: {exc})")
        return _finish(rep, raise_on_failure)
    n = th.shape[0] if th.ndim == 1 else -1
    rep.n_params = n
    if th.ndim != 1 or P.shape != (n, n):
        res["shapes"] = _fail(f"theta shape {th.shape}, P shape {P.shape}")
        return _finish(rep, raise_on_failure)
    if not (np.all(np.isfinite(th)) and np.all(np.isfinite(P)) and _spd(P)):
        res["shapes"] = _fail("theta/P not finite or P not symmetric positive semi-definite")
        return _finish(rep, raise_on_failure)
    res["shapes"] = (True, "")
    rng = np.random.default_rng(seed)
    checks = [
        ("state_not_shared", _check_not_shared),
        ("predict", _check_predict),
        ("update_result", _check_update_result),
        ("inputs_untouched", _check_inputs_untouched),
        ("rejects_bad_input", _check_rejects),
        ("advance", _check_advance),
        ("state_dict", _check_state_dict),
        ("restore", _check_restore),
    ]
    if learns:
        checks.insert(5, ("learns", _check_learns))
    for name, fn in checks:
        try:
            res[name] = fn(fresh(), rng)
        except Exception as exc:  # noqa: BLE001 - a third party's code: report, do not crash
            res[name] = _fail(f"raised {type(exc).__name__}: {exc}")
    return _finish(rep, raise_on_failure)


def _factory_call(factory: Callable[..., Any]) -> Callable[[], Any]:
    """How to call a factory: ``factory(model, regime, settings)`` where its signature takes three arguments
    (the shipped default model, ``"main"`` and default :class:`~gbe_filters.filters.settings.EstimatorSettings`,
    as ``OnlineModel`` passes them), ``factory()`` where it takes none; any other signature is an
    :class:`~gbe_filters.errors.EstimatorCheckError` saying so."""
    import inspect

    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):  # no signature to read (a builtin): called without arguments
        return factory
    try:
        sig.bind(None, "main", None)
    except TypeError:
        try:
            sig.bind()
        except TypeError:
            name = getattr(factory, "__qualname__", type(factory).__name__)
            raise EstimatorCheckError(
                f"not a conforming estimator (the factory {name}{sig} takes neither (model, regime, settings) "
                "nor no argument)"
            ) from None
        return factory
    from gbe_filters.filters.settings import EstimatorSettings
    from gbe_filters.model.greybox import GreyBoxModel

    model, settings = GreyBoxModel.default(), EstimatorSettings()
    return lambda: factory(model, "main", settings)


def _finish(rep: CheckReport, raise_on_failure: bool) -> CheckReport:
    if raise_on_failure and not rep.passed:
        bad = "; ".join(f"{k}: {rep.results[k][1]}" for k in rep.failed)
        raise EstimatorCheckError(f"not a conforming estimator ({bad})")
    return rep


def _check_not_shared(est: Any, rng: np.random.Generator) -> tuple[bool, str]:
    th0, P0 = _state(est)
    t, p = est.theta, est.P
    if isinstance(t, np.ndarray) and t.flags.writeable:
        t += 1.0
    if isinstance(p, np.ndarray) and p.flags.writeable:
        p += 1.0
    th1, P1 = _state(est)
    if not (np.array_equal(th0, th1) and np.array_equal(P0, P1)):
        return _fail("writing to the returned theta/P arrays changed the estimator (return copies)")
    return True, ""


def _check_predict(est: Any, rng: np.random.Generator) -> tuple[bool, str]:
    probe = _Probe(est, rng)
    th = np.asarray(est.theta, dtype=float)
    for _ in range(5):
        phi = probe.phi()
        out = est.predict(phi)
        mean, var = float(out[0]), float(out[1])
        want = float(phi @ th)
        if not (math.isfinite(mean) and math.isfinite(var)):
            return _fail(f"non-finite prediction {out!r}")
        if abs(mean - want) > 1e-9 * (abs(want) + float(np.abs(phi * th).sum()) + 1e-300):
            return _fail(f"mean {mean!r} != phi . theta = {want!r}")
        if var < 0:
            return _fail(f"negative variance {var!r}")
    return True, ""


def _check_update_result(est: Any, rng: np.random.Generator) -> tuple[bool, str]:
    phi = _Probe(est, rng).phi()
    y = float(est.predict(phi)[0]) * 1.01 + 1e-3
    res = est.update(phi, y, 1.0)
    acc = getattr(res, "accepted", None)
    if not isinstance(acc, (bool, np.bool_)):
        return _fail(f"update returned {type(res).__name__} without a boolean 'accepted'")
    return True, ""


def _check_inputs_untouched(est: Any, rng: np.random.Generator) -> tuple[bool, str]:
    phi = _Probe(est, rng).phi()
    keep = phi.copy()
    est.predict(phi)
    est.update(phi, float(phi @ np.asarray(est.theta)) * 1.01 + 1e-3, 1.0)
    if not np.array_equal(phi, keep):
        return _fail("the regressor passed in was modified")
    return True, ""


def _check_rejects(est: Any, rng: np.random.Generator) -> tuple[bool, str]:
    probe = _Probe(est, rng)
    good = probe.phi()
    bad_phi = good.copy()
    bad_phi[0] = math.nan
    cases = [
        ("NaN regressor", bad_phi, 1.0, 1.0),
        ("inf measurement", good, math.inf, 1.0),
        ("NaN measurement", good, math.nan, 1.0),
        ("zero variance", good, 1.0, 0.0),
        ("negative variance", good, 1.0, -1.0),
        ("NaN variance", good, 1.0, math.nan),
    ]
    for label, phi, y, r in cases:
        before = _state(est)
        try:
            out = est.update(phi, y, r)
            if getattr(out, "accepted", True):
                return _fail(f"{label} was accepted")
        except GbeError:
            pass
        after = _state(est)
        if not (np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1])):
            return _fail(f"{label} changed theta or P")
    return True, ""


def _check_learns(est: Any, rng: np.random.Generator) -> tuple[bool, str]:
    probe = _Probe(est, rng)
    th_true = 1.05 * np.asarray(est.theta, dtype=float)
    test = probe.phi(20)

    def err() -> float:
        pred = np.array([float(est.predict(p)[0]) for p in test])
        return float(np.mean(np.abs(pred - test @ th_true)))

    e0 = err()
    if e0 == 0:
        return _fail("all-zero prior: cannot judge learning")
    for _ in range(200):
        phi = probe.phi()
        y = float(phi @ th_true)
        est.update(phi, y, 1e-6 * (1.0 + float(phi @ np.asarray(est.P) @ phi)))
    th, P = _state(est)
    if not np.all(np.isfinite(th)) or not _spd(P):
        return _fail("theta non-finite or P not positive semi-definite after 200 updates")
    e1 = err()
    if not e1 <= 0.5 * e0:
        return _fail(f"prediction error only fell from {e0:.4g} to {e1:.4g} on data 5% above the prior")
    return True, ""


def _check_advance(est: Any, rng: np.random.Generator) -> tuple[bool, str]:
    adv = getattr(est, "advance", None)
    if adv is None:
        return True, "no advance (process noise, if any, per update)"
    if not callable(adv):
        return _fail("advance is not callable")
    phi = _Probe(est, rng).phi()
    est.update(phi, float(phi @ np.asarray(est.theta)) * 1.01 + 1e-3, 1.0)  # some state to advance
    th0, P0 = _state(est)
    adv(0.0)
    th, P = _state(est)
    if not (np.allclose(th, th0, rtol=1e-12, atol=0) and np.allclose(P, P0, rtol=1e-12, atol=0)):
        return _fail("advance(0) changed theta or P")
    for bad in (-1.0, math.nan):
        try:
            adv(bad)
            return _fail(f"advance({bad}) was accepted")
        except GbeError:
            pass
        th, P = _state(est)
        if not (np.array_equal(th, th0) and np.array_equal(P, P0)):
            return _fail(f"advance({bad}) changed theta or P")
    adv(1.0)
    th, P = _state(est)
    scale = float(np.abs(th0).max()) or 1.0
    if not np.allclose(th, th0, rtol=1e-9, atol=1e-12 * scale):
        return _fail("advance(1) moved theta")
    dP = 0.5 * ((P - P0) + (P - P0).T)
    eig = np.linalg.eigvalsh(dP)
    if eig.min() < -1e-9 * max(float(np.abs(P0).max()), 1e-300):
        return _fail("advance(1) shrank P")
    return True, ""


def _check_state_dict(est: Any, rng: np.random.Generator) -> tuple[bool, str]:
    phi = _Probe(est, rng).phi()
    est.update(phi, float(phi @ np.asarray(est.theta)) * 1.01, 1.0)
    try:
        json.dumps(est.state_dict(), allow_nan=False)
    except (TypeError, ValueError) as exc:
        return _fail(f"state_dict() is not JSON-serialisable ({exc})")
    return True, ""


def _check_restore(est: Any, rng: np.random.Generator) -> tuple[bool, str]:
    restore = getattr(type(est), "from_state_dict", None)
    if restore is None:
        return True, "no from_state_dict (checkpoints of this estimator cannot be resumed)"
    probe = _Probe(est, rng)
    phis = probe.phi(3)
    est.update(phis[0], float(phis[0] @ np.asarray(est.theta)) * 1.01, 1.0)
    other = restore(json.loads(json.dumps(est.state_dict())))
    a, b = _state(est), _state(other)
    if not (np.allclose(a[0], b[0], rtol=1e-12, atol=0) and np.allclose(a[1], b[1], rtol=1e-12, atol=0)):
        return _fail("restored theta/P differ")
    for phi in phis[1:]:
        y = float(phi @ a[0]) * 1.02
        est.update(phi, y, 1.0)
        other.update(phi, y, 1.0)
    if not np.allclose(_state(est)[0], _state(other)[0], rtol=1e-12, atol=0):
        return _fail("a restored copy does not continue with the same estimates")
    return True, ""
