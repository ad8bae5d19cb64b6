"""The model's tail basis travels through the online path (predictions, current_model)."""

import numpy as np

from gbe_filters.filters.online import OnlineModel
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.segment import Segment


def test_signed_square_model_online_round_trip():
    base = GreyBoxModel.default()
    th = dict(base.theta)
    th["tail"] = th["tail"].copy()
    th["tail"][20] = 61.0  # a visible tail term
    model = GreyBoxModel(th, base.cov, tail_basis="signed-square")
    seg = Segment(
        distance_m=500,
        duration_s=500 / 6.0,
        speed_ms=6.0,
        energy_j=1e5,
        temperature_c=15,
        mass_kg=1100,
        grade_deg=0,
        wind_ms=-15.0,
    )
    online = OnlineModel(model, estimator="rls")
    mean, _ = online.predict(seg)
    assert np.isclose(mean, float(model.energy(6.0, 15, 1100, 0, -15.0)), rtol=1e-12)
    cubic = GreyBoxModel(th, base.cov)
    assert not np.isclose(mean, float(cubic.energy(6.0, 15, 1100, 0, -15.0)), rtol=1e-3)
    online.update(seg)
    assert online.current_model().tail_basis == "signed-square"


def test_signed_square_paper_path_removes_its_own_tail_term():
    """Paper path (eq 17): the fixed tail term taken out before Kriging is the model's own g(v_r)."""
    base = GreyBoxModel.default()
    th = dict(base.theta)
    th["tail"] = th["tail"].copy()
    th["tail"][20] = 61.0
    model = GreyBoxModel(th, base.cov, tail_basis="signed-square")
    env = {"temperature_c": 15.0, "mass_kg": 1100.0, "grade_deg": 0.0, "wind_ms": -15.0}
    online = OnlineModel(model, estimator="rls", update_path="paper", paper_batch=20)
    speeds = np.linspace(6.0, 40.0, 20)
    for v in speeds:  # exact data of the model itself: the refit must leave it where it is
        e = float(model.energy(v, *env.values()))
        online.update(Segment(500.0, 500.0 / v, v, e, **env))
    assert online.n_refits == 1 and online.estimators["tail"].n_updates == 4
    grid = np.linspace(5.0, 44.0, 40)
    truth = model.energy(grid, *env.values())
    err = np.abs(online.current_model().energy(grid, *env.values()) / truth - 1.0).max()
    assert err < 1e-3


def test_compare_refuses_an_estimator_on_a_differently_structured_model():
    import pytest

    from gbe_filters.compare import compare_estimators
    from gbe_filters.errors import InputError

    base = GreyBoxModel.default()
    other = GreyBoxModel(base.theta, base.cov, tail_basis="signed-square")
    with pytest.raises(InputError, match="tail basis"):
        compare_estimators({"x": OnlineModel(other)}, "fig6", model=base, n_segments=5)
    res = compare_estimators({"x": OnlineModel(other)}, "fig6", model=other, n_segments=5)
    assert res.to_dict()["estimators"]["x"]["final_rel_error"] < 0.02
