"""The unit-distance ``Segment``: input of both online update paths.

Drivers (CAN replay, live bus, SUMO) integrate telemetry into segments; the
estimators and the comparison API consume them.  Nothing downstream knows the
source.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class Segment:
    """One driven segment, already reduced to steady-state quantities.

    Attributes
    ----------
    distance_m : float
        Distance driven (m), normally the unit distance (500 m).
    duration_s : float
        Time taken (s).
    speed_ms : float
        Mean speed = distance / duration (m/s).
    energy_j : float
        Net battery energy delivered over the segment (J, discharge positive),
        corrected for the change of kinetic energy (steady-state equivalent).
    temperature_c, mass_kg, grade_deg, wind_ms : float
        Mean environment over the segment (wind positive = headwind).
    t_start : float
        Timestamp of the segment's start (s, source clock).
    regen_j : float
        Energy recovered (charging) within the segment, J >= 0 (informational).
    steady : bool
        False if the speed varied too much to count as steady (flagged).
    """

    distance_m: float
    duration_s: float
    speed_ms: float
    energy_j: float
    temperature_c: float
    mass_kg: float
    grade_deg: float
    wind_ms: float
    t_start: float = 0.0
    regen_j: float = 0.0
    steady: bool = True

    def to_dict(self) -> dict:
        return asdict(self)
