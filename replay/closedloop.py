"""Closed loop in SUMO: drive planned routes with the physics plant (computer-in-the-loop check).

Each route is driven by one ego vehicle in a libsumo co-simulation
(:mod:`gbe_filters.drivers.sumo`, the project's SUMO driver): SUMO's car-following model
and traffic lights shape the speed, the ego's maximum speed is set to the
planned v* whenever it enters a route edge (``vehicle.setMaxSpeed``), and the
physics plant (eq 5 in force form + dKE/dt, :mod:`gbe_filters.drivers.sumo_plants`) gives
the battery power.  The internal junction lanes get their planned speeds too
(:func:`planned_speeds`), and the planned distance includes them, so planned
and driven distances compare like for like.  Measured energy = sum of power x step, measured time =
simulated time from departure to arrival.

The paper's case study does the same with MATLAB and SUMO (Table VIII).
libsumo is one simulation per process, so routes are driven one after the
other.
"""

from __future__ import annotations

import logging
import os
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

logger = logging.getLogger(__name__)

if TYPE_CHECKING:  # pragma: no cover
    from gbe_filters.router import Route, Router


@dataclass(frozen=True)
class DriveResult:
    """Planned vs measured figures of one route driven in SUMO."""

    label: str
    planned_energy_j: float
    planned_time_s: float
    measured_energy_j: float
    measured_time_s: float
    distance_m: float
    arrived: bool
    steps: int
    planned_distance_m: float = float("nan")

    @property
    def energy_error(self) -> float:
        """(measured - planned) / planned energy."""
        return (self.measured_energy_j - self.planned_energy_j) / self.planned_energy_j

    @property
    def distance_error(self) -> float:
        """(driven - planned) / planned distance."""
        return (self.distance_m - self.planned_distance_m) / self.planned_distance_m

    def to_dict(self) -> dict:
        return {**asdict(self), "energy_error": self.energy_error, "distance_error": self.distance_error}


_LAST: dict = {}


def planned_speeds(router: Router, route: Route) -> dict[str, float]:
    """The ego's maximum speed per edge and per internal junction edge (``:J_...``) of a route."""
    speeds = {e: float(v) for e, v in zip(route.edges, route.speeds_ms, strict=True)}
    via = router.network.arcs.via
    for arc, v in zip(route.arcs, route.internal_speeds_ms, strict=True):
        for e in via[int(arc)]:
            speeds[e] = float(v)
    return speeds


def drive_route(
    router: Router,
    route: Route,
    net_path: str | os.PathLike,
    *,
    step_s: float = 0.2,
    seed: int = 0,
    driver_sigma: float = 0.0,
    noise_w: float = 0.0,
    regen_efficiency: float | None = None,
) -> DriveResult:
    """Drive ``route`` at its planned speeds in SUMO with the physics plant (traffic lights on).

    The plant is the router's vehicle: a drivetrain's own split (:mod:`gbe_filters.model.battery`), or for
    a lossless car (the paper's) the lossless physics with ``regen_efficiency`` (default: the
    router's :class:`~gbe_filters.model.regen.RegenLimits` efficiency) on negative power.  A route timed
    for a departure (:meth:`~gbe_filters.router.Router.timed`) departs then; any other at 0.
    """
    from gbe_filters.drivers.sumo import SumoConfig, run_cosim

    env = router.environment
    cfg = SumoConfig(
        net=net_path,
        route=list(route.edges),
        plant="physics",
        env=env,
        step_s=step_s,
        seed=seed,
        noise_w=noise_w,
        regen_efficiency=router.regen.efficiency if regen_efficiency is None else regen_efficiency,
        vehicle=None if router.model.vehicle.lossless else router.model.vehicle,
        edge_speeds=planned_speeds(router, route),
        driver_sigma=driver_sigma,
        arrival_speed="0",  # start and end at rest, as the plan's kinetic energy balance assumes
        depart_s=route.departure.depart_s if route.departure is not None else 0.0,
    )
    tel, trace, stats = run_cosim(cfg)
    _LAST["trace"] = trace
    energy = float(np.sum(tel.power_w) * step_s)
    elapsed = float(tel.t[-1] - tel.t[0] + step_s) if len(tel) else 0.0
    logger.info(
        "drove route %r in SUMO: %.0f m, %.1f kJ (planned %.1f kJ)",
        route.label,
        float(stats.get("distance_m", 0.0)),
        energy / 1e3,
        route.energy_j / 1e3,
    )
    return DriveResult(
        label=route.label,
        planned_energy_j=route.energy_j,
        planned_time_s=route.time_s,
        measured_energy_j=energy,
        measured_time_s=elapsed,
        distance_m=float(stats.get("distance_m", 0.0)),
        arrived=bool(stats.get("arrived", False)),
        steps=int(stats.get("steps", 0)),
        planned_distance_m=route.distance_m,
    )


def drive_routes(
    router: Router, routes: dict[str, Route], net_path: str | os.PathLike, **kwargs
) -> dict[str, DriveResult]:
    """:func:`drive_route` for each named route (one after the other: libsumo is single-instance)."""
    return {name: drive_route(router, r, net_path, **kwargs) for name, r in routes.items()}
