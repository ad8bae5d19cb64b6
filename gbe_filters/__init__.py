"""gbe-filters: grey-box EV energy model with offline stochastic Kriging and online RLS/Kalman updating.

Public names are imported lazily (PEP 562), so that importing a submodule --
or running ``gbe --help`` -- does not pull in every dependency.  Add an
export by adding a line to ``_EXPORTS``.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "RLS": "gbe_filters.filters",
    "KalmanEstimator": "gbe_filters.filters",
    "OnlineModel": "gbe_filters.online",
    "compare_estimators": "gbe_filters.compare",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gbe_filters' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
