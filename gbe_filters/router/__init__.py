"""Eco-router: energy-optimal routes and speeds on SUMO networks from the grey-box coefficients.

Paper Section V.B-C.  Modules: :mod:`.network` (SUMO net -> arrays),
:mod:`.elevation` (grades), :mod:`.environment` (wind, local field),
:mod:`.speed` (v* per edge), :mod:`.cost` (edge weights), :mod:`.search`
(Dijkstra with potentials), :mod:`.budget` (time budgets, Pareto front),
:mod:`.router` (the :class:`Router`), :mod:`.plot`.
"""

from .budget import BudgetResult, ParetoPoint
from .environment import Environment
from .errors import (
    BudgetInfeasibleError,
    NegativeCycleError,
    NetworkError,
    NoPassengerEdgesError,
    RouterError,
    UnknownEdgeError,
    UnreachableError,
)
from .network import Network
from .router import Comparison, Route, Router, saving_pct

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
    "Route",
    "Router",
    "RouterError",
    "UnknownEdgeError",
    "UnreachableError",
    "saving_pct",
]
