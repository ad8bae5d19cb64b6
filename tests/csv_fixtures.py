"""Synthetic CSV logs in the LeafSpy Pro and TUM BMW i3 layouts, generated in the tests (no real data).

Only the structure is copied from the formats -- column names at their
positions, delimiters, header versions, encodings, sign conventions; every
value is generated here.
"""

from __future__ import annotations

import gzip
from dataclasses import dataclass
from pathlib import Path

import numpy as np

LEAF_COLUMNS = {
    0: "Date/Time",
    1: "Lat",
    2: "Long",
    3: "Elv",
    4: "Speed",
    5: "Gids",
    6: "SOC",
    8: "Pack Volts",
    9: "Pack Amps",
    123: "Odo(km)",
    130: "Ambient",
    134: "epoch time",
    135: "Motor Pwr(100w)",
    136: "Aux Pwr(100w)",
    137: "A/C Pwr(250w)",
    139: "Est Pwr A/C(50w)",
    140: "Est Pwr Htr(250w)",
    141: "Plug State",
}
LEAF_VERSIONS = (155, 158, 159)
EPOCH0 = 1_500_000_000


@dataclass
class Drive:
    """One generated drive: per-sample values in the units the logs use."""

    t: np.ndarray  # s from the start
    speed_kmh: np.ndarray
    volts: np.ndarray
    amps: np.ndarray  # discharge positive (LeafSpy's convention)
    ambient_c: np.ndarray
    elevation_m: np.ndarray
    ac_w: np.ndarray
    heater_w: np.ndarray
    aux_w: np.ndarray
    soc_pct: np.ndarray | None = None  # battery state of charge, % (None: the logs write 0)

    def __len__(self) -> int:
        return len(self.t)


def drive(n: int = 200, dt: float = 5.0, seed: int = 0) -> Drive:
    """A hilly stop-and-go drive with HVAC and aux loads (quantised as LeafSpy quantises them)."""
    rng = np.random.default_rng(seed)
    t = np.round(np.arange(n) * dt + rng.uniform(0, 0.08 * dt, n), 2)
    v = np.clip(
        45 + 25 * np.sin(np.arange(n) / 15) + rng.normal(0, 3, n) * min(1.0, dt / 5.0), 0, None
    )  # 3 km/h per 5 s
    v[n // 3 : n // 3 + 5] = 0.0
    v = np.round(v, 1)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / 3.6 * np.diff(t))])
    elev = np.round(1000 + 60 * np.sin(s / 1500.0))
    amps = np.round(20 + 0.8 * (v - 40) + rng.normal(0, 5, n), 3)
    return Drive(
        t,
        v,
        np.round(380 - 0.05 * amps, 2),
        amps,
        np.round(22 + rng.normal(0, 0.5, n), 1),
        elev,
        50.0 * rng.integers(0, 30, n),
        250.0 * rng.integers(0, 4, n),
        100.0 * rng.integers(1, 4, n),
        np.round(70.0 - 10.0 * s / max(s[-1], 1.0), 4),  # below every preset's regen taper
    )


def leaf_header(version: int) -> list[str]:
    names = [f"Col{i}" for i in range(version)]
    for i, nm in LEAF_COLUMNS.items():
        names[i] = nm
    if version >= 158:
        names[135] = "Motor Pwr(w)"
        names[155:158] = [" Speed1", " Speed2", "Wiper Status"]
    if version == 159:
        names[158] = "Torque Nm"
    return names


def ambient_f(c: np.ndarray) -> np.ndarray:
    return c * 9 / 5 + 32


def leaf_row(d: Drive, k: int, version: int) -> list[str]:
    row = ["0"] * version
    row[0] = "05/01/2017 08:00:00"
    row[1] = row[2] = "0 0.0"
    row[3] = f"{d.elevation_m[k]:.0f}"
    row[4] = f"{d.speed_kmh[k]:.1f}"
    row[6] = f"{d.soc_pct[k] * 1e4:.0f}" if d.soc_pct is not None else "0"  # percent x 10000
    row[8] = f"{d.volts[k]:.2f}"
    row[9] = f"{d.amps[k]:.3f}"
    row[20] = "none"
    row[130] = f"{ambient_f(d.ambient_c[k]):.6g}"
    row[134] = f"{EPOCH0 + d.t[k]:.1f}"
    row[136] = f"{d.aux_w[k] / 100:.0f}"
    row[137] = f"{round(d.ac_w[k] / 250):.0f}"
    row[139] = f"{d.ac_w[k] / 50:.0f}"
    row[140] = f"{d.heater_w[k] / 250:.0f}"
    return row


def leaf_text(d: Drive, version: int = 155, header: bool = True, rows: range | None = None) -> str:
    """A LeafSpy log; version 159 rows carry a 160th, unnamed value, like the real ones."""
    lines = [",".join(leaf_header(version))] if header else []
    for k in rows if rows is not None else range(len(d)):
        lines.append(",".join(leaf_row(d, k, version)) + (",0" if version == 159 else ""))
    return "\r\n".join(lines) + "\r\n"


I3_SUMMER = [
    "Time [s]",
    "Velocity [km/h]",
    "Elevation [m]",
    "Throttle [%]",
    "Longitudinal Acceleration [m/s^2]",
    "Battery Voltage [V]",
    "Battery Current [A]",
    "SoC [%]",
    "Heating Power CAN [kW]",
    "AirCon Power [kW]",
    "Ambient Temperature [°C]",
    "Cabin Temperature Sensor [°C]",  # in every trip of the TUM set
]
I3_WITH_HEATER = I3_SUMMER + ["Heater Voltage [V]", "Heater Current [A]"]
I3_WINTER = I3_WITH_HEATER + ["Temperature Vent right [°C] ", "Temperature Vent right [°C]"]


def i3_specific_force(d: Drive) -> np.ndarray:
    """What the i3's longitudinal accelerometer reads on the drive: dv/dt + g sin(grade of the elevation)."""
    v = d.speed_kmh / 3.6
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(d.t))])
    slope = 60.0 / 1500.0 * np.cos(s / 1500.0)  # of the profile 1000 + 60 sin(s / 1500) the elevation rounds
    return np.gradient(v, d.t) + 9.80665 * np.sin(np.arctan(slope))


def i3_bytes(d: Drive, columns: list[str], speed_name: str = "Velocity [km/h]") -> bytes:
    """A TUM i3 log: ';'-separated, Latin-1, current negative = discharge, heater as V x A."""
    acc = i3_specific_force(d)
    value = {
        "Longitudinal Acceleration [m/s^2]": lambda k: f"{acc[k]:.4f}",
        "Time [s]": lambda k: f"{d.t[k]:.2f}",
        "Velocity [km/h]": lambda k: f"{d.speed_kmh[k]:.2f}",
        "Elevation [m]": lambda k: f"{d.elevation_m[k]:.2f}",
        "Battery Voltage [V]": lambda k: f"{d.volts[k]:.2f}",
        "Battery Current [A]": lambda k: f"{-d.amps[k]:.3f}",
        "Heating Power CAN [kW]": lambda k: "5.32",  # unreliable: must not be used
        "AirCon Power [kW]": lambda k: f"{d.ac_w[k] / 1000:.2f}",
        "Ambient Temperature [°C]": lambda k: f"{d.ambient_c[k]:.1f}",
        "Cabin Temperature Sensor [°C]": lambda k: f"{d.ambient_c[k] + 2.0:.1f}",
        "SoC [%]": lambda k: f"{d.soc_pct[k]:.1f}" if d.soc_pct is not None else "1",
        "Heater Voltage [V]": lambda k: f"{d.volts[k]:.2f}" if d.heater_w[k] else "0",
        "Heater Current [A]": lambda k: f"{d.heater_w[k] / d.volts[k]:.6f}" if d.heater_w[k] else "0",
    }
    head = [speed_name if c == "Velocity [km/h]" else c for c in columns]
    lines = [";".join(head)]
    for k in range(len(d)):
        lines.append(";".join(value.get(c, lambda k: "1")(k) for c in columns))
    return ("\n".join(lines) + "\n").encode("latin-1")


def write(path: Path, data: str | bytes, gz: bool = False) -> Path:
    raw = data.encode("latin-1") if isinstance(data, str) else data
    path.write_bytes(gzip.compress(raw) if gz else raw)
    return path
