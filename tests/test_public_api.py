"""The curated public API: every exported name resolves, is documented, and the main types are there."""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys

import pytest

PACKAGES = [
    "gbe_filters",
    "gbe_filters.filters",
    "gbe_filters.router",
    "gbe_filters.compare",
    "gbe_filters.drivers",
    "gbe_filters.replay",
]


@pytest.mark.parametrize("package", PACKAGES)
def test_every_exported_name_resolves_and_has_a_docstring(package):
    mod = importlib.import_module(package)
    assert len(mod.__all__) == len(set(mod.__all__)), "a name exported twice"
    undocumented = []
    for name in mod.__all__:
        obj = getattr(mod, name)  # a lazy export that points nowhere raises here
        if (inspect.isclass(obj) or inspect.isfunction(obj)) and not (inspect.getdoc(obj) or "").strip():
            undocumented.append(name)
    assert not undocumented, f"{package}: exported without a docstring: {undocumented}"
    assert set(mod.__all__) <= set(dir(mod))


def test_the_main_types_are_top_level_exports():
    import gbe_filters
    from gbe_filters.filters.imm import ImmEstimator
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.model.segment import Segment
    from gbe_filters.model.vehicle import Vehicle
    from gbe_filters.router import Router

    for obj in (ImmEstimator, OnlineModel, Router, Segment, Vehicle):
        assert getattr(gbe_filters, obj.__name__) is obj and obj.__name__ in gbe_filters.__all__
    # the default estimator kind is the exported ImmEstimator
    om = gbe_filters.OnlineModel(gbe_filters.GreyBoxModel.default())
    assert isinstance(om.estimators["main"], gbe_filters.ImmEstimator)


def test_importing_the_package_stays_light():
    """``import gbe_filters`` (and so ``gbe --help``) loads no numerics until a name is used."""
    code = "import sys, gbe_filters; print(sorted(m for m in ('numpy', 'scipy', 'can') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
