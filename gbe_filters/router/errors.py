"""Routing errors (defined in :mod:`gbe_filters.errors`, re-exported here for the router's users)."""

from ..errors import (
    BudgetInfeasibleError,
    NegativeCycleError,
    NetworkError,
    NoPassengerEdgesError,
    PlaceError,
    RouterError,
    UnknownEdgeError,
    UnreachableError,
)

__all__ = [
    "BudgetInfeasibleError",
    "NegativeCycleError",
    "NetworkError",
    "NoPassengerEdgesError",
    "PlaceError",
    "RouterError",
    "UnknownEdgeError",
    "UnreachableError",
]
