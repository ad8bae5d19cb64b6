"""A third-party estimator installed as its own package is a ``--estimator NAME`` choice everywhere.

The test writes a small package (``gbe_textbook_kf``) in a temporary folder,
declares its estimators in the ``gbe_filters.estimators`` entry-point group,
installs it with pip into a folder of its own and runs ``gbe`` with that folder
on the path: the kinds are listed in ``--help``, run in ``gbe replay`` and
``gbe compare``, and every broken plug-in is refused with one line (exit 2).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from gbe_filters.errors import EstimatorError, InputError
from gbe_filters.filters import RLS, registry
from gbe_filters.filters.online import OnlineModel
from gbe_filters.model.greybox import GreyBoxModel

SAMPLE = Path(__file__).resolve().parents[1] / "gbe_filters" / "data" / "sample_drive.log.gz"

PLUGIN = '''
"""A third party's estimators for gbe-filters."""
from gbe_filters.filters import UpdateResult, prior_from_model

from . import kf


class TextbookKF(kf.TextbookKF):
    """Textbook Kalman filter on the sub-parameters (no process noise)."""

    @classmethod
    def from_model(cls, model, regime, settings):
        theta0, P0, _ = prior_from_model(model, regime)
        return cls(theta0, P0)


def frozen(model, regime, settings):
    """A factory function: the prior, never updated by this plug-in's rule."""
    est = TextbookKF.from_model(model, regime, settings)
    est.update = lambda phi, y, noise_var=None: UpdateResult(False, float("nan"), float("nan"), reason="frozen")
    return est


class FailsAdvance(TextbookKF):
    """An estimator whose advance() has a bug."""

    def advance(self, distance_km):
        raise RuntimeError("drift table missing")


class TwoArgs(TextbookKF):
    """A factory of the old signature (model, regime)."""

    @classmethod
    def from_model(cls, model, regime):
        return super().from_model(model, regime, None)
'''

ENTRY_POINTS = {
    "textbook-kf": "gbe_textbook_kf:TextbookKF",
    "textbook-frozen": "gbe_textbook_kf:frozen",
    "fails-advance": "gbe_textbook_kf:FailsAdvance",
    "two-args": "gbe_textbook_kf:TwoArgs",
    "not-importable": "gbe_textbook_kf.nowhere:Thing",
    "rls": "gbe_textbook_kf:TextbookKF",  # may not shadow the built-in
}


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory) -> Path:
    """The plug-in package built and installed (pip, no dependencies) into a folder of its own."""
    src = tmp_path_factory.mktemp("plugin-src")
    (src / "gbe_textbook_kf").mkdir()
    (src / "gbe_textbook_kf" / "__init__.py").write_text(PLUGIN)
    shutil.copy(Path(__file__).with_name("textbook_kf.py"), src / "gbe_textbook_kf" / "kf.py")
    eps = "\n".join(f'"{k}" = "{v}"' for k, v in ENTRY_POINTS.items())
    (src / "pyproject.toml").write_text(
        textwrap.dedent(
            """\
            [build-system]
            requires = ["setuptools>=61"]
            build-backend = "setuptools.build_meta"

            [project]
            name = "gbe-textbook-kf"
            version = "0.1"

            [tool.setuptools]
            packages = ["gbe_textbook_kf"]

            [project.entry-points."gbe_filters.estimators"]
            """
        )
        + eps
        + "\n"
    )
    target = tmp_path_factory.mktemp("plugin-site")
    cmd = [sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "-q"]
    p = subprocess.run([*cmd, "--target", str(target), str(src)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert list(target.glob("gbe_textbook_kf-0.1.dist-info/entry_points.txt"))
    return target


def gbe(plugin_path: Path, *args: str) -> subprocess.CompletedProcess:
    path = [str(plugin_path), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}  # no empty entry: it would add the cwd
    return subprocess.run(
        [sys.executable, "-m", "gbe_filters.replay", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )


def test_installed_plugin_is_listed_and_runs_in_gbe_replay_and_gbe_compare(plugin_path):
    helptext = gbe(plugin_path, "replay", "--help")
    assert helptext.returncode == 0, helptext.stderr
    assert "textbook-kf" in helptext.stdout and "textbook-frozen" in helptext.stdout
    assert "not-importable" in helptext.stdout  # listed without importing; refused when chosen (below)

    runs = {}
    for kind in ("textbook-kf", "textbook-frozen", "rls"):
        p = gbe(
            plugin_path,
            "replay",
            "--profile",
            "gbe-sim",
            "--estimator",
            kind,
            "--json",
            "--quiet",
            str(SAMPLE),
        )
        assert p.returncode == 0, p.stderr
        runs[kind] = json.loads(p.stdout)
    kf, frozen, rls = runs["textbook-kf"], runs["textbook-frozen"], runs["rls"]
    assert kf["estimator"] == "textbook-kf" and kf["segments"] == rls["segments"] > 10
    assert kf["segments_updated"] == kf["segments"] and frozen["segments_updated"] == 0
    assert kf["theta"] != frozen["theta"]  # the plug-in's updates moved theta; the frozen one did not
    assert kf["mean_abs_rel_error"] < 0.05

    cmp = gbe(plugin_path, "compare", "--estimators", "textbook-kf,rls", "--segments", "40", "--json")
    assert cmp.returncode == 0, cmp.stderr
    res = json.loads(cmp.stdout)
    runs = res["estimators"]
    assert set(runs) == {"textbook-kf", "rls"} and runs["textbook-kf"]["n_updated"] == 40
    assert runs["textbook-kf"]["final_rel_error"] < 0.5 * res["frozen_final_rel_error"]


@pytest.mark.parametrize(
    "kind, message",
    [
        ("fails-advance", "FailsAdvance.advance"),
        ("two-args", "cannot be called as factory(model, regime, settings)"),
        ("not-importable", "cannot be loaded"),
        ("no-such-kind", "invalid choice"),
    ],
)
def test_broken_plugins_are_refused_with_one_line(plugin_path, kind, message):
    p = gbe(plugin_path, "replay", "--profile", "gbe-sim", "--estimator", kind, "--json", str(SAMPLE))
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip() and "WARNING" not in ln]
    assert message in lines[-1] and "Traceback" not in p.stderr, p.stderr


def test_plugin_cannot_shadow_a_builtin_in_process(plugin_path, monkeypatch):
    monkeypatch.syspath_prepend(str(plugin_path))
    monkeypatch.setattr(registry, "_PLUGIN_FAILURES", {})
    assert registry.describe_kinds()["rls"] == registry.BUILTIN_KINDS["rls"]
    assert "textbook-kf" in registry.estimator_kinds()
    om = OnlineModel(GreyBoxModel.default(), estimator="rls")
    assert isinstance(om.estimators["main"], RLS)


@pytest.fixture
def own_registry(monkeypatch):
    """The registry as a session starts it: registrations here do not leak into other tests."""
    registry._load_builtin()
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))


def _rls(model, regime, settings):
    return RLS.from_model(model, regime)


def test_registering_an_existing_name_is_an_error_unless_replace(own_registry):
    registry.register_estimator("my-rls", _rls, "my RLS")
    with pytest.raises(InputError, match="already registered"):
        registry.register_estimator("my-rls", _rls, "again")
    for replace in (False, True):  # replace=True replaced the library's RLS for the whole process
        with pytest.raises(InputError, match="'rls' is one of the library's own"):
            registry.register_estimator("rls", _rls, "a silent replacement of the built-in", replace=replace)
    assert isinstance(OnlineModel(GreyBoxModel.default(), estimator="rls").estimators["main"], RLS)
    registry.register_estimator("my-rls", _rls, "replaced", replace=True)
    assert registry.describe_kinds()["my-rls"] == "replaced"
    om = OnlineModel(GreyBoxModel.default(), estimator="my-rls")
    assert om.estimator == "my-rls" and isinstance(om.estimators["main"], RLS)
    for bad in ("custom", "paper", "", "two words", 3):
        with pytest.raises(InputError, match="name"):
            registry.register_estimator(bad, _rls, "bad name")


def test_one_factory_signature_and_a_wrong_one_is_one_line(own_registry):
    from gbe_filters.compare import compare_estimators

    old = lambda model, regime: _rls(model, regime, None)  # noqa: E731 - the pre-0.x two-argument factory
    with pytest.raises(InputError, match=r"factory\(model, regime, settings\)"):
        registry.register_estimator("old-style", old, "two arguments")
    with pytest.raises(InputError, match=r"factory\(model, regime, settings\)"):
        OnlineModel(GreyBoxModel.default(), estimator=old)
    with pytest.raises(InputError, match=r"factory\(model, regime, settings\)"):
        compare_estimators({"old": old}, "fig6", n_segments=5)
    seen = []

    def factory(model, regime, settings):
        seen.append((regime, settings.forgetting))
        return _rls(model, regime, settings)

    OnlineModel(GreyBoxModel.default(), estimator=factory, forgetting=0.999)
    assert sorted(seen) == [("main", 0.999), ("tail", 0.999)]


def test_an_estimator_error_in_advance_surfaces():
    class Broken(RLS):
        def advance(self, distance_km):
            raise ZeroDivisionError("bad table")

    model = GreyBoxModel.default()
    om = OnlineModel(model, estimator=lambda m, r, s: Broken.from_model(m, r))
    with pytest.raises(
        EstimatorError, match=r"Broken.advance\(0.5 km\) failed: ZeroDivisionError: bad table"
    ):
        om.update_values(15.0, 15.0, 1100.0, 0.0, 2.0, float(model.energy(15.0, 15.0, 1100.0, 0.0, 2.0)))
    assert om.n_segments == 0 and np.isfinite(om.theta("main")).all()


@pytest.mark.parametrize("method", ["predict", "update"])
def test_an_estimator_error_in_predict_or_update_surfaces_as_one(method):
    """A plug-in's bug in predict or update is an EstimatorError naming the estimator and the method (it was a
    bare RuntimeError), as one in advance is; the model is left finite."""

    class Broken(RLS):
        def predict(self, phi):
            if method == "predict":
                raise RuntimeError("boom")
            return super().predict(phi)

        def update(self, phi, y, noise_var=None):
            raise RuntimeError("boom")

    model = GreyBoxModel.default()
    om = OnlineModel(model, estimator=lambda m, r, s: Broken.from_model(m, r))
    e = float(model.energy(15.0, 15.0, 1100.0, 0.0, 2.0))
    with pytest.raises(EstimatorError, match=rf"Broken.{method} failed: RuntimeError: boom"):
        om.update_values(15.0, 15.0, 1100.0, 0.0, 2.0, e)
    assert np.isfinite(om.theta("main")).all()


def test_a_registered_kind_whose_factory_builds_no_estimator_is_refused_when_built(own_registry):
    registry.register_estimator("garbage", lambda model, regime, settings: object(), "not an estimator")
    with pytest.raises(InputError, match="estimator kind 'garbage'.*does not follow the estimator protocol"):
        OnlineModel(GreyBoxModel.default(), estimator="garbage")
