"""Eco-router: energy-optimal routes and speeds on SUMO networks from the grey-box coefficients.

Paper Section V.B-C.  Modules: :mod:`.network` (SUMO net -> arrays),
:mod:`.elevation` (grades), :mod:`.environment` (wind, local field),
:mod:`.speed` (v* per edge), :mod:`.cost` (edge weights), :mod:`.search`
(Dijkstra with potentials), :mod:`.budget` (time budgets, Pareto front),
:mod:`.router` (the :class:`~gbe_filters.router.router.Router`), :mod:`.places` (x/y and lon/lat
snapped to edges), :mod:`~gbe_filters.regen` (regeneration limits), :mod:`.geojson`,
:mod:`.plot`.
"""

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
from ..regen import RegenLimits
from .budget import BudgetResult, ParetoPoint, SimpleBudgetRoute
from .environment import Environment
from .network import Network
from .places import Place, Snap
from .router import SAVING_BASIS, Comparison, Route, Router, saving_pct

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
