"""Lazy public names of a package (PEP 562): import a submodule only when one of its names is used.

Keeps ``import gbe_filters`` and ``gbe --help`` free of numpy/scipy until
something needs them.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_exports(
    package: str, exports: dict[str, str], namespace: dict[str, Any]
) -> tuple[Callable, Callable]:
    """``__getattr__`` and ``__dir__`` for a package whose ``exports`` map name -> module (relative or absolute)."""

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        mod = (
            importlib.import_module(module, package)
            if module.startswith(".")
            else importlib.import_module(module)
        )
        value = getattr(mod, name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
