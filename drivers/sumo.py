"""libsumo co-simulation: one ego vehicle drives a route, a truth plant turns it into telemetry.

SUMO's car-following model and traffic lights shape the ego's speed; each
step gives speed, acceleration, slope, heading and position, and one of the two
plants of :mod:`gbe_filters.drivers.sumo_plants` gives the battery power.  The output is
:class:`gbe_filters.drivers.telemetry.Telemetry` chunks, like every other driver, plus a
:class:`Trace` of the kinematics.

Example
-------
>>> from gbe_filters.drivers.sumo import SumoConfig, SumoCosim
>>> with SumoCosim(SumoConfig(plant="sumo", max_steps=500)) as sim:   # doctest: +SKIP
...     chunks = list(sim.telemetry())

libsumo is one simulation per process: a :class:`SumoCosim` owns it from
:meth:`SumoCosim.start` to :meth:`SumoCosim.close` (the context manager does
both); starting a second one while the first is open raises :class:`~gbe_filters.errors.SumoError`.

Faults (one-line :class:`~gbe_filters.errors.SumoError`, never a crash): a missing or malformed
network (checked before libsumo, which would segfault on truncated XML),
unknown or unconnected route edges, an unreachable destination, the ego
vehicle teleported or removed by SUMO, a route that becomes invalid while
driving (next edge closed or disconnected), the ego not inserted or not
arriving in time.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from gbe_filters.errors import SumoError, SumoNetError
from gbe_filters.model.environment import Environment
from gbe_filters.model.inputs import TABLE_IV_RANGES
from gbe_filters.model.physics import PAPER_VEHICLE, VehicleParams
from gbe_filters.model.vehicle import Vehicle

from .sumo_net import bundled_net_path, bundled_route, check_net_file
from .sumo_plants import (
    DEFAULT_FASTSIM_VEHICLE,
    PLANTS,
    fastsim_trace_power,
    physics_power,
    sumo_energy_params,
    sumo_wind_power,
)
from .telemetry import Telemetry

logger = logging.getLogger(__name__)

__all__ = ["EGO_ID", "SumoConfig", "SumoCosim", "SumoError", "Trace", "run_cosim"]

EGO_ID = "gbe_ego"
EGO_TYPE = "gbe_ego_type"
BACKGROUND_TYPE = "gbe_background_type"
INSERT_TIMEOUT_S = 120.0
SUMO_VEHICLES = ("paper", "default")
MAX_DEPART_S = 7 * 86400.0
"""Latest departure (s of simulation time): a week of signal cycles before the ego starts."""
ROUTE_CHECK_S = 1.0
"""While on an edge, re-check every this many simulated seconds that the next route edge is still reachable."""


@dataclass(frozen=True)
class SumoConfig:
    """Settings of one co-simulation run.

    Attributes
    ----------
    net : SUMO network file; None = the bundled "gbe town" network.
    route : edge ids to drive (may repeat edges: loops); None = ``from_edge`` ->
        ``to_edge`` by SUMO's shortest path, or the bundled default route when
        the bundled net is used and no edges are given.
    plant : ``"physics"`` (eq 5 + dKE, noise, ageing), ``"sumo"`` (SUMO's Energy model) or
        ``"fastsim"`` (FASTSim over the whole trace; the telemetry comes when the route is done).
    fastsim_vehicle : the FASTSim vehicle of the ``fastsim`` plant (``fastsim.Vehicle.list_resources()`` name).
    env : temperature, mass and wind (:class:`gbe_filters.model.environment.Environment`).
    step_s : SUMO step length (s).
    max_steps : stop (normally) after this many steps; None = drive to the route's end.
    seed : seed of SUMO and of the plant noise / background traffic.
    noise_w : standard deviation of the physics plant's zero-mean power noise (W per step).
    ageing_per_km : physics plant rolling-resistance growth per km driven (0.001 = +0.1 %/km).
    regen_efficiency : physics plant factor on negative power (1 = lossless).
    background_vph : background traffic, vehicles per hour on random routes between edges open to
        passenger cars (0 = none).
    chunk_s : telemetry chunk length (s of simulated time).
    time_to_teleport : SUMO's jam teleport time (s); an ego teleport is a fault.
    edge_speeds : optional per-edge maximum speed of the ego (m/s), e.g. a router's v*; internal
        junction edges (ids starting with ``:``) may be given too and apply while the ego is on them.
    driver_sigma : Krauss driver imperfection of the ego (0 = perfect, SUMO default 0.5).
    max_time_s : fail if the ego has not arrived after this simulated time; None = automatic.
    params : the paper vehicle preset used by both plants.
    vehicle : a vehicle with a drivetrain for the physics plant (None: the paper's lossless car, ``params``).
    sumo_vehicle : ``"paper"`` (SUMO plant configured from ``params`` where SUMO has the
        parameter) or ``"default"`` (SUMO's default Energy vehicle, only the mass set).
    arrival_speed : SUMO's ``arrivalSpeed`` of the ego: ``"current"`` (arrive at speed) or ``"0"``
        (stop at the end of the route, so a trip starts and ends at rest).
    depart_s : simulation time (s) at which the ego departs; the net's traffic lights run from 0
        (a router's timed plan for the same departure, :meth:`gbe_filters.router.Router.timed`).
    """

    net: str | os.PathLike | None = None
    route: Sequence[str] | None = None
    from_edge: str | None = None
    to_edge: str | None = None
    plant: str = "physics"
    env: Environment = field(default_factory=Environment)
    step_s: float = 0.2
    max_steps: int | None = None
    seed: int = 0
    noise_w: float = 200.0
    ageing_per_km: float = 0.0
    regen_efficiency: float = 1.0
    background_vph: float = 0.0
    chunk_s: float = 10.0
    time_to_teleport: float = 300.0
    edge_speeds: Mapping[str, float] | None = None
    driver_sigma: float = 0.5
    max_time_s: float | None = None
    params: VehicleParams = PAPER_VEHICLE
    vehicle: Vehicle | None = None
    sumo_vehicle: str = "paper"
    fastsim_vehicle: str = DEFAULT_FASTSIM_VEHICLE
    arrival_speed: str = "current"
    depart_s: float = 0.0

    def __post_init__(self) -> None:
        if self.plant not in PLANTS:
            raise SumoError(f"unknown plant {self.plant!r} (use {' or '.join(PLANTS)})")
        if self.sumo_vehicle not in SUMO_VEHICLES:
            raise SumoError(f"unknown SUMO vehicle {self.sumo_vehicle!r} (use {' or '.join(SUMO_VEHICLES)})")
        if not (np.isfinite(self.step_s) and 0.001 <= self.step_s <= 5.0):
            raise SumoError(f"step length must be in [0.001, 5] s, got {self.step_s}")
        if self.max_steps is not None and self.max_steps < 1:
            raise SumoError(f"--steps must be >= 1, got {self.max_steps}")
        if self.noise_w < 0 or self.background_vph < 0 or self.chunk_s <= 0:
            raise SumoError("noise, background traffic must be >= 0 and chunk length > 0")
        if not 0.0 <= self.regen_efficiency <= 1.0:
            raise SumoError(f"regen efficiency must be in [0, 1], got {self.regen_efficiency}")
        lo, hi = TABLE_IV_RANGES["temperature_c"]
        if not lo <= self.env.temperature_c <= hi:
            raise SumoError(
                f"temperature {self.env.temperature_c:g} C is outside [{lo:g}, {hi:g}] C, the range of the HVAC law (eq 11)"
            )
        if not 0.0 <= self.driver_sigma <= 1.0:
            raise SumoError(f"driver sigma must be in [0, 1], got {self.driver_sigma}")
        if not (isinstance(self.depart_s, int | float) and 0.0 <= self.depart_s <= MAX_DEPART_S):
            raise SumoError(f"departure time must be in [0, {MAX_DEPART_S:.0f}] s, got {self.depart_s!r}")
        if self.route is not None and (self.from_edge or self.to_edge):
            raise SumoError("give either a route (edge list) or --from/--to, not both")
        if (self.from_edge is None) != (self.to_edge is None):
            raise SumoError("--from and --to go together")


@dataclass
class Trace:
    """Per-step kinematics of the ego and both plants' power (columnar arrays)."""

    t: np.ndarray
    speed_ms: np.ndarray
    accel_ms2: np.ndarray
    grade_deg: np.ndarray
    heading_deg: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray
    odometer_m: np.ndarray
    wind_ms: np.ndarray
    physics_w: np.ndarray
    sumo_w: np.ndarray
    route_index: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def concat(cls, chunks: Sequence[Trace]) -> Trace:
        if not chunks:
            return cls(*(np.zeros(0) for _ in fields(cls)))
        return cls(*(np.concatenate([getattr(c, f.name) for c in chunks]) for f in fields(cls)))


_ACTIVE: list[SumoCosim] = []


@contextlib.contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """Redirect file descriptor 2 (where SUMO's C++ code writes) into a buffer."""
    out: list[str] = []
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            saved = os.dup(2)
        except OSError:  # no fd 2 at all
            yield out
            return
        try:
            os.dup2(tmp.fileno(), 2)
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out.extend(tmp.read().decode("utf-8", "replace").splitlines())


def _sumo_message(lines: Sequence[str], exc: BaseException | None = None) -> str:
    """The first SUMO "Error:" line (or the exception text) as one line."""
    for ln in lines:
        if ln.strip().startswith("Error:"):
            return ln.strip()[len("Error:") :].strip()
    text = str(exc) if exc is not None else ""
    return text.splitlines()[0] if text else "SUMO failed"


class SumoCosim:
    """One libsumo co-simulation run (see module docstring).

    Parameters
    ----------
    config : SumoConfig
    hooks : callables ``hook(sim, t)`` called after every step (fault injection,
        extra control through ``libsumo``).
    """

    def __init__(
        self, config: SumoConfig | None = None, hooks: Sequence[Callable[[SumoCosim, float], None]] = ()
    ):
        self.config = config or SumoConfig()
        self.hooks = tuple(hooks)
        self.route: list[str] = []
        self.net_path: Path | None = None
        self.stats: dict = {
            "steps": 0,
            "sim_time_s": 0.0,
            "distance_m": 0.0,
            "arrived": False,
            "stopped_at_step_limit": False,
            "background_inserted": 0,
            "background_teleports": 0,
            "background_refused": 0,
        }
        self._bg_edges: list[str] | None = None
        self._trace: list[Trace] = []
        self._tmpdir: tempfile.TemporaryDirectory | None = None
        self._started = False
        self._ls: Any = None  # the libsumo module once started (untyped)
        self._rng = np.random.default_rng(self.config.seed)

    # -- life cycle --------------------------------------------------------
    def __enter__(self) -> SumoCosim:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        """Check the network, start libsumo, resolve and check the route, insert the ego."""
        cfg = self.config
        net = bundled_net_path() if cfg.net is None else Path(cfg.net)
        self.net_path = check_net_file(net)
        import libsumo

        if _ACTIVE:
            raise SumoError("another SUMO co-simulation is open in this process (libsumo is single-instance)")
        if libsumo.simulation.isLoaded():  # left over by someone else: free it
            libsumo.close()
        self._ls = libsumo
        self._tmpdir = tempfile.TemporaryDirectory(prefix="gbe_sumo_")
        add = Path(self._tmpdir.name) / "gbe_vtypes.add.xml"
        add.write_text(self._vtypes_xml())
        args = [
            "sumo",
            "-n",
            str(self.net_path),
            "-a",
            str(add),
            "--step-length",
            repr(float(cfg.step_s)),
            "--seed",
            str(int(cfg.seed) % 2**31),
            "--time-to-teleport",
            repr(float(cfg.time_to_teleport)),
            "--no-step-log",
            "--no-warnings",
            "--duration-log.disable",
            "--device.battery.track-fuel",
            "false",
        ]
        with _captured_stderr() as err:
            try:
                libsumo.start(args)
            except Exception as exc:  # libsumo.TraCIException
                self._cleanup()
                raise SumoNetError(
                    f"{self.net_path}: SUMO cannot load the network ({_sumo_message(err, exc)})"
                ) from None
        _ACTIVE.append(self)
        self._started = True
        logger.info(
            "SUMO started on %s (step %g s, seed %d, plant %s)",
            self.net_path,
            cfg.step_s,
            cfg.seed,
            cfg.plant,
        )
        try:
            self.route = self._resolve_route()
            if cfg.depart_s > 0:  # the lights run from 0; the ego departs later
                with _captured_stderr():
                    libsumo.simulationStep(float(cfg.depart_s))
            self._insert_ego()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Close libsumo (idempotent) and remove temporary files."""
        if self._started:
            self._started = False
            with _captured_stderr(), contextlib.suppress(Exception):
                self._ls.close()
            if self in _ACTIVE:
                _ACTIVE.remove(self)
        self._cleanup()

    def _cleanup(self) -> None:
        if self._tmpdir is not None:
            self._tmpdir.cleanup()
            self._tmpdir = None

    # -- set-up ------------------------------------------------------------
    def _vtypes_xml(self) -> str:
        cfg = self.config
        ep = sumo_energy_params(cfg.env, cfg.params, cfg.sumo_vehicle, cfg.vehicle)
        mass = ep.pop("mass")
        if cfg.sumo_vehicle == "default":
            ep = {}  # leave SUMO's own defaults in place
        params = {
            "has.battery.device": "true",
            "device.battery.capacity": "1000000",  # Wh: never empty or full, so no clipping
            "device.battery.chargeLevel": "500000",
            **{k: repr(float(v)) for k, v in ep.items()},
        }
        ptxt = "".join(f'\n    <param key="{k}" value="{v}"/>' for k, v in params.items())
        return (
            "<additional>\n"
            f'  <vType id="{EGO_TYPE}" vClass="passenger" emissionClass="Energy/unknown" mass="{mass!r}" '
            f'speedFactor="1" speedDev="0" sigma="{cfg.driver_sigma!r}">{ptxt}\n  </vType>\n'
            f'  <vType id="{BACKGROUND_TYPE}" vClass="passenger" speedDev="0.1"/>\n'
            "</additional>\n"
        )

    def _successors(self, edge: str) -> set[str]:
        """Edges reachable from ``edge`` by a connection a passenger car may use (live, not cached)."""
        ls = self._ls
        out: set[str] = set()
        for i in range(ls.edge.getLaneNumber(edge)):
            for link in ls.lane.getLinks(f"{edge}_{i}"):
                to_lane = link[0]
                allowed, disallowed = ls.lane.getAllowed(to_lane), ls.lane.getDisallowed(to_lane)
                if (not allowed or "passenger" in allowed) and "passenger" not in disallowed:
                    out.add(ls.lane.getEdgeID(to_lane))
        return out

    def _open_to_cars(self, edge: str) -> bool:
        """Whether a passenger car may drive on one of ``edge``'s lanes."""
        ls = self._ls
        for i in range(ls.edge.getLaneNumber(edge)):
            lane = f"{edge}_{i}"
            allowed, disallowed = ls.lane.getAllowed(lane), ls.lane.getDisallowed(lane)
            if (not allowed or "passenger" in allowed) and "passenger" not in disallowed:
                return True
        return False

    def _resolve_route(self) -> list[str]:
        cfg, ls = self.config, self._ls
        assert self.net_path is not None  # set by start(), the only caller
        known = set(ls.edge.getIDList())
        if cfg.route is not None:
            edges = list(cfg.route)
        elif cfg.from_edge is not None:
            for e in (cfg.from_edge, cfg.to_edge):
                if e is not None and e.startswith(":") and e in known:
                    raise SumoNetError(
                        f"edge {e!r} of {self.net_path.name} is a junction's internal edge: give a road edge"
                    )
                if e is None or e not in known:
                    raise SumoNetError(f"unknown edge {e!r} in {self.net_path.name}")
                if not self._open_to_cars(e):
                    raise SumoNetError(f"edge {e!r} of {self.net_path.name} is not open to passenger cars")
            found = ls.simulation.findRoute(cfg.from_edge, cfg.to_edge, vType=EGO_TYPE)
            edges = list(found.edges)
            if not edges:
                raise SumoNetError(
                    f"edge {cfg.to_edge!r} is not reachable from {cfg.from_edge!r} in {self.net_path.name}"
                )
        elif cfg.net is None:
            edges = bundled_route()
        else:
            raise SumoNetError(
                "give a route (--route EDGES) or --from/--to for a network other than the bundled one"
            )
        if not edges:
            raise SumoNetError("empty route")
        for e in edges:
            if e not in known or e.startswith(":"):
                raise SumoNetError(f"unknown edge {e!r} in route (not in {self.net_path.name})")
            if not self._open_to_cars(e):
                raise SumoNetError(f"edge {e!r} of the route is not open to passenger cars")
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            if b not in self._successors(a):
                raise SumoNetError(
                    f"route is not connected: no passenger-car connection from edge {a!r} to {b!r}"
                )
        return edges

    def _insert_ego(self) -> None:
        ls = self._ls
        with _captured_stderr() as err:
            try:
                ls.route.add("gbe_ego_route", self.route)
                ls.vehicle.add(
                    EGO_ID,
                    "gbe_ego_route",
                    typeID=EGO_TYPE,
                    depart="now",
                    departSpeed="0",
                    departLane="best",
                    arrivalSpeed=self.config.arrival_speed,
                )
            except Exception as exc:
                raise SumoError(f"cannot insert the ego vehicle: {_sumo_message(err, exc)}") from None

    # -- running -----------------------------------------------------------
    def telemetry(self) -> Iterator[Telemetry]:
        """Drive the route; yield a :class:`~gbe_filters.drivers.telemetry.Telemetry` chunk every ``chunk_s`` simulated seconds.

        Raises :class:`~gbe_filters.errors.SumoError` on a fault (see module docstring).  Stops at
        the route's end or after ``max_steps`` steps.  With the ``fastsim``
        plant every chunk comes at the end, once FASTSim has driven the trace.
        """
        if self.config.plant == "fastsim":
            yield from self._fastsim_chunks(list(self._drive()))
        else:
            yield from self._drive()

    def _fastsim_chunks(self, chunks: list[Telemetry]) -> Iterator[Telemetry]:
        """The drive's chunks with FASTSim's battery and HVAC power (``fastsim`` plant)."""
        if not chunks:
            return
        tr = Trace.concat(self._trace)
        power, hvac = fastsim_trace_power(
            tr.t, tr.speed_ms, tr.grade_deg, tr.wind_ms, self.config.env, self.config.fastsim_vehicle
        )
        k = 0
        for c in chunks:
            n = len(c)
            c.power_w, c.hvac_w = power[k : k + n], hvac[k : k + n]
            k += n
            yield c

    def _drive(self) -> Iterator[Telemetry]:
        if not self._started:
            self.start()
        cfg, ls = self.config, self._ls
        dt = float(cfg.step_s)
        per_chunk = max(1, int(round(cfg.chunk_s / dt)))
        total_len = sum(ls.lane.getLength(f"{e}_0") for e in self.route)
        max_time = (
            cfg.max_time_s if cfg.max_time_s is not None else INSERT_TIMEOUT_S + 600.0 + total_len / 2.0
        )
        state = {
            "prev_v": 0.0,
            "route_index": -1,
            "departed": False,
            "t0": ls.simulation.getTime(),
            "next_check": 0.0,
        }
        while True:
            rows: list[tuple] = []
            done = False
            with _captured_stderr() as err:
                try:
                    while len(rows) < per_chunk and not done:
                        done = self._step(rows, state, max_time)
                except SumoError:
                    raise
                except Exception as exc:  # a libsumo.TraCIException mid-run
                    raise SumoError(
                        f"SUMO failed at t={ls.simulation.getTime():.1f} s: {_sumo_message(err, exc)}"
                    ) from None
            if rows:
                yield self._chunk(rows, dt)
            if done:
                return

    def _step(self, rows: list[tuple], state: dict, max_time: float) -> bool:
        """One SUMO step; appends the ego's row once it drives.  Returns True when finished."""
        cfg, ls = self.config, self._ls
        ls.simulationStep()
        t = ls.simulation.getTime()
        self.stats["steps"] += 1
        self.stats["sim_time_s"] = t - state["t0"]
        self._background()
        if EGO_ID in ls.simulation.getStartingTeleportIDList():
            raise SumoError(
                f"the ego vehicle was teleported by SUMO at t={t:.1f} s (stuck in a jam or blocked route)"
            )
        self.stats["background_teleports"] += len(ls.simulation.getStartingTeleportIDList())
        if not state["departed"]:
            if EGO_ID not in ls.simulation.getDepartedIDList():
                if t - state["t0"] > INSERT_TIMEOUT_S:
                    raise SumoError(
                        f"SUMO could not insert the ego vehicle on edge {self.route[0]!r} within {INSERT_TIMEOUT_S:.0f} s"
                    )
                return False
            state["departed"] = True
        if EGO_ID in ls.simulation.getArrivedIDList():
            last = len(self.route) - 1
            # a last edge shorter than one step's travel is entered and left within the step
            if (
                state["route_index"] == last
                or state.get("to_end_m", np.inf) <= state["prev_v"] * cfg.step_s + 1.0
            ):
                self.stats["arrived"] = True
                return True
            edge = self.route[max(state["route_index"], 0)]
            raise SumoError(
                f"the ego vehicle was removed by SUMO at t={t:.1f} s on edge {edge!r} before the end of its route"
            )
        if EGO_ID not in ls.vehicle.getIDList():
            edge = self.route[max(state["route_index"], 0)]
            raise SumoError(
                f"the ego vehicle was removed from the simulation at t={t:.1f} s on edge {edge!r}"
            )
        self._record(rows, t, state)
        for hook in self.hooks:
            hook(self, t)
        if cfg.max_steps is not None and self.stats["steps"] >= cfg.max_steps:
            self.stats["stopped_at_step_limit"] = True
            return True
        if t - state["t0"] > max_time:
            raise SumoError(
                f"the ego vehicle did not reach the end of its route within {max_time:.0f} s of simulated time"
            )
        return False

    def _record(self, rows: list[tuple], t: float, state: dict) -> None:
        ls = self._ls
        v = ls.vehicle
        idx = v.getRouteIndex(EGO_ID)
        if idx != state["route_index"]:
            self._entered_edge(idx, t)
            state["route_index"] = idx
            state["next_check"] = t + ROUTE_CHECK_S
        elif t >= state["next_check"]:  # the next edge may close while the ego is on this one
            self._check_next_edge(idx, t)
            state["next_check"] = t + ROUTE_CHECK_S
        if self.config.edge_speeds:
            road = v.getRoadID(EGO_ID)
            if road != state.get("road"):
                state["road"] = road
                if road.startswith(":") and road in self.config.edge_speeds:
                    v.setMaxSpeed(EGO_ID, float(self.config.edge_speeds[road]))
        speed = v.getSpeed(EGO_ID)
        if idx == len(self.route) - 2:  # on the second-to-last edge: how far to the route's end
            state["to_end_m"] = v.getDrivingDistance(
                EGO_ID, self.route[-1], ls.lane.getLength(f"{self.route[-1]}_0")
            )
        x, y, z = v.getPosition3D(EGO_ID)
        elec = v.getElectricityConsumption(EGO_ID) * 3600.0  # Wh/s -> W
        rows.append(
            (
                t,
                speed,
                state["prev_v"],
                v.getAcceleration(EGO_ID),
                v.getSlope(EGO_ID),
                v.getAngle(EGO_ID),
                x,
                y,
                z,
                v.getDistance(EGO_ID),
                elec,
                idx,
            )
        )
        state["prev_v"] = speed

    def _entered_edge(self, idx: int, t: float) -> None:
        """Route checks and per-edge speed when the ego enters route edge ``idx``."""
        if not 0 <= idx < len(self.route):
            return
        edge = self.route[idx]
        if self.config.edge_speeds and edge in self.config.edge_speeds:
            self._ls.vehicle.setMaxSpeed(EGO_ID, float(self.config.edge_speeds[edge]))
        self._check_next_edge(idx, t)

    def _check_next_edge(self, idx: int, t: float) -> None:
        """Fail if the next route edge can no longer be reached from route edge ``idx``."""
        if not 0 <= idx < len(self.route):
            return
        edge = self.route[idx]
        if idx + 1 < len(self.route) and self.route[idx + 1] not in self._successors(edge):
            raise SumoError(
                f"the route became invalid at t={t:.1f} s: edge {self.route[idx + 1]!r} can no longer be "
                f"reached from {edge!r} (closed or disconnected)"
            )

    def _passenger_edges(self) -> list[str]:
        """Non-internal edges with a lane open to passenger cars (departure and arrival candidates)."""
        if self._bg_edges is None:
            ls = self._ls
            out = []
            for e in ls.edge.getIDList():
                if e.startswith(":"):
                    continue
                for i in range(ls.edge.getLaneNumber(e)):
                    lane = f"{e}_{i}"
                    allowed, disallowed = ls.lane.getAllowed(lane), ls.lane.getDisallowed(lane)
                    if (not allowed or "passenger" in allowed) and "passenger" not in disallowed:
                        out.append(e)
                        break
            self._bg_edges = out
        return self._bg_edges

    def _background(self) -> None:
        cfg = self.config
        if cfg.background_vph <= 0:
            return
        if self._rng.random() >= cfg.background_vph / 3600.0 * cfg.step_s:
            return
        ls = self._ls
        edges = self._passenger_edges()
        if len(edges) < 2:
            return
        a, b = self._rng.choice(len(edges), size=2, replace=False)
        found = ls.simulation.findRoute(edges[a], edges[b], vType=BACKGROUND_TYPE)
        if not found.edges:
            self.stats["background_refused"] += 1
            return
        n = self.stats["background_inserted"] + self.stats["background_refused"]
        try:
            ls.route.add(f"gbe_bg_route_{n}", list(found.edges))
            ls.vehicle.add(
                f"gbe_bg_{n}",
                f"gbe_bg_route_{n}",
                typeID=BACKGROUND_TYPE,
                depart="now",
                departLane="best",
                departPos="base",
                departSpeed="0",
            )
        except Exception:  # libsumo.TraCIException: SUMO refuses this departure; the run goes on
            self.stats["background_refused"] += 1
            return
        self.stats["background_inserted"] += 1

    def _chunk(self, rows: list[tuple], dt: float) -> Telemetry:
        cfg, env = self.config, self.config.env
        a = np.array([r[:-1] for r in rows], dtype=float)
        t, v, v0, acc, grade, heading, x, y, z, odo, elec = a.T
        wind = env.headwind(heading)
        scale = 1.0 + cfg.ageing_per_km * (odo[0] / 1000.0)
        phys = physics_power(
            v, v0, grade, wind, env, dt, cfg.params, scale, cfg.regen_efficiency, cfg.vehicle
        )
        if cfg.noise_w > 0:
            phys = phys + self._rng.normal(0.0, cfg.noise_w, size=phys.shape)
        ep = sumo_energy_params(env, cfg.params, cfg.sumo_vehicle, cfg.vehicle)
        sumo = elec + sumo_wind_power(v, wind, elec, ep)
        idx = np.array([r[-1] for r in rows], dtype=float)
        self._trace.append(Trace(t, v, acc, grade, heading, x, y, z, odo, wind, phys, sumo, idx))
        self.stats["distance_m"] = float(odo[-1])
        hvac = ep["constantPowerIntake"]
        n = len(t)
        power = sumo if cfg.plant == "sumo" else phys
        full = np.full
        return Telemetry(
            t, v, power, full(n, env.temperature_c), grade, full(n, env.mass_kg), wind, full(n, hvac)
        )

    @property
    def last_trace(self) -> Trace:
        """Kinematics of the telemetry chunk yielded last (same samples)."""
        return self._trace[-1] if self._trace else Trace.concat([])

    @property
    def trace(self) -> Trace:
        """Kinematics and plant powers of every recorded step so far."""
        return Trace.concat(self._trace)


def run_cosim(
    config: SumoConfig | None = None, hooks: Sequence[Callable] = ()
) -> tuple[Telemetry, Trace, dict]:
    """Run a whole co-simulation; return (all telemetry, trace, stats)."""
    with SumoCosim(config, hooks) as sim:
        tel = Telemetry.concat(list(sim.telemetry()))
        return tel, sim.trace, dict(sim.stats)
