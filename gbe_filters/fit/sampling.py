"""Latin hypercube designs over the training ranges (Section V): Table IV or a vehicle's own."""

from __future__ import annotations

from collections.abc import Mapping
from typing import cast

import numpy as np
from scipy.stats import qmc

from gbe_filters.model.inputs import SPEED_RANGE_MS, TABLE_IV_RANGES

ENV_KEYS = ("temperature_c", "mass_kg", "grade_deg", "wind_ms")


def lhs(n: int, bounds: list[tuple[float, float]], rng: np.random.Generator) -> np.ndarray:
    """``n`` Latin-hypercube points in the box ``bounds``, shape (n, len(bounds))."""
    u = qmc.LatinHypercube(d=len(bounds), rng=rng).random(n)
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    return lo + u * (hi - lo)


def environment_sets(
    n: int,
    rng: np.random.Generator,
    wind: tuple[float, float] | None = None,
    ranges: Mapping[str, tuple[float, float]] | None = None,
) -> dict[str, np.ndarray]:
    """``n`` environment sets over ``ranges`` (default Table IV; optionally another wind range)."""
    src = TABLE_IV_RANGES if ranges is None else ranges
    bounds = cast(list[tuple[float, float]], [tuple(src[k]) for k in ENV_KEYS])  # (low, high) pairs
    if wind is not None:
        bounds[3] = wind
    pts = lhs(n, bounds, rng)
    return {k: pts[:, i] for i, k in enumerate(ENV_KEYS)}


def speed_sets(
    n_sets: int, n_points: int, rng: np.random.Generator, speed_range: tuple[float, float] | None = None
) -> np.ndarray:
    """Independent 1-D Latin-hypercube speed designs over ``speed_range`` (default 5-44 m/s), shape (n_sets, n_points)."""
    lo, hi = SPEED_RANGE_MS if speed_range is None else speed_range
    strata = (np.arange(n_points)[None, :] + rng.random((n_sets, n_points))) / n_points
    return lo + (hi - lo) * rng.permuted(strata, axis=1)
