"""`gbe fit` and a replay's own fit of ``--vehicle`` train with the same default sizes per plant."""

import pytest
from cli_run import gbe

import gbe_filters.fit.training as training
from gbe_filters.fit.training import DEFAULT_SIZES
from gbe_filters.replay.config import fitted_vehicle_model


class _Stop(BaseException):
    """Raised by the stand-in fit: the configuration is all the test needs."""


def _fit_config(monkeypatch, call) -> training.TrainingConfig:
    seen = {}

    def stand_in(cfg, *args, **kwargs):
        seen["cfg"] = cfg
        raise _Stop

    monkeypatch.setattr(training, "fit_model", stand_in)
    with pytest.raises(_Stop):
        call()
    return seen["cfg"]


@pytest.mark.parametrize(
    ("vehicle", "plant"), [("zoe-ze50", "physics"), ("fastsim:2016 Nissan Leaf 30 kWh thrml", "fastsim")]
)
def test_replay_fits_a_vehicle_with_gbe_fits_default_sizes(monkeypatch, capsys, tmp_path, vehicle, plant):
    if plant == "fastsim":
        pytest.importorskip("fastsim")
    # before: a replay's --vehicle fastsim:NAME fitted 400 x 50 = 20,000 FASTSim cruises (~12 min), gbe fit 1,440
    replay_cfg = _fit_config(monkeypatch, lambda: fitted_vehicle_model.__wrapped__(vehicle, use_cache=False))
    fit_cfg = _fit_config(
        monkeypatch, lambda: gbe(capsys, "fit", "--vehicle", vehicle, "--out", tmp_path / "m.json", "--quiet")
    )
    assert replay_cfg.plant == fit_cfg.plant == plant
    assert (
        (replay_cfg.n_sets, replay_cfg.n_points) == (fit_cfg.n_sets, fit_cfg.n_points) == DEFAULT_SIZES[plant]
    )
    assert DEFAULT_SIZES["fastsim"][0] * DEFAULT_SIZES["fastsim"][1] < 2000  # about a minute of cruises
