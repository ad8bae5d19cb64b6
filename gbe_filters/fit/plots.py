"""Validation plots of the Fig. 4, 5 and 8 kind: matplotlib Figures (no pyplot, no backend switch), or PNGs."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gbe_filters.files.atomic import save_figure
from gbe_filters.fit.validation import ValidationReport
from gbe_filters.model.battery import battery_energy
from gbe_filters.model.greybox import GreyBoxModel

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

TABLE_V = {"a": (0.3, 1035.0, 0.57, -14.3), "b": (41.3, 1184.0, 2.69, 3.0)}


def validation_plots(
    model: GreyBoxModel, rep: ValidationReport, out_dir: str | Path, seed: int = 0
) -> list[Path]:
    """Write fig4_scenarios.png, fig5_accuracy.png, fig8_surface.png into ``out_dir``.

    The paper's scenario masses (Table V, Fig. 8: 1000-1200 kg) are shifted
    by the model's lightest mass minus 1000 kg, so another vehicle's plots
    stay inside its range; the observed points come from the model's own
    battery-side baseline (none for a FASTSim-trained model).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in validation_figures(model, rep, seed).items():
        paths.append(out / f"{name}.png")
        save_figure(fig, paths[-1])
    return paths


def validation_figures(model: GreyBoxModel, rep: ValidationReport, seed: int = 0) -> dict[str, Figure]:
    """The Fig. 4, 5 and 8 analogues as matplotlib Figures (no pyplot: the user's backend is untouched)."""
    from matplotlib.figure import Figure

    rng = np.random.default_rng(seed)
    figs: dict[str, Figure] = {}
    # Fig. 4: observed data vs trained model for the two Table V scenarios
    fig = Figure(figsize=(10, 4))
    axes = fig.subplots(1, 2)
    v_lo, v_hi = model.ranges["speed_ms"]
    dm = model.ranges["mass_kg"][0] - 1000.0
    v = np.linspace(v_lo, v_hi, 200)
    for ax, (name, (t, m0, g, w)) in zip(axes, TABLE_V.items()):
        m = m0 + dm
        if model.plant == "physics":
            obs_v = rng.uniform(v_lo, v_hi, 50)
            obs = battery_energy(obs_v, t, m, g, w, model.vehicle)
            obs = obs + 0.01 * np.abs(obs).max() * rng.standard_normal(obs.size)
            ax.plot(obs_v, obs / 1e3, "o", ms=3, label="observed (baseline + noise)")
        ax.plot(v, model.energy(v, t, m, g, w, allow_extrapolation=True) / 1e3, "-", label="grey-box")
        ax.set(
            title=f"scenario {name}: T={t} C, m={m:g} kg, grade={g} deg, w={w} m/s",
            xlabel="speed (m/s)",
            ylabel="energy per 500 m (kJ)",
        )
        ax.title.set_fontsize(8)
        ax.legend(fontsize=8)
    fig.tight_layout()
    figs["fig4_scenarios"] = fig
    # Fig. 5: accuracy (predicted vs baseline, error histogram)
    d = rep.test
    k = d["keep"]
    fig = Figure(figsize=(10, 4))
    axes = fig.subplots(1, 2)
    axes[0].plot(d["truth"][k] / 1e3, d["pred"][k] / 1e3, ".", ms=2)
    lim = [d["truth"][k].min() / 1e3, d["truth"][k].max() / 1e3]
    axes[0].plot(lim, lim, "k--", lw=1)
    axes[0].set(xlabel="baseline (kJ)", ylabel="grey-box (kJ)", title="grey-box vs baseline")
    err = 100 * (d["pred"][k] / d["truth"][k] - 1)
    axes[1].hist(err[d["exact"][k]], bins=60, alpha=0.7, label="exact region")
    axes[1].hist(err[~d["exact"][k]], bins=60, alpha=0.7, label="tail / v+w<0")
    axes[1].set(xlabel="relative error (%)", ylabel="count", title="error distribution")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    figs["fig5_accuracy"] = fig
    # Fig. 8: surface over speed and temperature (m=1200, grade 0, w=5, 100 m)
    vv, tt = np.meshgrid(np.linspace(v_lo, v_hi, 60), np.linspace(5, 35, 40))
    e = model.energy(vv, tt, 1200.0 + dm, 0.0, 5.0, distance=100.0, allow_extrapolation=True) / 1e3
    fig = Figure(figsize=(7, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(vv, tt, e, cmap="viridis")
    vopt = vv[0, np.argmin(e, axis=1)]
    ax.plot(vopt, tt[:, 0], e.min(axis=1), "r-", lw=2, label="optimal speed")
    ax.set(xlabel="speed (m/s)", ylabel="temperature (C)", zlabel="energy per 100 m (kJ)")
    ax.legend()
    figs["fig8_surface"] = fig
    return figs
