"""``gbe replay --plot``: measured against predicted energy, per segment and cumulative, beside the baselines.

The predictions are each made before the segment's update (what a driver
would have been told); the frozen prior, the running mean and one scale
factor (:mod:`gbe_filters.filters.baselines`) are drawn beside the estimator's.
Built as a :class:`matplotlib.figure.Figure` without pyplot.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gbe_filters.filters.baselines import running_mean, scale_factor, trip_errors


def replay_figure(rec: dict[str, Any], summary: dict[str, Any] | None = None):
    """Energy per segment (Wh), cumulative energy (kWh) with trip boundaries, and -- over several trips -- the
    learnt consumption change at 50 and 90 km/h against the prior, trip by trip (%)."""
    from matplotlib.figure import Figure

    m, p, prior, d = rec["measured_j"], rec["predicted_j"], rec["prior_j"], rec["distance_m"]
    lines = {
        f"estimator ({(summary or {}).get('estimator', 'online')})": p,
        "frozen prior": prior,
        "running mean": running_mean(m, d, prior),
        "one scale factor x prior": scale_factor(m, prior),
    }
    corr = rec.get("corrections") or []
    corr = corr if len(corr) > 1 else []  # one trip: nothing learnt before it
    fig = Figure(figsize=(11, 10 if corr else 7))
    axes = fig.subplots(3 if corr else 2, 1)
    ax1, ax2 = axes[0], axes[1]
    x = np.arange(1, len(m) + 1)
    ax1.plot(x, m / 3600.0, "k.", ms=3, label="measured")
    trip = list(rec["trip"])
    later = np.array([t != trip[0] for t in trip], dtype=bool) if trip else np.zeros(0, dtype=bool)
    after = " after the first" if later.any() else ""  # as the summary: the first trip is the model's warm-up
    for (name, pred), style in zip(lines.items(), ("-", ":", "--", "-.")):
        err = trip_errors(trip, m, pred)
        if later.any():
            err["mean_abs_trip_error"] = trip_errors(
                [t for t, k in zip(trip, later) if k], m[later], pred[later]
            )["mean_abs_trip_error"]
        ax1.plot(x, pred / 3600.0, style, lw=0.8, label=f"{name}: WAPE {100 * err['wape']:.1f}%")
        ax2.plot(
            x,
            np.nancumsum(pred) / 3.6e6,
            style,
            lw=1.2,
            label=f"{name}: mean |trip error|{after} {100 * err['mean_abs_trip_error']:.1f}%",
        )
    ax2.plot(x, np.nancumsum(m) / 3.6e6, "k-", lw=2, label="measured")
    starts = [i for i in range(1, len(x)) if rec["trip"][i] != rec["trip"][i - 1]]
    for s in starts:
        ax2.axvline(s + 0.5, color="0.85", lw=0.6)
    ax1.set(
        ylabel="energy per segment (Wh)", title="measured vs predicted (each prediction before its update)"
    )
    ax2.set(
        xlabel="segment",
        ylabel="cumulative energy (kWh)",
        title=f"{len(starts) + 1 if len(x) else 0} trip(s)",
    )
    ax1.legend(fontsize=7, ncol=2)
    ax2.legend(fontsize=7)
    if corr:  # how the learnt consumption moved, trip by trip (the model as it stood before each)
        ax3 = axes[2]
        k = np.arange(1, len(corr) + 1)
        for key, style in (("50_kmh", "o-"), ("90_kmh", "s--")):
            ax3.plot(k, [100 * c[key] for c in corr], style, ms=3, lw=1.0, label=key.replace("_kmh", " km/h"))
        ax3.axhline(0.0, color="0.6", lw=0.6)
        ax3.set(
            xlabel="trip (the model as it stood before it)",
            ylabel="learnt consumption change vs prior (%)",
            title="flat road, no wind, 15 C, the vehicle's driving mass",
        )
        ax3.legend(fontsize=7)
    fig.tight_layout()
    return fig
