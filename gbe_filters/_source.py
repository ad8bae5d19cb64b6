"""Python started in a source checkout: ``gbe_filters.drivers`` and ``gbe_filters.replay`` found beside the core.

Installed (a wheel, ``pip install .``, or editable), ``setup.py`` maps the repository's ``drivers/`` and
``replay/`` folders into the package. Python started in the repository root imports ``./gbe_filters``
itself (the current directory comes first on ``sys.path``), in which the two are not: without this
finder ``import gbe_filters.replay`` failed there after ``pip install .``. It maps only those two names,
only for a core that sits in a checkout (``setup.py`` beside it), and is asked last, after every other
finder (an editable install's maps them itself).
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
from pathlib import Path

MAPPED = {"gbe_filters.drivers": "drivers", "gbe_filters.replay": "replay"}
"""Installed name -> folder of the checkout (as in ``setup.py``)."""


class SourceFinder(importlib.abc.MetaPathFinder):
    """Finds the two mapped packages in the checkout ``root``."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        folder = MAPPED.get(fullname)
        init = None if folder is None else self.root / folder / "__init__.py"
        if init is None or not init.is_file():
            return None
        return importlib.util.spec_from_file_location(
            fullname, init, submodule_search_locations=[str(init.parent)]
        )


def install() -> None:
    """Append the finder when this core is a checkout's ``gbe_filters/`` without the mapped folders inside."""
    core = Path(__file__).resolve().parent
    root = core.parent
    if (core / "drivers").exists() or not (root / "setup.py").is_file():
        return  # installed: the mapped packages are inside
    if not any(isinstance(f, SourceFinder) for f in sys.meta_path):
        sys.meta_path.append(SourceFinder(root))
