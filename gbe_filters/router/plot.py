"""Routes over the network (the paper's Fig. 9 analogue): a matplotlib Figure or a PNG (no pyplot)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import TYPE_CHECKING, cast

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from gbe_filters.router.network import Network
    from gbe_filters.router.router import Route

COLOURS = ("tab:green", "tab:red", "tab:blue", "tab:orange", "tab:purple")


def plot_routes(
    network: Network,
    routes: Mapping[str, Route],
    path: str | os.PathLike,
    title: str | None = None,
    wind: tuple[float, float] | None = None,
    ends: Mapping[str, tuple[float, float]] | None = None,
) -> None:
    """Write :func:`route_figure` as a PNG to ``path``."""
    from gbe_filters.files.atomic import save_figure

    save_figure(route_figure(network, routes, title, wind, ends=ends), path)


def route_figure(
    network: Network,
    routes: Mapping[str, Route],
    title: str | None = None,
    wind: tuple[float, float] | None = None,
    ax: Axes | None = None,
    ends: Mapping[str, tuple[float, float]] | None = None,
    zoom: bool = True,
) -> Figure:
    """Draw the network in grey and each route in colour, on ``ax`` or a new Figure (no pyplot).

    The view is zoomed to the routes (and ``ends``) with a margin of a fifth of their extent, at
    least 150 m (``zoom=False``: the whole network).  The origin is marked with a black circle
    (A), the destination with a black star (B): ``ends`` = ``{"origin": (x, y), "destination":
    (x, y)}`` (default the first route's first and last edge).  The legend sits below the map,
    where it cannot hide a route.  ``wind`` = (speed m/s, bearing it blows from) adds an arrow
    showing where it blows to.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    if ax is None:
        fig = Figure(figsize=(7, 7), dpi=110)
        ax = fig.subplots()
    else:
        fig = cast(Figure, ax.figure)  # an Axes of a top-level Figure (a SubFigure has no tight_layout)
    ax.add_collection(LineCollection(list(network.shapes), colors="0.8", linewidths=0.6, zorder=1))
    for k, (name, r) in enumerate(routes.items()):
        segs = [network.shapes[i] for i in r.index]
        col = COLOURS[k % len(COLOURS)]
        label = f"{name}: {r.energy_j / 1e3:.1f} kJ, {r.time_s:.0f} s, {r.distance_m / 1e3:.2f} km"
        ax.add_collection(
            LineCollection(segs, colors=col, linewidths=3.0 - 1.0 * k, label=label, zorder=2 + k)
        )
    first = next(iter(routes.values()), None)
    if ends is None and first is not None:
        ends = {
            "origin": tuple(network.shapes[first.index[0]][0]),
            "destination": tuple(network.shapes[first.index[-1]][-1]),
        }
    for end, (marker, size, letter) in {"origin": ("o", 9, "A"), "destination": ("*", 15, "B")}.items():
        if ends and end in ends:
            x, y = ends[end]
            ax.plot(x, y, marker, color="black", markersize=size, zorder=6, label=f"{letter}: {end}")
            ax.annotate(letter, (x, y), xytext=(6, 6), textcoords="offset points", fontsize=11, weight="bold")
    xy = np.concatenate(network.shapes)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    if zoom and routes:
        pts = [network.shapes[i] for r in routes.values() for i in r.index]
        if ends:
            pts.append(np.asarray(list(ends.values()), dtype=float).reshape(-1, 2))
        rxy = np.concatenate(pts)
        rlo, rhi = rxy.min(axis=0), rxy.max(axis=0)
        centre, half = (rlo + rhi) / 2, max(float(max(rhi - rlo)) / 2 * 1.2, 150.0)
        lo, hi = np.maximum(centre - half, lo - half), np.minimum(centre + half, hi + half)
    pad = 0.03 * float(max(hi - lo)) + 1.0
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    if wind is not None and wind[0] > 0:
        phi = np.deg2rad(wind[1])
        span = float(max(hi - lo))
        dx, dy = -np.sin(phi) * 0.08 * span, -np.cos(phi) * 0.08 * span
        x0, y0 = hi[0] - 0.1 * span, hi[1] - 0.1 * span
        ax.annotate(
            "",
            xy=(x0 + dx / 2, y0 + dy / 2),
            xytext=(x0 - dx / 2, y0 - dy / 2),
            arrowprops={"arrowstyle": "->", "lw": 2},
        )
        ax.text(x0, y0 + 0.06 * span, f"wind {wind[0]:g} m/s", ha="center")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or network.name)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=8, ncol=1, frameon=False)
    fig.tight_layout()
    return fig
