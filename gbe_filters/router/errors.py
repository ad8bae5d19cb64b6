"""Errors of the eco-router (all :class:`~gbe_filters.errors.GbeError`, so the CLI exits 2)."""

from __future__ import annotations

from ..errors import GbeError


class RouterError(GbeError):
    """Base class of the router's user-facing errors."""


class NetworkError(RouterError):
    """A network file that cannot be read or has an inconsistent structure."""


class NoPassengerEdgesError(NetworkError):
    """The network has no edge a passenger car may use."""


class UnknownEdgeError(RouterError):
    """An edge id that is not in the (passenger, largest strongly connected) network."""


class UnreachableError(RouterError):
    """No route from the origin edge to the destination edge."""


class BudgetInfeasibleError(RouterError):
    """An arrival-time budget below the fastest possible travel time."""


class NegativeCycleError(RouterError):
    """The edge energies contain a cycle of negative total energy (a perpetual-motion model)."""
