"""A user-written estimator plugs into every path: check_estimator, OnlineModel, compare, replay, stream.

``TextbookKF`` (``textbook_kf.py``) is what a third party would write: a plain Kalman filter
on the sub-parameters with the five protocol members (and ``from_state_dict``
to resume checkpoints), nothing inherited from the library.
"""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest
from can_fixtures import write_log
from textbook_kf import TextbookKF

from gbe_filters.compare import compare_estimators
from gbe_filters.errors import EstimatorCheckError, InputError
from gbe_filters.filters import (
    RLS,
    FrozenPrior,
    KalmanEstimator,
    UpdateResult,
    check_estimator,
    prior_from_model,
)
from gbe_filters.filters.online import OnlineModel
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.replay.config import ReplayConfig
from gbe_filters.replay.logreplay import replay_logs
from gbe_filters.replay.stream import StreamConfig, stream


@pytest.fixture(scope="module")
def model() -> GreyBoxModel:
    return GreyBoxModel.default()


def factory(model: GreyBoxModel, regime: str, settings=None) -> TextbookKF:
    """The one factory signature: (model, regime, settings) -> estimator."""
    theta0, P0, _ = prior_from_model(model, regime)
    return TextbookKF(theta0, P0)


def test_builtin_and_user_estimators_pass_check_estimator(model):
    for make in (
        lambda: factory(model, "main"),
        lambda: RLS.from_model(model, forgetting=0.9999),
        lambda: KalmanEstimator.from_model(model, process_noise_rel=1e-4),
    ):
        rep = check_estimator(make)
        assert rep.passed and rep.n_params == 21, str(rep)
    assert check_estimator(FrozenPrior.from_model(model), learns=False).passed
    with pytest.raises(EstimatorCheckError, match="learns"):  # a frozen prior does not learn
        check_estimator(FrozenPrior.from_model(model))


class _Missing(TextbookKF):
    state_dict = None  # type: ignore[assignment]


class _WrongMean(TextbookKF):
    def predict(self, phi):
        m, v = super().predict(phi)
        return m * 1.01, v


class _TakesNaN(TextbookKF):
    def update(self, phi, y, noise_var=None):
        self._theta = self._theta + np.nan_to_num(np.asarray(phi, dtype=float) * 0.0 + float("nan"))
        return UpdateResult(True, 0.0, 1.0)


class _Shares(TextbookKF):
    @property
    def theta(self) -> np.ndarray:
        return self._theta


class _Lazy(TextbookKF):
    def update(self, phi, y, noise_var=None):
        return UpdateResult(True, 0.0, 1.0)


@pytest.mark.parametrize(
    "cls, check",
    [
        (_Missing, "members"),
        (_WrongMean, "predict"),
        (_TakesNaN, "rejects_bad_input"),
        (_Shares, "state_not_shared"),
        (_Lazy, "learns"),
    ],
)
def test_check_estimator_names_what_is_broken(model, cls, check):
    theta0, P0, _ = prior_from_model(model, "main")
    rep = check_estimator(lambda: cls(theta0, P0), raise_on_failure=False)
    assert check in rep.failed, str(rep)
    with pytest.raises(EstimatorCheckError, match=check):
        check_estimator(lambda: cls(theta0, P0))


def test_online_model_takes_a_factory_an_instance_or_a_mapping(model):
    om = OnlineModel(model, estimator=factory)
    assert om.estimator == "custom" and isinstance(om.estimators["tail"], TextbookKF)
    single = OnlineModel(model, estimator=factory(model, "main"))
    assert isinstance(single.estimators["main"], TextbookKF) and isinstance(
        single.estimators["tail"], FrozenPrior
    )
    mapped = OnlineModel(model, estimator={"main": factory(model, "main"), "tail": factory(model, "tail")})
    assert all(isinstance(e, TextbookKF) for e in mapped.estimators.values())
    with pytest.raises(InputError, match="protocol"):
        OnlineModel(model, estimator=lambda m, r, s: object())
    with pytest.raises(InputError, match="sub-parameters"):
        OnlineModel(model, estimator=lambda m, r, s: TextbookKF(np.zeros(3), np.eye(3)))


def test_compare_estimators_runs_a_user_estimator(model):
    res = compare_estimators(
        {"mine": factory, "rls": "rls"},
        "fig6",
        model=model,
        n_segments=20,
        seed=0,
    )
    mine, rls = res.runs["mine"], res.runs["rls"]
    assert mine.final_rel_error < 0.5 * res.frozen_errors[-1]
    assert mine.stats["n_updated"] == 20 and mine.stats["estimators"]["main"]["n_updates"] == 20
    assert abs(mine.final_rel_error - rls.final_rel_error) < 0.01  # an unsaturated KF on fig6: same league


def test_state_of_a_user_estimator_resumes_exactly(model):
    rng = np.random.default_rng(3)
    om = OnlineModel(model, estimator=factory)
    v = rng.uniform(8, 30, 40)
    e = 1.02 * model.energy(v, 15.0, 1100.0, 0.0, 2.0)
    for k in range(20):
        om.update_values(v[k], 15.0, 1100.0, 0.0, 2.0, e[k])
    back = OnlineModel.from_state_dict(json.loads(json.dumps(om.state_dict())), estimator=factory)
    for k in range(20, 40):
        om.update_values(v[k], 15.0, 1100.0, 0.0, 2.0, e[k])
        back.update_values(v[k], 15.0, 1100.0, 0.0, 2.0, e[k])
    assert np.array_equal(om.theta("main"), back.theta("main"))
    assert back.estimators["main"].seen == 40


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return write_log(tmp_path_factory.mktemp("plugin") / "drive.log", duration_s=900.0, seed=5)


def test_replay_logs_runs_a_user_estimator(log):
    mine = replay_logs([log], ReplayConfig(), estimator=factory)
    rls = replay_logs([log], ReplayConfig())
    s, r = mine.summary, rls.summary
    assert s["estimator"] == "custom" and isinstance(mine.online.estimators["main"], TextbookKF)
    assert s["segments"] == r["segments"] > 10 and s["segments_updated"] == r["segments_updated"] > 5
    assert s["distance_m"] == r["distance_m"] and s["energy_out_j"] == r["energy_out_j"]
    assert mine.online.estimators["main"].seen == s["segments_updated"]
    assert s["mean_abs_rel_error"] < 0.05


def test_stream_runs_a_user_estimator_from_a_live_bus(log):
    from gbe_filters.drivers.bus import open_bus
    from gbe_filters.replay.playback import iter_messages, play

    channel = "gbe-plugin-stream"
    rx = open_bus("virtual", channel)
    tx = open_bus("virtual", channel, preserve_timestamps=True)
    producer = threading.Thread(
        target=lambda: (play(tx, iter_messages(log), speed=0.0), tx.shutdown()), daemon=True
    )
    producer.start()
    try:
        res = stream(
            StreamConfig(interface="virtual", channel=channel),
            estimator=factory,
            bus=rx,
            until=lambda: not producer.is_alive(),
        )
    finally:
        producer.join(timeout=30)
        rx.shutdown()
    ref = replay_logs([log], ReplayConfig(), estimator=factory).summary
    assert res.failure is None and res.frames_received == ref["frames"]
    assert (
        res.summary["segments"] == ref["segments"]
        and res.summary["segments_updated"] == ref["segments_updated"]
    )
    assert res.online.estimators["main"].theta == pytest.approx(
        replay_logs([log], ReplayConfig(), estimator=factory).online.estimators["main"].theta, rel=1e-12
    )


def test_check_estimator_takes_the_one_factory_signature_and_reports_a_factory_that_raises():
    """``check_estimator(factory)`` with factory(model, regime, settings), as everywhere else (it was a bare
    TypeError); a factory that raises is a failed check, not a traceback from inside it."""
    assert check_estimator(factory).passed
    assert check_estimator(lambda: factory(GreyBoxModel.default(), "main", None)).passed  # zero-argument form

    def broken(model, regime, settings):
        raise ZeroDivisionError("no table")

    rep = check_estimator(broken, raise_on_failure=False)
    assert not rep.passed and "factory raised ZeroDivisionError: no table" in rep.results["members"][1]
    with pytest.raises(EstimatorCheckError, match="factory raised"):
        check_estimator(broken)


def test_check_estimator_passes_settings_as_onlinemodel_does_and_names_a_wrong_signature():
    """A factory reading ``settings.forgetting`` works in OnlineModel: check_estimator gives it the default
    EstimatorSettings, not None.  A two-argument factory is reported as a wrong signature."""

    def reads_settings(model, regime, settings):
        assert 0 < settings.forgetting <= 1
        return factory(model, regime, settings)

    assert check_estimator(reads_settings).passed
    rep = check_estimator(lambda model, regime: factory(model, regime), raise_on_failure=False)
    assert (
        not rep.passed
        and "takes neither (model, regime, settings) nor no argument" in rep.results["members"][1]
    )
