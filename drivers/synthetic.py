"""Synthetic drives and CAN logs of the simulated vehicle (tests, benchmarks, demos; no SUMO needed).

A drive of cruise phases at different speeds joined by smooth cosine ramps;
battery power from the paper's baseline (eq 5) plus the kinetic-energy rate
``m v dv/dt`` and noise.  Frames are encoded with ``gbe_sim.dbc`` by
:mod:`gbe_filters.drivers.can_encode` -- the same path as ``gbe sumo --can-log``.
"""

from __future__ import annotations

import numpy as np

from gbe_filters.model.physics import UNIT_DISTANCE_M, baseline_energy, hvac_power

from .frames import CanFrames
from .telemetry import Telemetry


def synthetic_telemetry(
    duration_s: float = 300.0,
    dt: float = 0.1,
    seed: int = 0,
    temperature_c: float = 15.0,
    mass_kg: float = 1100.0,
    wind_ms: float = 2.0,
    noise_w: float = 200.0,
) -> Telemetry:
    """Cruise phases of 60 s (8-30 m/s) joined by 10 s ramps; gentle +-0.5 deg hills."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, dt)
    n = len(t)
    phase_s = 60.0
    levels = rng.uniform(8.0, 30.0, int(duration_s // phase_s) + 2)
    k = np.minimum((t // phase_s).astype(int), len(levels) - 2)
    ramp = np.clip((t - k * phase_s - (phase_s - 10.0)) / 10.0, 0.0, 1.0)
    w = 0.5 - 0.5 * np.cos(np.pi * ramp)
    v = levels[k] * (1 - w) + levels[k + 1] * w
    acc = np.gradient(v, t)
    temp = np.full(n, temperature_c)
    mass = np.full(n, mass_kg)
    grade = 0.5 * np.sin(t / 40.0)
    wind = np.full(n, wind_ms)
    steady_w = baseline_energy(v, temp, mass, grade, wind) / UNIT_DISTANCE_M * v
    power = steady_w + mass * v * acc + rng.normal(0.0, noise_w, n)
    return Telemetry(
        t, v, power, temp, grade, mass, wind, hvac_power(temp)
    )  # the HVAC power the plant drew (eq 11)


def encode_frames(tel: Telemetry) -> CanFrames:
    """CAN frames (gbe_sim.dbc) of a telemetry record."""
    from gbe_filters.drivers.can_encode import TelemetryEncoder

    return TelemetryEncoder().encode(tel)


def tile_frames(frames: CanFrames, copies: int, gap_s: float = 1.0) -> CanFrames:
    """``copies`` back-to-back repetitions of a frame record (timestamps shifted), for big logs."""
    span = float(frames.t[-1] - frames.t[0]) + gap_s
    idx = np.tile(np.arange(len(frames)), copies)
    out = frames.take(idx)
    out.t = out.t + np.repeat(np.arange(copies) * span, len(frames))
    out.line = np.arange(1, len(out) + 1)
    return out
