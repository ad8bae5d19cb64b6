"""Eco-router: energy-optimal routes and speeds on SUMO networks from the grey-box coefficients.

Paper Section V.B-C.  Modules: :mod:`.network` (SUMO net -> arrays),
:mod:`.elevation` (grades), :mod:`.environment` (wind, local field),
:mod:`.speed` (v* per edge), :mod:`.cost` (edge weights), :mod:`.search`
(Dijkstra with potentials), :mod:`.budget` (time budgets, Pareto front),
:mod:`.router` (the :class:`~gbe_filters.router.router.Router`), :mod:`.places` (x/y and lon/lat
snapped to edges), :mod:`~gbe_filters.model.regen` (regeneration limits), :mod:`.geojson`,
:mod:`.plot`.
"""

from gbe_filters.errors import (
    BudgetInfeasibleError,
    NegativeCycleError,
    NetworkError,
    NoPassengerEdgesError,
    PlaceError,
    RouterError,
    UnknownEdgeError,
    UnreachableError,
)
from gbe_filters.model.regen import RegenLimits
from gbe_filters.router.budget import BudgetResult, ParetoPoint, SimpleBudgetRoute
from gbe_filters.router.environment import Environment
from gbe_filters.router.network import Network
from gbe_filters.router.places import Place, Snap
from gbe_filters.router.router import SAVING_BASIS, Comparison, Route, Router, saving_pct

__all__ = [
    "BudgetInfeasibleError",
    "BudgetResult",
    "Comparison",
    "Environment",
    "NegativeCycleError",
    "Network",
    "NetworkError",
    "NoPassengerEdgesError",
    "ParetoPoint",
    "Place",
    "PlaceError",
    "RegenLimits",
    "Route",
    "Router",
    "RouterError",
    "SAVING_BASIS",
    "SimpleBudgetRoute",
    "Snap",
    "UnknownEdgeError",
    "UnreachableError",
    "saving_pct",
]
