"""The driving environment: ambient temperature, vehicle mass and the wind, as a user gives them.

One type for every stage that is configured with an environment (the SUMO
co-simulation, the router, the demo).  Wind is given like a weather report --
a speed ``wind_speed_ms >= 0`` and the compass bearing it blows *from*
(``wind_from_deg``, 0 = north, 90 = east) -- and turned into the model's ``w``
by :meth:`Environment.headwind`.

Naming convention, used throughout the package: ``wind_speed_ms`` is always
an unsigned wind speed; ``wind_ms`` is always the model's ``w`` of eq (3),
the wind component along the vehicle's heading, **positive = headwind**
(relative air speed ``v + w``), as carried by
:class:`~gbe_filters.drivers.telemetry.Telemetry`,
:class:`~gbe_filters.model.segment.Segment` and the router's per-edge costs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import InputError
from gbe_filters.model.wind import headwind, parse_direction

FIELDS = ("temperature_c", "mass_kg", "wind_speed_ms", "wind_from_deg")


@dataclass(frozen=True)
class Environment:
    """Ambient conditions of a drive (validated on construction).

    Attributes
    ----------
    temperature_c : float
        Ambient temperature, deg C.
    mass_kg : float
        Vehicle mass including load, kg (> 0).
    wind_speed_ms : float
        Wind speed, m/s (>= 0; the direction carries the sign).
    wind_from_deg : float
        Compass bearing the wind blows *from*, degrees clockwise from north.
    """

    temperature_c: float = 15.0
    mass_kg: float = 1000.0
    wind_speed_ms: float = 0.0
    wind_from_deg: float = 0.0

    def __post_init__(self) -> None:
        try:
            vals = tuple(float(getattr(self, f)) for f in FIELDS)
        except (TypeError, ValueError):
            raise InputError(f"environment values must be numbers, got {self}") from None
        if not all(math.isfinite(x) for x in vals):
            raise InputError(f"environment has a NaN or inf value: {self}")
        if vals[1] <= 0.0:
            raise InputError(f"mass must be > 0 kg, got {vals[1]:g}")
        if vals[2] < 0.0:
            raise InputError(f"wind speed must be >= 0 m/s (its direction is wind_from_deg), got {vals[2]:g}")
        for f, v in zip(FIELDS, vals):
            object.__setattr__(self, f, v)
        object.__setattr__(self, "wind_from_deg", vals[3] % 360.0)

    @classmethod
    def make(
        cls,
        temperature_c: float = 15.0,
        mass_kg: float = 1000.0,
        wind_speed_ms: float = 0.0,
        wind_from: str | float = 0.0,
    ) -> Environment:
        """Build with ``wind_from`` as a compass point (``"N"``, ``"SW"`` ...) or degrees."""
        return cls(temperature_c, mass_kg, wind_speed_ms, parse_direction(wind_from))

    def updated(self, **changes: float | str | None) -> Environment:
        """A copy with fields changed (None leaves a field); ``wind_from`` (name or degrees) is accepted too."""
        if "wind_from" in changes:
            wf = changes.pop("wind_from")
            if wf is not None:
                changes["wind_from_deg"] = parse_direction(wf)
        unknown = set(changes) - set(FIELDS)
        if unknown:
            raise InputError(
                f"unknown environment field(s): {', '.join(sorted(unknown))} (known: {', '.join(FIELDS)})"
            )
        kept = cast(
            dict[str, Any], {k: v for k, v in changes.items() if v is not None}
        )  # checked by __post_init__
        return replace(self, **kept)

    def headwind(self, heading_deg: ArrayLike) -> np.ndarray:
        """The model's ``w`` for a vehicle heading ``heading_deg`` (positive = headwind)."""
        return headwind(self.wind_speed_ms, self.wind_from_deg, heading_deg)

    def to_dict(self) -> dict[str, float]:
        return {f: float(getattr(self, f)) for f in FIELDS}
