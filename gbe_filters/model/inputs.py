"""Validation of numerical inputs at the library boundary (Table IV ranges)."""

from __future__ import annotations

import warnings
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike

from gbe_filters.errors import InputError
from gbe_filters.model.parameters import range_tol

TABLE_IV_RANGES: dict[str, tuple[float, float]] = {
    "temperature_c": (-20.0, 50.0),
    "mass_kg": (1000.0, 1200.0),
    "grade_deg": (-4.0, 4.0),
    "wind_ms": (-20.0, 20.0),
}
"""Environment ranges of the paper's Table IV, the domain the model is trained on."""

ENV_RANGE_KEYS = ("temperature_c", "mass_kg", "grade_deg", "wind_ms")
"""Environment names that :func:`check_environment` checks against a range."""

SPEED_RANGE_MS = (5.0, 44.0)
"""Speed range of the training data (Section V)."""


class ExtrapolationWarning(UserWarning):
    """An environment outside the Table IV ranges was evaluated on request."""


def as_float_arrays(**arrays: ArrayLike) -> dict[str, np.ndarray]:
    """Convert to float arrays, broadcast them together and reject NaN/inf.

    Raises
    ------
    InputError
        If an input is not numeric, the shapes do not broadcast, or a value is
        not finite.
    """
    out: dict[str, np.ndarray] = {}
    for name, a in arrays.items():
        try:
            arr = np.asarray(a, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{name}: not numeric ({exc})") from None
        out[name] = arr
    try:
        shapes = np.broadcast_shapes(*(a.shape for a in out.values()))
    except ValueError:
        desc = ", ".join(f"{k}{v.shape}" for k, v in out.items())
        raise InputError(f"input shapes do not broadcast: {desc}") from None
    for name, arr in out.items():
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{name}: contains NaN or inf")
        out[name] = np.broadcast_to(arr, shapes)
    return out


def check_environment(
    speed: ArrayLike,
    temperature: ArrayLike,
    mass: ArrayLike,
    grade_deg: ArrayLike,
    wind: ArrayLike,
    allow_extrapolation: bool = False,
    ranges: Mapping[str, tuple[float, float]] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Validate (speed, environment) and return broadcast float arrays.

    Speed must be > 0 (the 1/v term), mass > 0, grade within +-90 degrees and the temperature above
    absolute zero, with or without ``allow_extrapolation``.  Environments outside ``ranges`` (name
    -> (lo, hi) for ``temperature_c``, ``mass_kg``, ``grade_deg``,
    ``wind_ms``; default Table IV, a model's own are
    :attr:`GreyBoxModel.ranges <gbe_filters.model.greybox.GreyBoxModel.ranges>`)
    raise :class:`~gbe_filters.errors.InputError` unless ``allow_extrapolation`` is set, in which
    case an :class:`ExtrapolationWarning` is issued.  Other keys of
    ``ranges`` (``speed_ms``) are not checked here.
    """
    a = as_float_arrays(
        speed=speed, temperature_c=temperature, mass_kg=mass, grade_deg=grade_deg, wind_ms=wind
    )
    if np.any(a["speed"] <= 0.0):
        raise InputError("speed must be > 0 m/s (the model has a 1/v term)")
    # what no extrapolation can mean: no car, a wall, below absolute zero
    if np.any(a["mass_kg"] <= 0.0):
        raise InputError("mass must be > 0 kg")
    if np.any(np.abs(a["grade_deg"]) >= 90.0):
        raise InputError("grade must lie between -90 and 90 degrees")
    if np.any(a["temperature_c"] <= -273.15):
        raise InputError("temperature must be above absolute zero (-273.15 degC)")
    rng = TABLE_IV_RANGES if ranges is None else ranges
    table_iv = all(tuple(map(float, rng[k])) == TABLE_IV_RANGES[k] for k in ENV_RANGE_KEYS if k in rng)
    what = "the Table IV range" if table_iv else "the model's range"
    for name in ENV_RANGE_KEYS:
        if name not in rng:
            continue
        lo, hi = rng[name]
        x = a[name]
        tol = range_tol(lo, hi)
        if x.size and (x.min() < lo - tol or x.max() > hi + tol):
            msg = f"{name} outside {what} [{lo:g}, {hi:g}] (got {x.min():g}..{x.max():g})"
            if not allow_extrapolation:
                raise InputError(msg + "; pass allow_extrapolation=True to evaluate anyway")
            warnings.warn(msg + "; extrapolating", ExtrapolationWarning, stacklevel=3)
    return a["speed"], a["temperature_c"], a["mass_kg"], a["grade_deg"], a["wind_ms"]
