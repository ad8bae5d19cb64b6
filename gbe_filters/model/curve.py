"""A model's consumption against speed: what an owner reads off a learnt model (``gbe model curve``).

:func:`consumption_curve` evaluates :meth:`~gbe_filters.model.greybox.GreyBoxModel.energy` at steady
speeds on a flat road without wind, per ambient temperature, in Wh/km, with its standard deviation
from the sub-parameters' covariance (:meth:`~gbe_filters.model.greybox.GreyBoxModel.energy_std`: how
well the model knows that number, not the spread of real drives, which traffic, wind and the driver
add).  HVAC is the model's: its device law where the vehicle has one, else the sub-parameters' HVAC
terms, at the ambient temperature; a learnt base power is in.  Speeds or temperatures outside the
model's ranges are evaluated anyway and marked ``extrapolated``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from gbe_filters.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from gbe_filters.model.greybox import GreyBoxModel

DEFAULT_SPEEDS_KMH = tuple(float(v) for v in range(20, 140, 10))
"""Speeds of the curve (km/h)."""
DEFAULT_TEMPERATURES_C = (-10.0, 0.0, 10.0, 20.0, 30.0)
"""Ambient temperatures of the curve (C)."""


@dataclass
class ConsumptionCurve:
    """Wh/km per (temperature, speed), its std, and where it extrapolates."""

    vehicle: str
    mass_kg: float
    speeds_kmh: np.ndarray
    temperatures_c: np.ndarray
    wh_per_km: np.ndarray  # (temperatures, speeds)
    std_wh_per_km: np.ndarray
    extrapolated: np.ndarray  # bool, same shape
    learnt: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "vehicle": self.vehicle,
            "mass_kg": self.mass_kg,
            "speeds_kmh": self.speeds_kmh.tolist(),
            "temperatures_c": self.temperatures_c.tolist(),
            "wh_per_km": self.wh_per_km.tolist(),
            "std_wh_per_km": self.std_wh_per_km.tolist(),
            "extrapolated": self.extrapolated.tolist(),
            "learnt": self.learnt,
        }

    def table(self) -> str:
        """One row per speed, one column per temperature: ``Wh/km +- std`` (``*``: outside the model's ranges)."""
        head = f"{'km/h':>6}" + "".join(f"{f'{t:g} C':>16}" for t in self.temperatures_c)
        lines = [
            f"{self.vehicle}, {self.mass_kg:.0f} kg, flat road, no wind: Wh/km +- 1 std of the model "
            "(* outside its ranges)",
            head,
        ]
        for j, v in enumerate(self.speeds_kmh):
            cells = []
            for i in range(len(self.temperatures_c)):
                mark = "*" if self.extrapolated[i, j] else " "
                cells.append(f"{self.wh_per_km[i, j]:8.1f} +-{self.std_wh_per_km[i, j]:5.1f}{mark}")
            lines.append(f"{v:6.0f}" + "".join(f"{c:>16}" for c in cells))
        return "\n".join(lines)

    def figure(self) -> Figure:
        """Wh/km against speed, a line per temperature with its +-1 std band (dashed where extrapolated)."""
        from matplotlib.figure import Figure

        fig = Figure(figsize=(7.5, 5.0), layout="constrained")
        ax = fig.subplots()
        for i, t in enumerate(self.temperatures_c):
            y, s, ex = self.wh_per_km[i], self.std_wh_per_km[i], self.extrapolated[i]
            (line,) = ax.plot(
                self.speeds_kmh, np.where(ex, np.nan, y), marker="o", markersize=3, label=f"{t:g} C"
            )
            ax.plot(self.speeds_kmh, y, linestyle="--", color=line.get_color(), linewidth=0.8)
            ax.fill_between(self.speeds_kmh, y - s, y + s, color=line.get_color(), alpha=0.2)
        ax.set_xlabel("steady speed (km/h)")
        ax.set_ylabel("consumption at the battery (Wh/km)")
        ax.set_title(
            f"{self.vehicle}, {self.mass_kg:.0f} kg, flat, no wind (dashed: outside the model's ranges)"
        )
        ax.grid(True, alpha=0.3)
        ax.legend(title="ambient")
        return fig


def consumption_curve(
    model: GreyBoxModel,
    *,
    speeds_kmh: Sequence[float] = DEFAULT_SPEEDS_KMH,
    temperatures_c: Sequence[float] = DEFAULT_TEMPERATURES_C,
    mass_kg: float | None = None,
) -> ConsumptionCurve:
    """The model's steady-state consumption (module docstring).

    ``mass_kg`` defaults to the model's vehicle's driving mass (kerb + a 75 kg driver).
    Raises :class:`~gbe_filters.errors.InputError` for an empty, non-finite or non-positive speed list,
    non-finite temperatures or a mass outside 50..100000 kg.
    """
    v = np.asarray(speeds_kmh, dtype=float)
    t = np.asarray(temperatures_c, dtype=float)
    if v.ndim != 1 or not v.size or not np.all(np.isfinite(v) & (v > 0)):
        raise InputError(f"speeds must be a list of numbers > 0 km/h, got {list(speeds_kmh)!r}")
    if t.ndim != 1 or not t.size or not np.all(np.isfinite(t)):
        raise InputError(f"temperatures must be a list of numbers (C), got {list(temperatures_c)!r}")
    m = float(model.vehicle.driving_mass_kg if mass_kg is None else mass_kg)
    if not (math.isfinite(m) and 50.0 <= m <= 100_000.0):
        raise InputError(f"mass must be 50..100000 kg, got {mass_kg!r}")
    T, V = np.meshgrid(t, v / 3.6, indexing="ij")
    env = (V, T, np.full_like(V, m), np.zeros_like(V), np.zeros_like(V))
    e = model.energy(*env, allow_extrapolation=True)  # J per unit distance
    sd = model.energy_std(*env, allow_extrapolation=True)
    per_km = 1000.0 / model.unit_distance_m / 3600.0  # J per d_u -> Wh per km
    ex = ~model.in_range(*env)
    online = model.metadata.get("online") if isinstance(model.metadata, dict) else None
    learnt = (
        {k: online.get(k) for k in ("estimator", "n_updated", "distance_km") if k in online}
        if isinstance(online, dict)
        else {}
    )
    return ConsumptionCurve(
        model.vehicle.name, m, v, t, e * per_km, sd * per_km, np.asarray(ex, bool), learnt
    )


REFERENCE_SPEEDS_KMH = (50.0, 90.0)
"""Speeds of :func:`consumption_change` (town and country road)."""


def consumption_change(model: GreyBoxModel, prior: GreyBoxModel) -> dict[str, float]:
    """How much the learnt ``model`` changed the consumption against ``prior``: ``{"50_kmh": rel, "90_kmh": rel}``.

    At :data:`REFERENCE_SPEEDS_KMH` on a flat road without wind, at 15 C (clipped to the prior's
    temperature range) and the vehicle's driving mass (clipped to its mass range): what a replay's and
    a comparison's plot of the learnt corrections over time draws.
    """
    t = float(np.clip(15.0, *prior.ranges["temperature_c"]))
    m = float(np.clip(prior.vehicle.driving_mass_kg, *prior.ranges["mass_kg"]))
    a = consumption_curve(model, speeds_kmh=REFERENCE_SPEEDS_KMH, temperatures_c=(t,), mass_kg=m)
    b = consumption_curve(prior, speeds_kmh=REFERENCE_SPEEDS_KMH, temperatures_c=(t,), mass_kg=m)
    return {
        f"{v:g}_kmh": float(x / y - 1.0)
        for v, x, y in zip(REFERENCE_SPEEDS_KMH, a.wh_per_km[0], b.wh_per_km[0])
    }
