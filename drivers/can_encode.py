"""Telemetry -> CAN frames with the project's DBC (``gbe_filters/data/gbe_sim.dbc``).

The SUMO driver's way onto a bus: every telemetry sample becomes a
``GBE_Drive`` (speed, acceleration, heading) and a ``GBE_Battery`` frame (pack
voltage and current, positive = discharge); ``GBE_Environment`` (temperature,
grade, headwind, HVAC power) and ``GBE_Vehicle`` (mass, distance since the
previous ``GBE_Vehicle`` frame) precede them every ``slow_period_s``.  Frames are
encoded with cantools and come out as :class:`gbe_filters.drivers.frames.CanFrames`, so the
same columns go to a candump ``-l`` log (:class:`~gbe_filters.drivers.candump.CandumpWriter`, written
atomically) or onto any python-can bus (:func:`send_frames`).

Battery power is split into voltage and current with a simple pack model
(open-circuit voltage and internal resistance, :class:`PackModel`): ``V = U0 -
R I`` and ``V I = P``, so that ``V * I`` decoded from the frames is the plant's
power up to the DBC's quantisation (0.01 V x 0.05 A).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np

from gbe_filters.errors import CanEncodeError

from .frames import CanFrames
from .telemetry import Telemetry

if TYPE_CHECKING:
    from cantools.database.can import Database

GBE_SIM_DBC = "gbe_sim.dbc"
"""Wall-clock time of simulated t = 0 in written logs (candump timestamps are epoch seconds)."""


def gbe_sim_dbc_path() -> Path:
    """Path of the bundled DBC of the simulated vehicle."""
    return Path(str(resources.files("gbe_filters.data").joinpath(GBE_SIM_DBC)))


@dataclass(frozen=True)
class PackModel:
    """Battery pack as an open-circuit voltage behind an internal resistance."""

    open_circuit_v: float = 360.0
    resistance_ohm: float = 0.08

    def split(self, power_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(voltage V, current A, discharge +) with ``V = U0 - R I`` and ``V I = P``."""
        p = np.asarray(power_w, dtype=float)
        u0, r = self.open_circuit_v, self.resistance_ohm
        disc = np.maximum(u0 * u0 - 4.0 * r * p, 0.0)
        current = (u0 - np.sqrt(disc)) / (2.0 * r)
        return u0 - r * current, current


class TelemetryEncoder:
    """Encode telemetry (plus kinematics the model does not need) as CAN frames.

    Parameters
    ----------
    dbc : path of the DBC (default: the bundled ``gbe_sim.dbc``).
    slow_period_s : period of the environment and vehicle frames.
    pack : voltage/current split of the battery power.
    channel : interface name written into logs.
    """

    MESSAGES = ("GBE_Drive", "GBE_Battery", "GBE_Environment", "GBE_Vehicle")

    def __init__(
        self,
        dbc: str | os.PathLike | None = None,
        slow_period_s: float = 1.0,
        pack: PackModel | None = None,
        channel: str = "vcan0",
    ) -> None:
        import cantools

        path = Path(dbc) if dbc is not None else gbe_sim_dbc_path()
        try:
            # a CAN database once it has the messages below (a diagnostics one, .cdd, has none)
            self.db = cast("Database", cantools.database.load_file(str(path)))
        except Exception as exc:  # cantools raises many kinds
            raise CanEncodeError(
                f"{path}: cannot load DBC ({str(exc).splitlines()[0] if str(exc) else exc})"
            ) from None
        names = {m.name for m in getattr(self.db, "messages", ())}
        missing = [m for m in self.MESSAGES if m not in names]
        if missing:
            raise CanEncodeError(f"{path}: DBC lacks message(s) {', '.join(missing)}")
        self.slow_period_s = float(slow_period_s)
        self.pack = pack or PackModel()
        self.channel = channel
        self._counter = {"GBE_Drive": 0, "GBE_Battery": 0}
        self._next_slow = -np.inf
        self._odo_at_slow: float | None = None

    def _encode(self, name: str, values: dict[str, float]) -> bytes:
        msg = self.db.get_message_by_name(name)
        clipped = {}
        for sig in msg.signals:
            if sig.name not in values:
                continue
            x = float(values[sig.name])
            lo = sig.minimum if sig.minimum is not None else -np.inf
            hi = sig.maximum if sig.maximum is not None else np.inf
            clipped[sig.name] = min(max(x, lo), hi)
        return msg.encode(clipped, padding=True)

    def encode(
        self,
        tel: Telemetry,
        accel_ms2: np.ndarray | None = None,
        heading_deg: np.ndarray | None = None,
        odometer_m: np.ndarray | None = None,
    ) -> CanFrames:
        """Frames for one telemetry chunk (call chunk after chunk: counters and slow frames carry on).

        Within a sample the frames are 100 us apart so timestamps are strictly increasing
        (``GBE_Environment`` at t - 0.2 ms, ``GBE_Vehicle`` at t - 0.1 ms when due, then
        ``GBE_Drive`` at t and ``GBE_Battery`` at t + 0.1 ms); samples must be > 0.4 ms apart.
        """
        n = len(tel)
        acc = np.zeros(n) if accel_ms2 is None else np.asarray(accel_ms2, dtype=float)
        head = np.zeros(n) if heading_deg is None else np.asarray(heading_deg, dtype=float)
        if odometer_m is None:
            odometer_m = np.cumsum(tel.speed_ms * np.diff(tel.t, prepend=tel.t[0] if n else 0.0))
        volt, amp = self.pack.split(tel.power_w)
        ts: list[float] = []
        ids: list[int] = []
        data: list[bytes] = []

        def add(t: float, name: str, values: dict[str, float]) -> None:
            ts.append(t)
            ids.append(self.db.get_message_by_name(name).frame_id)
            data.append(self._encode(name, values))

        for k in range(n):
            t = float(tel.t[k])
            c = self._counter
            if t >= self._next_slow:  # slow frames just before the sample, so decoders hold them already
                hv = tel.hvac_w[k]
                add(
                    t - 2e-4,
                    "GBE_Environment",
                    {
                        "AmbientTemperature": tel.temperature_c[k],
                        "RoadGrade": tel.grade_deg[k],
                        "HeadwindSpeed": tel.wind_ms[k],
                        "HvacPower": hv if np.isfinite(hv) else 0.0,
                    },
                )
                odo = float(odometer_m[k])
                delta = 0.0 if self._odo_at_slow is None else odo - self._odo_at_slow
                self._odo_at_slow = odo
                add(t - 1e-4, "GBE_Vehicle", {"VehicleMass": tel.mass_kg[k], "OdometerDelta": delta})
                self._next_slow = t + self.slow_period_s - 1e-9
            add(
                t,
                "GBE_Drive",
                {
                    "VehicleSpeed": tel.speed_ms[k] * 3.6,
                    "Acceleration": acc[k],
                    "Heading": head[k] % 360.0,
                    "DriveCounter": c["GBE_Drive"],
                },
            )
            add(
                t + 1e-4,
                "GBE_Battery",
                {"PackVoltage": volt[k], "PackCurrent": amp[k], "BatteryCounter": c["GBE_Battery"]},
            )
            c["GBE_Drive"] = (c["GBE_Drive"] + 1) % 256
            c["GBE_Battery"] = (c["GBE_Battery"] + 1) % 256
        m = len(ts)
        buf = np.zeros((m, 8), np.uint8)
        dlc = np.zeros(m, np.uint8)
        for i, d in enumerate(data):
            buf[i, : len(d)] = np.frombuffer(d, np.uint8)
            dlc[i] = len(d)
        return CanFrames(
            np.array(ts, dtype=float),
            np.array(ids, np.uint32),
            np.zeros(m, bool),
            dlc,
            buf,
            np.zeros(m, bool),
            np.zeros(m, np.int16),
            [self.channel],
            np.zeros(m, np.int64),
        )


def send_frames(frames: CanFrames, bus, realtime: float = 0.0, t0_wall: float | None = None) -> int:
    """Send frames onto a python-can bus; ``realtime`` > 0 paces them (1 = real time, 2 = twice as fast).

    Returns the number of frames sent.  Pacing is relative to ``t0_wall``
    (``time.monotonic()`` of simulated t = 0; default: the first frame now).
    """
    import can

    if len(frames) == 0:
        return 0
    start = time.monotonic() if t0_wall is None else t0_wall
    base = float(frames.t[0]) if t0_wall is None else 0.0
    for i in range(len(frames)):
        if realtime > 0:
            delay = start + (float(frames.t[i]) - base) / realtime - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        n = int(frames.dlc[i])
        bus.send(
            can.Message(
                timestamp=float(frames.t[i]),
                arbitration_id=int(frames.can_id[i]),
                is_extended_id=bool(frames.extended[i]),
                data=bytes(frames.data[i, :n]),
            )
        )
    return len(frames)
