"""Wind as the user gives it (speed + the direction it blows *from*) and as the model needs it.

The grey-box model (eq 3, 10) takes ``w``, the wind component along the
vehicle's heading, positive = headwind (the relative air speed is v + w).  A
user gives wind like a weather report: ``--wind 10 --wind-from N`` is a 10 m/s
wind blowing from north to south (the paper's Table VIII case).  Headings and
directions are compass bearings in degrees: 0 = north, 90 = east, clockwise
(SUMO's vehicle angle uses the same convention).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import InputError

COMPASS_POINTS: tuple[str, ...] = (
    "N",
    "NNE",
    "NE",
    "ENE",
    "E",
    "ESE",
    "SE",
    "SSE",
    "S",
    "SSW",
    "SW",
    "WSW",
    "W",
    "WNW",
    "NW",
    "NNW",
)
"""The 16 compass points, 22.5 degrees apart, starting at north."""


def parse_direction(text: str | float) -> float:
    """Bearing in degrees [0, 360) from a compass point (``N``, ``SW``, ``NNE`` ...) or a number.

    Raises
    ------
    InputError
        For anything else (one line, names the accepted forms).
    """
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        val = float(text)
    else:
        s = str(text).strip().upper()
        if s in COMPASS_POINTS:
            return COMPASS_POINTS.index(s) * 22.5
        try:
            val = float(s)
        except ValueError:
            raise InputError(
                f"wind direction {text!r} is neither a compass point ({', '.join(COMPASS_POINTS[::2])} ...) "
                "nor a bearing in degrees"
            ) from None
    if not np.isfinite(val):
        raise InputError(f"wind direction {text!r} is not finite")
    return float(val % 360.0)


def headwind(speed_ms: ArrayLike, from_deg: ArrayLike, heading_deg: ArrayLike) -> np.ndarray:
    """Wind component along the heading, positive = headwind (the model's w).

    A wind of speed W blowing from bearing ``from_deg`` against a vehicle
    heading ``heading_deg``: ``w = W cos(from - heading)``.  Driving north into
    a north wind gives ``w = +W``; driving south gives ``-W`` (tailwind).
    """
    w = np.asarray(speed_ms, dtype=float)
    d = np.deg2rad(np.asarray(from_deg, dtype=float) - np.asarray(heading_deg, dtype=float))
    return w * np.cos(d)


def bearing(dx: ArrayLike, dy: ArrayLike) -> np.ndarray:
    """Compass bearing in degrees [0, 360) of a direction vector (x east, y north)."""
    return np.rad2deg(np.arctan2(np.asarray(dx, dtype=float), np.asarray(dy, dtype=float))) % 360.0
