"""Baselines a learning estimator must beat on real drives: the frozen prior, a running mean, one scale factor.

Each takes the per-segment series in driving order and returns the
prediction of every segment made *before* that segment is seen, like the
online estimators' (``predicted_j`` of a replay):

* :func:`frozen_prior` -- the offline model, never updated (its predictions as given);
* :func:`running_mean` -- energy per metre of everything driven so far, times the segment's length
  (the prior for the first segment);
* :func:`scale_factor` -- one factor k on the prior, learnt by scalar RLS with forgetting
  (``y = k x``, eq 14-16 with n = 1; lambda 0.999 by default).

:func:`trip_errors` turns predictions into the figures the real-drive check reports.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike


def frozen_prior(prior_j: ArrayLike) -> np.ndarray:
    """The prior's own predictions (a copy)."""
    return np.array(prior_j, dtype=float)


def running_mean(measured_j: ArrayLike, distance_m: ArrayLike, prior_j: ArrayLike) -> np.ndarray:
    """Energy per metre of the segments before, times this segment's distance (the prior for the first)."""
    e = np.asarray(measured_j, dtype=float)
    d = np.asarray(distance_m, dtype=float)
    prior = np.array(prior_j, dtype=float)
    ok = np.isfinite(e) & np.isfinite(d)
    ce = np.cumsum(np.where(ok, e, 0.0)) - np.where(ok, e, 0.0)  # sums over the segments before
    cd = np.cumsum(np.where(ok, d, 0.0)) - np.where(ok, d, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        pred = ce / cd * d
    return np.where(np.isfinite(pred) & (cd > 0), pred, prior)


def scale_factor(
    measured_j: ArrayLike, prior_j: ArrayLike, forgetting: float = 0.999, p0: float = 1.0, unit_j: float = 1e5
) -> np.ndarray:
    """k * prior with k by scalar RLS with forgetting (k_0 = 1, variance ``p0``), predicted before each update."""
    y = np.asarray(measured_j, dtype=float) / unit_j
    x = np.asarray(prior_j, dtype=float) / unit_j
    k, p = 1.0, float(p0)
    out = np.empty_like(y)
    for i in range(len(y)):
        out[i] = k * x[i] * unit_j
        if not (math.isfinite(x[i]) and math.isfinite(y[i])):
            continue
        g = p * x[i] / (forgetting + x[i] * p * x[i])  # eq (15)
        k += g * (y[i] - x[i] * k)  # eq (14)
        p = (1.0 - g * x[i]) * p / forgetting  # eq (16)
    return out


def trip_errors(trip: ArrayLike, measured_j: ArrayLike, predicted_j: ArrayLike) -> dict[str, float | list]:
    """Per-trip relative energy errors, their mean absolute value, the total bias and the segment WAPE.

    Trips are the distinct labels of ``trip`` in order of appearance; a trip's
    error is ``sum(predicted) / sum(measured) - 1`` over its segments.
    """
    labels = list(dict.fromkeys(cast("Iterable[Any]", trip)))  # trip labels: a sequence, not a scalar
    tr = np.asarray(trip, dtype=object)
    m, p = np.asarray(measured_j, dtype=float), np.asarray(predicted_j, dtype=float)
    ok = np.isfinite(m) & np.isfinite(p)
    per = []
    for lab in labels:
        sel = ok & (tr == lab)
        per.append(float(p[sel].sum() / m[sel].sum() - 1.0) if sel.any() and m[sel].sum() != 0 else math.nan)
    per_a = np.array(per)
    return {
        "trips": labels,
        "trip_errors": per,
        "mean_abs_trip_error": float(np.nanmean(np.abs(per_a))) if np.isfinite(per_a).any() else math.nan,
        "total_bias": float(p[ok].sum() / m[ok].sum() - 1.0) if ok.any() else math.nan,
        "wape": float(np.abs(p[ok] - m[ok]).sum() / np.abs(m[ok]).sum()) if ok.any() else math.nan,
    }
