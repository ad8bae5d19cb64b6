"""Units, sign conventions and plausibility ranges of profile fields (shared by the CAN and CSV profiles).

A profile entry (a DBC signal in a CAN profile, a column in a CSV profile)
carries the same conversion keys::

    current = { signal = "PackCurrent", unit = "A", discharge = "positive", scale = 1.0, valid = [-500, 500] }
    current = { column = "Pack Amps", unit = "A", discharge = "positive", valid = [-500, 500] }

``unit`` (one of :data:`UNITS` for that field), ``scale`` (an extra factor,
e.g. 50 for "50 W per count"), ``sign`` (+1/-1), a sign word where a field has
one (:data:`SIGN_WORDS`: ``discharge`` for current and power, ``positive`` for
wind, grade and acceleration) and ``valid = [lo, hi]``, the plausibility range of the *raw*
value (before unit and scale).  :func:`parse_conversion` checks them and
returns a :class:`Conversion`; ``value = sign * scale * (raw * factor + offset)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gbe_filters.errors import ProfileError

# unit -> (factor, offset) onto the telemetry unit: value_si = raw * factor + offset
UNITS: dict[str, dict[str, tuple[float, float]]] = {
    "time": {"s": (1.0, 0.0), "ms": (1e-3, 0.0), "us": (1e-6, 0.0), "min": (60.0, 0.0), "h": (3600.0, 0.0)},
    "speed": {"m/s": (1.0, 0.0), "km/h": (1 / 3.6, 0.0), "kph": (1 / 3.6, 0.0), "mph": (0.44704, 0.0)},
    "voltage": {"V": (1.0, 0.0), "mV": (1e-3, 0.0), "kV": (1e3, 0.0)},
    "current": {"A": (1.0, 0.0), "mA": (1e-3, 0.0), "kA": (1e3, 0.0)},
    "power": {"W": (1.0, 0.0), "kW": (1e3, 0.0)},
    "temperature": {"degC": (1.0, 0.0), "C": (1.0, 0.0), "K": (1.0, -273.15), "degF": (5 / 9, -160 / 9)},
    "hvac_power": {"W": (1.0, 0.0), "kW": (1e3, 0.0)},
    "aux_power": {"W": (1.0, 0.0), "kW": (1e3, 0.0)},
    "grade": {"deg": (1.0, 0.0), "rad": (180 / math.pi, 0.0), "percent": (math.nan, 0.0)},
    "elevation": {"m": (1.0, 0.0), "ft": (0.3048, 0.0), "km": (1e3, 0.0)},
    "mass": {"kg": (1.0, 0.0), "t": (1e3, 0.0)},
    "wind": {"m/s": (1.0, 0.0), "km/h": (1 / 3.6, 0.0)},
    "acceleration": {"m/s^2": (1.0, 0.0), "m/s2": (1.0, 0.0), "g": (9.80665, 0.0)},
    "soc": {"%": (1.0, 0.0), "percent": (1.0, 0.0), "fraction": (100.0, 0.0)},
    "cabin_temperature": {
        "degC": (1.0, 0.0),
        "C": (1.0, 0.0),
        "K": (1.0, -273.15),
        "degF": (5 / 9, -160 / 9),
    },
}
"""Accepted units per field (grade in percent is converted with atan; a state of charge is kept in percent)."""

SIGN_WORDS: dict[str, tuple[str, dict[str, float]]] = {
    "current": ("discharge", {"positive": 1.0, "negative": -1.0}),
    "power": ("discharge", {"positive": 1.0, "negative": -1.0}),
    "wind": ("positive", {"headwind": 1.0, "tailwind": -1.0}),
    "grade": ("positive", {"uphill": 1.0, "downhill": -1.0}),
    "acceleration": ("positive", {"forward": 1.0, "backward": -1.0}),
}
"""Fields with a sign word: (key, {word: sign}).  Current and power must say which sign is discharge."""

CONVERSION_KEYS = frozenset({"unit", "scale", "sign", "valid", "discharge", "positive"})
"""The keys :func:`parse_conversion` reads from a profile entry."""

_MUST_SAY_SIGN = ("current", "power")


@dataclass(frozen=True)
class Conversion:
    """Raw value -> telemetry unit: ``raw * factor + offset`` (``factor`` includes scale and sign).

    Grade in percent is ``factor * degrees(atan(raw / 100)) + offset``.  ``valid``
    is the plausibility range of the raw value.
    """

    unit: str = ""
    factor: float = 1.0
    offset: float = 0.0
    percent_grade: bool = False
    valid: tuple[float, float] = (-math.inf, math.inf)

    def convert(self, x) -> np.ndarray:
        """Raw value(s) -> telemetry unit (numpy arrays welcome)."""
        return convert_values(x, self.factor, self.offset, self.percent_grade)

    def in_range(self, x: np.ndarray) -> np.ndarray:
        """Which raw values lie inside ``valid`` (NaN never does)."""
        lo, hi = self.valid
        return (x >= lo) & (x <= hi)


def convert_values(x, factor: float, offset: float, percent_grade: bool = False) -> np.ndarray:
    """``x * factor + offset`` (``factor * degrees(atan(x / 100)) + offset`` for a grade in percent)."""
    x = np.asarray(x, dtype=float)
    if percent_grade:
        return factor * np.rad2deg(np.arctan(x / 100.0)) + offset
    return x * factor + offset


PHYSICAL_LIMITS: dict[str, tuple[float, float]] = {
    "speed": (-150.0, 150.0),  # m/s (540 km/h; reverse allowed, clamped to 0 later)
    "voltage": (0.0, 2000.0),  # V
    "current": (-5000.0, 5000.0),  # A
    "power": (-2e6, 2e6),  # W
    "temperature": (-80.0, 100.0),  # degC, ambient
    "hvac_power": (-50_000.0, 50_000.0),  # W
    "aux_power": (-50_000.0, 50_000.0),  # W
    "grade": (-45.0, 45.0),  # deg
    "elevation": (-500.0, 9000.0),  # m
    "mass": (50.0, 100_000.0),  # kg
    "wind": (-100.0, 100.0),  # m/s
    "acceleration": (-100.0, 100.0),  # m/s^2, longitudinal specific force (about 10 g)
    "soc": (0.0, 100.0),  # %, state of charge
    "cabin_temperature": (-80.0, 100.0),  # degC, cabin air
}
"""Physical range of each field in its telemetry unit: values outside are dropped and counted
(``invalid``/``out_of_range``) even when the profile gives no ``valid`` range, so one corrupt but finite
value (a float32 3e38 km/h) can never enter the integration."""

SCALE_RANGE = (1e-9, 1e9)
"""Magnitudes a profile ``scale`` may have."""


def physical_range(field_name: str, valid: tuple[float, float]) -> tuple[float, float]:
    """A profile's ``valid`` range cut to the field's :data:`PHYSICAL_LIMITS` (unchanged for unknown fields)."""
    lim = PHYSICAL_LIMITS.get(field_name)
    if lim is None:
        return valid
    return max(valid[0], lim[0]), min(valid[1], lim[1])


def parse_conversion(field_name: str, d: dict, where: str) -> Conversion:
    """The unit, scale, sign and valid keys of a profile entry; raises :class:`~gbe_filters.errors.ProfileError` (one line).

    Parameters
    ----------
    field_name : telemetry field (a key of :data:`UNITS`)
    d : the entry's table (other keys are the caller's business)
    where : prefix of error messages, e.g. ``"profile.toml: signals.current"``
    """
    units = UNITS[field_name]
    unit = d.get("unit")
    if unit not in units:
        raise ProfileError(f"{where}: unit {unit!r} not one of {', '.join(units)}")
    factor, offset = units[unit]
    percent = field_name == "grade" and unit == "percent"
    if percent:
        factor = 1.0
    try:
        scale = float(d.get("scale", 1.0))
        sign = float(d.get("sign", 1.0))
    except (TypeError, ValueError):
        raise ProfileError(f"{where}: scale and sign must be numbers") from None
    if not (math.isfinite(scale) and SCALE_RANGE[0] <= abs(scale) <= SCALE_RANGE[1]) or sign not in (
        1.0,
        -1.0,
    ):
        raise ProfileError(
            f"{where}: scale must be finite with magnitude in [{SCALE_RANGE[0]:g}, {SCALE_RANGE[1]:g}], "
            "sign +1 or -1"
        )
    if field_name in SIGN_WORDS:
        key, words = SIGN_WORDS[field_name]
        word = d.get(key)
        if word is None and field_name in _MUST_SAY_SIGN:
            raise ProfileError(f'{where}: say which sign is discharge: discharge = "positive" or "negative"')
        if word is not None:
            if not isinstance(word, str) or word not in words:
                raise ProfileError(f"{where}: {key} must be one of {', '.join(words)}")
            sign *= words[word]
    for sign_key in ("discharge", "positive"):  # not ``k``: that name is the float gain below
        if sign_key in d and (field_name not in SIGN_WORDS or SIGN_WORDS[field_name][0] != sign_key):
            raise ProfileError(f"{where}: key {sign_key!r} does not apply to {field_name}")
    valid = d.get("valid", [-math.inf, math.inf])
    try:
        lo, hi = (float(x) for x in valid)
    except (TypeError, ValueError):
        raise ProfileError(f"{where}: valid must be [low, high]") from None
    if not lo <= hi:
        raise ProfileError(f"{where}: valid range [{lo}, {hi}] is empty")
    k = scale * sign
    return Conversion(unit, factor * k, offset * k, percent, (lo, hi))
