"""gbe-filters: grey-box EV energy model with offline stochastic Kriging and online RLS/Kalman updating.

Layers (the data flow, enforced by ``tests/test_architecture.py``):
``gbe_filters.drivers`` (telemetry in: CAN, SUMO) -> the core ``gbe_filters``
(model, fit, filters, router) -> ``gbe_filters.replay`` (log replay,
streaming, the ``gbe`` command line).

Public names are imported lazily (PEP 562), so that importing a submodule --
or running ``gbe --help`` -- does not pull in every dependency.  Add an
export by adding a line to ``_EXPORTS``.
"""

from __future__ import annotations

from ._lazy import lazy_exports

_EXPORTS: dict[str, str] = {
    # the model and its inputs
    "GreyBoxModel": "gbe_filters.greybox",
    "Environment": "gbe_filters.environment",
    "Vehicle": "gbe_filters.vehicle",
    "Segment": "gbe_filters.segment",
    # online estimation: the model that runs them, the estimators, the plug-in seam
    "OnlineConfig": "gbe_filters.online",
    "OnlineModel": "gbe_filters.online",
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
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
