"""The module paths of 0.1, before the core moved into sub-packages: still importable, with a warning.

``import gbe_filters.greybox`` gives the module :mod:`gbe_filters.model.greybox`
itself (the same object, so ``isinstance`` and monkeypatching agree) and
warns once with a :class:`DeprecationWarning` naming the new path.  The old
paths go in 0.3 (see ``CHANGELOG.md``).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType

GROUPS = {
    "model": (
        "physics",
        "parameters",
        "greybox",
        "trace",
        "segment",
        "vehicle",
        "vehicle_file",
        "battery",
        "hvac",
        "regen",
        "wind",
        "environment",
        "inputs",
        "modelfile",
    ),
    "fit": ("kriging", "sampling", "training", "validation", "fastsim_plant", "plots"),
    "filters": ("online", "online_paper", "noise", "baselines", "fleet"),
    "files": ("atomic", "fileio"),
}
MOVED = {f"gbe_filters.{m}": f"gbe_filters.{g}.{m}" for g, ms in GROUPS.items() for m in ms}
"""Old module path -> new module path."""


class _Alias(importlib.abc.Loader):
    def __init__(self, new: str) -> None:
        self.new = new

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        warnings.warn(
            f"{spec.name} moved to {self.new} in gbe-filters 0.2; the old path goes in 0.3",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module(self.new)

    def exec_module(self, module: ModuleType) -> None:  # the new module is executed already
        return None


class MovedFinder(importlib.abc.MetaPathFinder):
    """Finds the old paths of :data:`MOVED` (only those: everything else is left to the other finders)."""

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        new = MOVED.get(fullname)
        return None if new is None else importlib.machinery.ModuleSpec(fullname, _Alias(new))


def install() -> None:
    """Add the finder once (idempotent)."""
    if not any(isinstance(f, MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(MovedFinder())
