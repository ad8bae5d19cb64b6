"""Synthetic CAN logs for the CAN tests: telemetry -> gbe_sim.dbc frames -> candump log.

A drive of cruise phases at different speeds joined by smooth ramps; battery
power from the paper's baseline (eq 5) plus the kinetic-energy rate m v dv/dt,
so the logs look like the simulated vehicle's.  Frames are encoded with
cantools by :mod:`drivers.can_encode` (the same path as ``gbe sumo --can-log``).
"""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

from drivers.can_encode import CandumpWriter, TelemetryEncoder, candump_lines
from drivers.telemetry import Telemetry
from gbe_filters.physics import UNIT_DISTANCE_M, baseline_energy


def synthetic_telemetry(duration_s: float = 300.0, dt: float = 0.1, seed: int = 0,
                        temperature_c: float = 15.0, mass_kg: float = 1100.0) -> Telemetry:  # fmt: skip
    """A drive with cruise phases (8-30 m/s) joined by 10 s cosine ramps."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, dt)
    n = len(t)
    phase_s = 60.0
    levels = rng.uniform(8.0, 30.0, int(duration_s // phase_s) + 2)
    k = np.minimum((t // phase_s).astype(int), len(levels) - 2)
    tau = t - k * phase_s
    ramp = np.clip((tau - (phase_s - 10.0)) / 10.0, 0.0, 1.0)
    w = 0.5 - 0.5 * np.cos(np.pi * ramp)
    v = levels[k] * (1 - w) + levels[k + 1] * w
    acc = np.gradient(v, t)
    temp = np.full(n, temperature_c)
    mass = np.full(n, mass_kg)
    grade = 0.5 * np.sin(t / 40.0)
    wind = np.full(n, 2.0)
    steady_w = baseline_energy(v, temp, mass, grade, wind) / UNIT_DISTANCE_M * v  # W at speed v
    power = steady_w + mass * v * acc + rng.normal(0.0, 200.0, n)
    return Telemetry(t, v, power, temp, grade, mass, wind, np.full(n, 500.0))


def encode(tel: Telemetry):
    """CAN frames of a telemetry record (gbe_sim.dbc)."""
    return TelemetryEncoder().encode(tel)


def write_log(path: str | Path, tel: Telemetry | None = None, **kw) -> Path:
    """Write a candump log (``.gz`` compresses) of ``tel`` (default :func:`synthetic_telemetry`)."""
    tel = synthetic_telemetry(**kw) if tel is None else tel
    with CandumpWriter(path) as w:
        w.write_frames(encode(tel))
    return Path(path)


def log_text(tel: Telemetry | None = None, **kw) -> str:
    """candump text of a telemetry record."""
    tel = synthetic_telemetry(**kw) if tel is None else tel
    return candump_lines(encode(tel))


def write_text(path: str | Path, text: str | bytes) -> Path:
    """Write log text (gzip if the name ends in .gz)."""
    data = text.encode() if isinstance(text, str) else text
    path = Path(path)
    path.write_bytes(gzip.compress(data) if path.suffix == ".gz" else data)
    return path
