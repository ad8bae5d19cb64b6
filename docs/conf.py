"""Sphinx configuration of the gbe-filters documentation.

Build (as ``.ci/run`` does)::

    pip install -e ".[docs]"
    python -m sphinx -W --keep-going -b html docs docs/_build/html

The API reference is generated from the docstrings of the *installed* package (``import
gbe_filters``), never from the source folders: ``drivers/`` and ``replay/`` only exist as
``gbe_filters.drivers`` and ``gbe_filters.replay`` once installed (``setup.py`` maps them).
"""

from __future__ import annotations

import ast
import sys
import types
from importlib.metadata import version as dist_version
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(DOCS / "_ext"))  # the local extension only (benchmark_tables)

project = "gbe-filters"
author = "the gbe-filters authors"
release = dist_version("gbe-filters")
version = ".".join(release.split(".")[:2])

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "benchmark_tables",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "_generated", "Thumbs.db", ".DS_Store"]
templates_path = ["_templates"]
nitpicky = False

myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3

# --- API reference (autosummary + autodoc, numpy docstrings through napoleon)
autosummary_generate = True
# Members are documented where they are defined: a package's re-exports (its ``__all__``) would
# otherwise be documented twice, on the package's page and on the defining module's.
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_ivar = True  # a dataclass's "Attributes" section would document its fields a second time


def _mapped_packages() -> dict[str, list[str]]:
    """Packages setup.py maps into a parent (``MAPPED``), by parent: pkgutil cannot see them there."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "MAPPED" for t in node.targets):
            mapped: dict[str, list[str]] = {}
            for name in ast.literal_eval(node.value):
                parent, _, child = name.rpartition(".")
                mapped.setdefault(parent, []).append(child)
            return mapped
    raise RuntimeError("setup.py has no MAPPED = {...}: update docs/conf.py")


autosummary_context = {"mapped_packages": _mapped_packages()}

# autosummary imports every submodule to list a package; ``gbe_filters.replay.__main__`` runs the
# CLI when imported (``python -m gbe_filters.replay``). Stand in for it while the docs build.
sys.modules.setdefault(
    "gbe_filters.replay.__main__", types.ModuleType("gbe_filters.replay.__main__", "python -m entry point")
)

# --- Benchmarks page: tables generated from benchmarks/results.json (docs/_ext/benchmark_tables.py)
benchmark_results = str(ROOT / "benchmarks" / "results.json")

# --- HTML
html_theme = "furo"
html_title = f"gbe-filters {release}"
