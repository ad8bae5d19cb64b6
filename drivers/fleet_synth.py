"""A synthetic fleet: vehicles of one type with different masses, ageing and faults, as candump logs.

Every vehicle drives windows of one speed profile -- the bundled sample log's
(``gbe_filters/data/sample_drive.log.gz``, made by ``gbe sumo --can-log``) when
it is installed, else a synthetic drive of cruise phases joined by smooth
ramps (:func:`gbe_filters.drivers.synthetic.synthetic_telemetry`) -- and its battery power comes from the physics plant of the SUMO driver
(:func:`gbe_filters.drivers.sumo_plants.physics_power`: the paper's baseline eq (5) plus
the exact kinetic-energy rate) with the vehicle's own

* mass (sent on the bus as ``VehicleMass``, so the model sees it as environment;
  ``reported_mass_kg`` sends another value -- a body heavier than the bus says),
* ageing: rolling resistance c1, c2 scaled by ``rolling_scale``,
* dragging brake: a constant extra force ``brake_drag_n`` (its power F v),
* ambient temperature and power noise.

Telemetry is encoded with the project's DBC by :mod:`gbe_filters.drivers.can_encode` (the
same path as ``gbe sumo --can-log``) and written one candump log per trip,
``<key>_trip<NN>.log[.gz]``, trips of a vehicle following each other in time.
Used by the fleet tests and ``benchmarks/bench_fleet.py``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from gbe_filters.errors import InputError
from gbe_filters.model.physics import PAPER_VEHICLE, hvac_power

from .telemetry import Telemetry

logger = logging.getLogger(__name__)

SAMPLE_LOG = "sample_drive.log.gz"
TRIP_GAP_S = 1800.0
"""Time between the end of one trip and the start of the next."""


@dataclass(frozen=True)
class SynthVehicle:
    """One vehicle of the synthetic fleet (see the module docstring)."""

    key: str
    mass_kg: float = 1100.0
    rolling_scale: float = 1.0
    brake_drag_n: float = 0.0
    temperature_c: float = 15.0
    seed: int = 0
    reported_mass_kg: float | None = None


def sample_log_path() -> Path | None:
    """The bundled sample log, or None if this installation has none."""
    p = Path(str(resources.files("gbe_filters.data").joinpath(SAMPLE_LOG)))
    return p if p.is_file() else None


def synthetic_profile(duration_s: float = 1200.0, dt: float = 0.2, seed: int = 0) -> Telemetry:
    """The synthetic drive of :func:`gbe_filters.drivers.synthetic.synthetic_telemetry` (cruise phases of 8-30 m/s
    joined by smooth ramps, gentle hills, light headwind) as a speed profile."""
    from gbe_filters.drivers.synthetic import synthetic_telemetry

    return synthetic_telemetry(duration_s=duration_s, dt=dt, seed=seed)


def sample_profile() -> Telemetry | None:
    """Speed, grade and wind profile decoded from the bundled sample log (None if absent)."""
    path = sample_log_path()
    if path is None:
        return None
    from gbe_filters.drivers.candump import read_candump

    from .can_decode import CanDecoder
    from .can_profile import load_dbcs, load_profile, resolve_dbc_paths

    profile = load_profile("gbe-sim")
    frames, _ = read_candump(path)
    tel = CanDecoder(profile, load_dbcs(resolve_dbc_paths(profile, None))).decode(frames)
    return tel if len(tel) > 100 else None


def base_profile(source: str = "auto") -> Telemetry:
    """``"sample"`` (the bundled log), ``"synthetic"`` or ``"auto"`` (sample if installed)."""
    if source not in ("auto", "sample", "synthetic"):
        raise InputError(f"profile source must be auto, sample or synthetic, got {source!r}")
    if source != "synthetic":
        tel = sample_profile()
        if tel is not None:
            return tel
        if source == "sample":
            raise InputError(f"no bundled sample log ({SAMPLE_LOG}) in this installation")
    return synthetic_profile()


def _window(profile: Telemetry, start: int, n: int) -> Telemetry:
    """n samples from ``start``, wrapping around (times continue across the wrap)."""
    m = len(profile)
    idx = (start + np.arange(n)) % m
    dt = np.diff(profile.t, append=profile.t[-1] + np.median(np.diff(profile.t)))
    t = np.concatenate([[0.0], np.cumsum(dt[idx][:-1])])
    return Telemetry(
        t,
        profile.speed_ms[idx],
        profile.power_w[idx],
        profile.temperature_c[idx],
        profile.grade_deg[idx],
        profile.mass_kg[idx],
        profile.wind_ms[idx],
        profile.hvac_w[idx],
    )


def vehicle_trip(
    profile: Telemetry,
    vehicle: SynthVehicle,
    trip: int,
    trip_s: float,
    noise_w: float = 200.0,
    t0: float | None = None,
) -> Telemetry:
    """Telemetry of one trip: a window of the profile driven by this vehicle, starting at ``t0``
    (default ``trip * (trip_s + TRIP_GAP_S)``)."""
    from gbe_filters.model.environment import Environment

    from .sumo_plants import physics_power

    if len(profile) < 2:
        raise InputError("speed profile needs at least 2 samples")
    dt0 = float(np.median(np.diff(profile.t)))
    n = max(int(round(trip_s / dt0)), 2)
    rng = np.random.default_rng([vehicle.seed, trip])
    start = int(rng.integers(0, len(profile)))
    w = _window(profile, start, n)
    env = Environment(temperature_c=vehicle.temperature_c, mass_kg=vehicle.mass_kg)
    dt = np.diff(w.t, prepend=w.t[0] - dt0)
    prev = np.concatenate([[w.speed_ms[0]], w.speed_ms[:-1]])
    params = PAPER_VEHICLE
    power = physics_power(w.speed_ms, prev, w.grade_deg, w.wind_ms, env, dt, params, vehicle.rolling_scale)
    power = power + vehicle.brake_drag_n * w.speed_ms + rng.normal(0.0, noise_w, n)
    t0 = trip * (trip_s + TRIP_GAP_S) if t0 is None else t0
    return Telemetry(
        w.t + t0,
        w.speed_ms,
        power,
        np.full(n, vehicle.temperature_c),
        w.grade_deg,
        np.full(n, vehicle.mass_kg if vehicle.reported_mass_kg is None else vehicle.reported_mass_kg),
        w.wind_ms,
        np.full(n, float(hvac_power(vehicle.temperature_c, params.hvac))),
    )


def write_fleet_logs(
    out_dir: str | os.PathLike,
    vehicles: list[SynthVehicle],
    trips: int = 2,
    trip_s: float = 600.0,
    profile: Telemetry | None = None,
    gz: bool = False,
    noise_w: float = 200.0,
    repeat: int = 1,
) -> list[Path]:
    """Write ``trips`` candump logs per vehicle into ``out_dir``; return their paths.

    Names are ``<key>_trip<NN>.log`` (``.log.gz`` with ``gz``), so
    ``--vehicle-key '^(.+)_trip'`` groups them by vehicle.  ``repeat`` > 1
    writes each trip's frames that many times into its log, back to back 60 s
    apart (:func:`gbe_filters.drivers.synthetic.tile_frames`; large logs for benchmarks:
    cantools encoding, ~35 us a frame, happens once per trip).
    """
    from gbe_filters.drivers.can_encode import TelemetryEncoder
    from gbe_filters.drivers.candump import CandumpWriter
    from gbe_filters.drivers.synthetic import tile_frames

    if trips < 1 or repeat < 1:
        raise InputError("trips and repeat must be >= 1")
    span = repeat * (trip_s + 60.0) + TRIP_GAP_S  # a trip log covers at most this

    out = Path(out_dir)
    if not out.is_dir():
        raise InputError(f"{out}: no such directory")
    prof = base_profile() if profile is None else profile
    paths = []
    for veh in vehicles:
        enc = TelemetryEncoder()
        for j in range(trips):
            frames = enc.encode(vehicle_trip(prof, veh, j, trip_s, noise_w, t0=j * span))
            path = out / f"{veh.key}_trip{j:02d}.log{'.gz' if gz else ''}"
            with CandumpWriter(path) as w:
                w.write_frames(frames if repeat == 1 else tile_frames(frames, repeat, gap_s=60.0))
            paths.append(path)
    logger.info("wrote %d synthetic logs of %d vehicles into %s", len(paths), len(vehicles), out_dir)
    return paths
