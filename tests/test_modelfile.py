"""Model file: exact round trip, malformed files, shipped default = gbe fit defaults."""

import functools
import json
from pathlib import Path

import numpy as np
import pytest

from gbe_filters.errors import InputError, ModelFileError
from gbe_filters.fit.training import TrainingConfig, fit_model
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.modelfile import model_to_dict


@pytest.fixture(scope="module")
def model():
    return fit_model(TrainingConfig(n_sets=40, n_points=20, seed=1))


def test_round_trip_exact(model, tmp_path):
    p = tmp_path / "m.json"
    model.save(p)
    back = GreyBoxModel.load(p)
    for r in ("main", "tail"):
        np.testing.assert_array_equal(back.theta[r], model.theta[r])
        np.testing.assert_array_equal(back.cov[r], model.cov[r])
    assert back.metadata == json.loads(json.dumps(model.metadata))
    assert back.hysteresis_ms == model.hysteresis_ms


@pytest.mark.parametrize(
    "mutate, msg",
    [
        (lambda d: d.update(schema_version=99), "unknown model schema version"),
        (lambda d: d.update(format="other"), "format"),
        (lambda d: d["regimes"].pop("tail"), "regimes"),
        (lambda d: d["regimes"]["main"]["theta"].pop("b0_1"), "theta names"),
        (lambda d: d["regimes"]["main"]["theta"].update(b0_1="x"), "non-numeric"),
        (lambda d: d["regimes"]["main"].update(cov=[[1.0]]), "cov must be"),
        (lambda d: d["regimes"]["main"]["cov"][0].__setitem__(1, 5.0), "symmetric"),
        (lambda d: d.update(param_names=["a"]), "param_names"),
        (lambda d: d.update(unit_distance_m=-1), "unit_distance_m"),
        (lambda d: d.update(wind_ms_max=20.0), "unknown key 'wind_ms_max' for schema 5"),
        (lambda d: d.update(a=1, b=2), "unknown key 'a' for schema 5 \\(and 1 more\\)"),
        (lambda d: d["regimes"]["main"].update(mean=[0.0]), "regime 'main': unknown key 'mean'"),
        (lambda d: d.update(link={"kinetic_scale": 1.0, "drag": 1.0}), "link: unknown key 'drag'"),
        (lambda d: d["vehicle"].update(colour="red"), "unknown vehicle field"),
        (lambda d: d.update(schema_version=1), "unknown key 'plant' for schema 1"),
    ],
)
def test_malformed(model, tmp_path, mutate, msg):
    d = model_to_dict(model)
    mutate(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(ModelFileError, match=msg):
        GreyBoxModel.load(p)


@pytest.mark.parametrize("raw", [b"", b"{", b"\xff\xfe\x00", b"[1, 2]", b"null", b"[" * 100000])
def test_garbage_files(tmp_path, raw):
    p = tmp_path / "g.json"
    p.write_bytes(raw)
    with pytest.raises(ModelFileError):
        GreyBoxModel.load(p)


def test_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match="cannot read"):
        GreyBoxModel.load(tmp_path / "nope.json")


def test_shipped_default_matches_gbe_fit_defaults():
    """The shipped model is what `gbe fit` makes with its defaults, to the accuracy the fit has.

    The fit's Kriging step picks its hyper-parameters by an argmin over a grid; another numpy, scipy or
    BLAS build changes the last bits, and where two grid points nearly tie the argmin can flip. The
    fitted θ then moves, but by a tiny fraction of its own standard error: the bound here is 1 % of the
    fit's stated uncertainty, σ_E = √(φᵀPφ) for energies and √P_ii for each θ_i (measured: 1.5e-5 σ on
    numpy 2.4.6 / scipy 1.17.1 against the shipped build). A last-bit comparison (rtol 1e-8) would test
    the machine, not the fit.
    """
    shipped = GreyBoxModel.default()
    fresh = fit_model(TrainingConfig())
    rng = np.random.default_rng(0)
    v, t, m, g, w = (
        rng.uniform(lo, hi, 500) for lo, hi in [(5, 44), (-20, 50), (1000, 1200), (-4, 4), (-20, 20)]
    )
    sigma = shipped.energy_std(v, t, m, g, w)
    assert np.all(sigma > 0)
    dev = np.abs(fresh.energy(v, t, m, g, w) - shipped.energy(v, t, m, g, w)) / sigma
    assert dev.max() <= 0.01, f"fit moved by {dev.max():.3g} of its own standard error"
    for r in ("main", "tail"):
        std = np.sqrt(np.diag(shipped.cov[r]))
        free = std > 0
        assert np.all(np.abs(fresh.theta[r] - shipped.theta[r])[free] <= 0.01 * std[free]), r
        np.testing.assert_array_equal(fresh.theta[r][~free], shipped.theta[r][~free])  # fixed by construction
        np.testing.assert_allclose(
            fresh.cov[r], shipped.cov[r], rtol=1e-3, atol=1e-6 * np.abs(shipped.cov[r]).max()
        )
    assert shipped.metadata["config"] == fresh.metadata["config"]
    assert shipped.tail_basis == TrainingConfig().tail_basis
    made = shipped.metadata["made_with"]  # which build made the shipped file
    assert set(made) >= {"gbe_filters", "python", "numpy", "scipy", "blas"} and all(made.values())


def test_tail_basis_round_trip_and_validation(model, tmp_path):
    from gbe_filters.model.greybox import GreyBoxModel as M

    sq = M(model.theta, model.cov, tail_basis="signed-square")
    p = tmp_path / "sq.json"
    sq.save(p)
    assert M.load(p).tail_basis == "signed-square"
    d = model_to_dict(model)
    d["tail_basis"] = "quartic"
    p.write_text(json.dumps(d))
    with pytest.raises(ModelFileError, match="tail_basis"):
        M.load(p)


GOLDEN = Path(__file__).parent / "data"


@functools.lru_cache(maxsize=2)
def _fit_at(settings: tuple) -> GreyBoxModel:
    return fit_model(TrainingConfig(**dict(settings)))


def _recorded_fit(model: GreyBoxModel) -> GreyBoxModel:
    """Today's fit at the training settings a (golden) model file's metadata records (each one TrainingConfig
    takes, but the vehicle: these are the paper's car), so that a changed default does not make an old file
    look wrong."""
    from dataclasses import fields

    known = {f.name for f in fields(TrainingConfig)} - {"params", "vehicle"}
    rec = {
        k: tuple(v) if isinstance(v, list) else v for k, v in model.metadata["config"].items() if k in known
    }
    return _fit_at(tuple(sorted(rec.items())))


def test_a_golden_file_of_every_schema_version_loads_and_predicts_as_the_fit_it_records():
    """Every schema version this release reads has a golden file, and each predicts as the fit it records.

    ``model_schema1.json`` (0.1.0's shipped default), ``model_schema2.json``, ``model_schema3.json``, ``model_schema4.json`` and ``model_schema5.json``
    are frozen copies of the default model as each version wrote it; a schema bump adds one.  Each is
    compared with today's fit at the training settings its metadata records, so that a changed default
    does not make an old file look wrong.
    """
    from gbe_filters.model.modelfile import READABLE_VERSIONS, SCHEMA_VERSION

    shipped = GreyBoxModel.default()
    assert (
        json.loads((GOLDEN.parent.parent / "gbe_filters" / "data" / "default_model.json").read_text())[
            "schema_version"
        ]
        == SCHEMA_VERSION
    )  # the shipped file is written by this version
    rng = np.random.default_rng(3)
    v, t, m, g, w = (
        rng.uniform(lo, hi, 200) for lo, hi in [(5, 44), (-20, 50), (1000, 1200), (-4, 4), (-20, 20)]
    )
    for ver in READABLE_VERSIONS:
        path = GOLDEN / f"model_schema{ver}.json"
        assert json.loads(path.read_text())["schema_version"] == ver
        old = GreyBoxModel.load(path)
        assert old.vehicle.name == "paper" and old.plant == "physics" and old.ranges == shipped.ranges
        ref = _recorded_fit(old)
        dev = np.abs(old.energy(v, t, m, g, w) - ref.energy(v, t, m, g, w)) / ref.energy_std(v, t, m, g, w)
        assert dev.max() <= 0.01, ver  # the same fit, made on another build (see the test above)


def test_a_schema_2_file_with_a_link_block_reads_it_as_schema_3(tmp_path):
    """Schema-2 files written before the bump could carry ``link``: it is read, not dropped."""
    d = json.loads((GOLDEN / "model_schema2.json").read_text())
    d["link"] = {"kinetic_scale": 1.1, "regen_scale": 0.9, "base_w": 300.0}
    p = tmp_path / "v2link.json"
    p.write_text(json.dumps(d))
    m = GreyBoxModel.load(p)
    assert m.link == d["link"]
    m.save(tmp_path / "v3.json")
    back = json.loads((tmp_path / "v3.json").read_text())
    assert back["schema_version"] == 5 and back["link"] == d["link"]


def test_schema_1_file_loads_as_the_paper_vehicle_and_predicts_as_the_fit_it_records():
    """A model file from before vehicles (schema 1, the previously shipped default) still loads."""
    old = GreyBoxModel.load(Path(__file__).parent / "data" / "model_schema1.json")
    assert old.vehicle.name == "paper" and old.plant == "physics"
    assert old.ranges == GreyBoxModel.default().ranges
    ref = _recorded_fit(old)
    rng = np.random.default_rng(3)
    v, t, m, g, w = (
        rng.uniform(lo, hi, 200) for lo, hi in [(5, 44), (-20, 50), (1000, 1200), (-4, 4), (-20, 20)]
    )
    dev = np.abs(old.energy(v, t, m, g, w) - ref.energy(v, t, m, g, w)) / ref.energy_std(v, t, m, g, w)
    assert dev.max() <= 0.01  # the same fit, made on another build (see the test above)


def test_a_device_law_needs_schema_4(tmp_path):
    """A vehicle with a device law in a schema-3 file is refused: its sub-parameters would be read as holding HVAC."""
    from gbe_filters.model.device import DeviceLaw
    from gbe_filters.model.hvac import HvacLaw

    law = DeviceLaw(setpoint_c=22.0, temperature_coeffs=(70.0, 0.0, 0.0, 1.0))
    model = GreyBoxModel.default()
    model.vehicle = model.vehicle.with_changes(hvac=HvacLaw("none"), device=law)
    d = model.to_dict()
    assert d["schema_version"] == 5 and GreyBoxModel.from_dict(d).vehicle.device == law
    d["schema_version"] = 3
    with pytest.raises(ModelFileError, match="vehicle.device needs schema 4 \\(the file says 3\\)"):
        GreyBoxModel.from_dict(d)


def test_an_air_density_law_needs_schema_5():
    """A vehicle with the ideal-gas air in a schema-4 file is refused: its drag terms would be read at constant air."""
    model = GreyBoxModel.default()
    model.vehicle = model.vehicle.with_changes(air_density_law="ideal-gas")
    d = model.to_dict()
    assert d["schema_version"] == 5 and d["vehicle"]["air_density_law"] == "ideal-gas"
    assert GreyBoxModel.from_dict(d).vehicle.air_density_law == "ideal-gas"
    assert "air_density_law" not in GreyBoxModel.default().to_dict()["vehicle"]  # constant: as before
    d["schema_version"] = 4
    with pytest.raises(ModelFileError, match="vehicle.air_density_law needs schema 5 \\(the file says 4\\)"):
        GreyBoxModel.from_dict(d)


@pytest.mark.parametrize(
    "theta, cov, words",
    [
        ({"main": np.full(21, np.nan)}, None, "missing 'tail'"),
        ("nan", None, "NaN or inf"),
        (np.zeros(3), None, "21 numbers"),
        (None, -np.eye(21), "negative variance"),
        (None, np.full((21, 21), np.nan), "NaN or inf"),
        (None, np.triu(np.ones((21, 21))), "symmetric"),
        ("x", None, "must be numbers"),
    ],
)
def test_parameters_given_in_python_are_checked_as_a_model_file_would_be(theta, cov, words):
    """GreyBoxModel(...), with_theta and with_parameters refuse NaN, a wrong size, a negative or asymmetric
    covariance with one InputError (they gave a NaN energy, a 0 std, a bare reshape ValueError or KeyError)."""
    m = GreyBoxModel.default()
    th = {r: m.theta[r].copy() for r in ("main", "tail")}
    cv = {r: m.cov[r].copy() for r in ("main", "tail")}
    if isinstance(theta, dict):
        with pytest.raises(InputError, match=words):
            GreyBoxModel(theta, {"main": np.eye(21)})
        return
    if isinstance(theta, str) and theta == "nan":
        th["main"][0] = np.nan
        theta = th["main"]
    for call in (
        lambda: m.with_theta("main", m.theta["main"] if theta is None else theta, cov),
        lambda: GreyBoxModel(
            {**th, "main": m.theta["main"] if theta is None else theta},
            {**cv, **({} if cov is None else {"main": cov})},
        ),
    ):
        with pytest.raises(InputError, match=words):
            call()


def test_a_router_refuses_a_covariance_that_is_not_one():
    from gbe_filters.drivers.sumo_net import bundled_net_path
    from gbe_filters.router import Network, Router

    m = GreyBoxModel.default()
    r = Router(Network.from_sumo(bundled_net_path()), m)
    before = r.route("a0b0", "f5e5").energy_std_j
    for bad in (np.full((21, 21), np.nan), -np.eye(21)):
        with pytest.raises(InputError, match="cov"):
            r.update_model(m.theta["main"], cov=bad)
    assert r.route("a0b0", "f5e5").energy_std_j == before  # the router's model is as it was
    with pytest.raises(InputError, match="unknown regime"):
        m.theta_dict("foo")


def test_a_distance_must_be_a_finite_positive_length():
    """energy/energy_std(distance=...): NaN, 0, negative or text were a NaN, a negative energy and std, or a bare
    ValueError; an array of distances goes with an array of speeds."""
    m = GreyBoxModel.default()
    for bad in (float("nan"), 0.0, -5.0, "1km", [500.0, -1.0]):
        for f in (m.energy, m.energy_std):
            with pytest.raises(InputError, match="distance"):
                f(20.0, 15.0, 1100.0, 0.0, 0.0, distance=bad)
    both = m.energy([20.0, 30.0], 15.0, 1100.0, 0.0, 0.0, distance=[500.0, 1000.0])
    one = m.energy([20.0, 30.0], 15.0, 1100.0, 0.0, 0.0)
    np.testing.assert_allclose(both, one * [1.0, 2.0], rtol=1e-12)


@pytest.mark.parametrize(
    "env, words",
    [
        ((20, 15, -1100, 0, 0), "mass"),
        ((20, 15, 0, 0, 0), "mass"),
        ((20, 15, 1100, 90, 0), "grade"),
        ((20, -300, 1100, 0, 0), "absolute zero"),
    ],
)
def test_what_no_extrapolation_can_mean_is_refused_even_when_allowed(env, words):
    """allow_extrapolation=True evaluates outside the training ranges, not a car of negative mass or a wall."""
    with pytest.raises(InputError, match=words):
        GreyBoxModel.default().energy(*env, allow_extrapolation=True)


def test_training_settings_a_model_file_could_not_hold_are_refused():
    """fit_model with a negative unit distance wrote a model it could not load; a text seed was a numpy error."""
    for kw, words in (
        ({"unit_distance_m": -1.0}, "unit_distance_m"),
        ({"seed": "x"}, "seed"),
        ({"seed": -1}, "seed"),
    ):
        with pytest.raises(InputError, match=words):
            fit_model(TrainingConfig(n_sets=16, n_points=6, **kw))


def test_the_api_entry_points_name_the_object_they_need():
    """OnlineModel(None), OnlineModel("model.json"), OnlineModel(model, {...}) and Router("net.xml.gz", model)
    were AttributeErrors from deep inside; each is one InputError saying what to pass."""
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.router import Router

    m = GreyBoxModel.default()
    for call, words in (
        (lambda: OnlineModel(None), "GreyBoxModel.load"),
        (lambda: OnlineModel("model.json"), "GreyBoxModel.load"),
        (lambda: OnlineModel(m, {"estimator": "rls"}), "OnlineConfig"),
        (lambda: Router("net.xml.gz", m), "Network.from_sumo"),
    ):
        with pytest.raises(InputError, match=words):
            call()


def test_distances_that_do_not_go_with_the_speeds_and_covariances_within_rounding():
    m = GreyBoxModel.default()
    for bad in (
        [100.0, 200.0],
        [[100.0], [200.0]],
    ):  # 2 distances for 3 speeds; a (2, 1) that would broadcast
        with pytest.raises(InputError, match="does not go with"):
            m.energy([15.0, 20.0, 25.0], 15.0, 1100.0, 0.0, 0.0, distance=bad)
    cov = m.cov["main"].copy()
    cov[20, 20] = -1e-20  # a rounding's negative next to variances of order 1e4: accepted
    assert m.with_theta("main", m.theta["main"], cov).cov["main"][20, 20] == -1e-20
    cov[20, 20] = -1e-3 * np.abs(cov).max()
    with pytest.raises(InputError, match="negative variance"):
        m.with_theta("main", m.theta["main"], cov)
    assert (
        fit_model(TrainingConfig(n_sets=64, n_points=6, unit_distance_m=np.int64(500))).unit_distance_m
        == 500.0
    )


def test_more_api_boundaries_are_one_error(tmp_path):
    """A regime name, a speeds array of the wrong length and an online state JSON cannot hold were a KeyError,
    a numpy broadcast error and a JSON TypeError; nothing is written for the last."""
    from gbe_filters.drivers.sumo_net import bundled_net_path
    from gbe_filters.errors import ModelFileError
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.router import Network, Router

    m = GreyBoxModel.default()
    om = OnlineModel(m, estimator="rls")
    with pytest.raises(InputError, match="unknown regime"):
        om.theta("foo")
    with pytest.raises(InputError, match="unknown regime"):
        om.update_regressor("foo", np.ones(21), 1.0)
    assert om.n_segments == 0 and om.distance_km == 0.0  # nothing advanced or counted
    r = Router(Network.from_sumo(bundled_net_path()), m)
    route = r.route("a0b0", "f5e5")
    with pytest.raises(InputError, match="one per edge"):
        r.score(route.edges, speeds=np.ones(2))
    out = tmp_path / "m.json"
    with pytest.raises(ModelFileError, match="not written"):
        m.save(out, online_state={"x": object()})
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_a_segmenter_chunk_a_distance_and_a_model_path_of_the_wrong_kind_are_one_error():
    """Segmenter().push(None), OnlineModel.advance("x") and GreyBoxModel.load(None) were an AttributeError, a
    ValueError and a TypeError from inside."""
    from gbe_filters.drivers.segmenter import Segmenter
    from gbe_filters.errors import ModelFileError
    from gbe_filters.filters.online import OnlineModel

    with pytest.raises(InputError, match="takes Telemetry"):
        Segmenter().push(None)
    om = OnlineModel(GreyBoxModel.default(), estimator="rls")
    with pytest.raises(InputError, match="distance must be a number"):
        om.advance("x")
    assert om.distance_km == 0.0
    with pytest.raises(ModelFileError, match="named by a path"):
        GreyBoxModel.load(None)


def test_in_range_and_regime_of_refuse_what_is_not_a_number():
    m = GreyBoxModel.default()
    with pytest.raises(InputError, match="not numeric"):
        m.in_range("x", 0.0, 1500.0, 0.0, 0.0)
    with pytest.raises(InputError, match="do not broadcast"):
        m.in_range(np.ones(2), np.zeros(3), 1500.0, 0.0, 0.0)
    assert m.in_range([10.0, np.nan], 20.0, 1100.0, 0.0, 0.0).tolist() == [True, False]  # NaN is outside
    for bad in ("x", float("nan"), None):  # NaN was "main"
        with pytest.raises(InputError, match="wind must be a finite number"):
            m.regime_of(bad)
    assert m.regime_of(-15.0) == "tail" and m.regime_of(np.float64(0.0)) == "main"
