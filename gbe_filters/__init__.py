"""gbe-filters: grey-box EV energy model with offline stochastic Kriging and online RLS/Kalman updating.

Layers (the data flow, enforced by ``tests/test_architecture.py``):
``gbe_filters.drivers`` (telemetry in: CAN, SUMO) -> the core ``gbe_filters``
-> ``gbe_filters.replay`` (log replay, streaming, the ``gbe`` command line).
The core, in the order the data flows: :mod:`gbe_filters.model` (physics,
vehicle, the grey-box model and its file), :mod:`gbe_filters.fit` (sampling,
Kriging, training S1-S5, validation), :mod:`gbe_filters.filters` (the
estimator protocol, registry and estimators, the online model),
:mod:`gbe_filters.compare`, :mod:`gbe_filters.router`; beside them
:mod:`gbe_filters.files` (safe reads, atomic writes), :mod:`gbe_filters.errors`
and :mod:`gbe_filters.checks`.

Public names are imported lazily (PEP 562), so that importing a submodule --
or running ``gbe --help`` -- does not pull in every dependency.  Add an
export by adding a line to ``_EXPORTS``.
"""

from __future__ import annotations

from gbe_filters._lazy import lazy_exports
from gbe_filters._moved import install as _install_moved
from gbe_filters._source import install as _install_source

_EXPORTS: dict[str, str] = {
    # the model and its inputs
    "GreyBoxModel": "gbe_filters.model.greybox",
    "Environment": "gbe_filters.model.environment",
    "Vehicle": "gbe_filters.model.vehicle",
    "Segment": "gbe_filters.model.segment",
    # online estimation: the model that runs them, the estimators, the plug-in seam
    "OnlineConfig": "gbe_filters.filters.online",
    "OnlineModel": "gbe_filters.filters.online",
    "ImmEstimator": "gbe_filters.filters",
    "RLS": "gbe_filters.filters",
    "KalmanEstimator": "gbe_filters.filters",
    "FrozenPrior": "gbe_filters.filters",
    "EstimatorSettings": "gbe_filters.filters",
    "UpdateResult": "gbe_filters.filters",
    "check_estimator": "gbe_filters.filters",
    "register_estimator": "gbe_filters.filters",
    "prior_from_model": "gbe_filters.filters",
    # comparisons and routing
    "compare_estimators": "gbe_filters.compare",
    "Router": "gbe_filters.router",
    # every user-facing error derives from this one
    "GbeError": "gbe_filters.errors",
}

__all__ = sorted(_EXPORTS)
_install_source()  # python started in a source checkout finds drivers/ and replay/ beside the core
_install_moved()  # 0.1's module paths (gbe_filters.greybox, ...) still import, with a DeprecationWarning
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
