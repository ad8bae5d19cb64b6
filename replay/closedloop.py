"""Closed loop in SUMO: drive planned routes with the physics plant (computer-in-the-loop check).

Each route is driven by one ego vehicle in a libsumo co-simulation
(:mod:`gbe_filters.drivers.sumo`, the project's SUMO driver): SUMO's car-following model
and traffic lights shape the speed, the ego's maximum speed is set to the
planned v* whenever it enters a route edge (``vehicle.setMaxSpeed``), and the
physics plant (eq 5 in force form + dKE/dt, :mod:`gbe_filters.drivers.sumo_plants`) gives
the battery power.  Measured energy = sum of power x step, measured time =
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

    def to_dict(self) -> dict:
        return asdict(self)


def drive_route(
    router: Router,
    route: Route,
    net_path: str | os.PathLike,
    *,
    step_s: float = 0.2,
    seed: int = 0,
    driver_sigma: float = 0.0,
    noise_w: float = 0.0,
    regen_efficiency: float = 1.0,
) -> DriveResult:
    """Drive ``route`` at its planned speeds in SUMO with the physics plant (traffic lights on)."""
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
        regen_efficiency=regen_efficiency,
        edge_speeds={e: float(v) for e, v in zip(route.edges, route.speeds_ms, strict=True)},
        driver_sigma=driver_sigma,
    )
    tel, trace, stats = run_cosim(cfg)
    energy = float(np.sum(tel.power_w) * step_s)
    elapsed = float(tel.t[-1] - tel.t[0] + step_s) if len(tel) else 0.0
    logger.info("drove route %r in SUMO: %.0f m, %.1f kJ (planned %.1f kJ)", route.label,
                float(stats.get("distance_m", 0.0)), energy / 1e3, route.energy_j / 1e3)
    return DriveResult(
        label=route.label,
        planned_energy_j=route.energy_j,
        planned_time_s=route.time_s,
        measured_energy_j=energy,
        measured_time_s=elapsed,
        distance_m=float(stats.get("distance_m", 0.0)),
        arrived=bool(stats.get("arrived", False)),
        steps=int(stats.get("steps", 0)),
    )


def drive_routes(
    router: Router, routes: dict[str, Route], net_path: str | os.PathLike, **kwargs
) -> dict[str, DriveResult]:
    """:func:`drive_route` for each named route (one after the other: libsumo is single-instance)."""
    return {name: drive_route(router, r, net_path, **kwargs) for name, r in routes.items()}
