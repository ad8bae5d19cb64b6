"""Edge weights from the current grey-box coefficients, all edges in one vectorised call.

For edge e with length L, per-edge temperature T_e and headwind w_e (see
:mod:`.environment`), grade sine s_e = dz_e / L (see :mod:`.elevation`) and the
vehicle mass m, the coefficients
``beta_e = [b_-1, b_0, b_1, b_2, b_3]`` come from eq (12) through
:meth:`GreyBoxModel.coefficients`, the speed v*_e from :mod:`.speed` over
``[lo_frac * limit, hi_frac * limit]`` and

    energy_e = E(v*_e) * L / d_u   (eq 10 scaled from the unit distance),
    time_e   = L / v*_e.

The gravity part of energy_e is ``m b_03 s_e L / d_u = kappa_e dz_e``
with ``kappa_e = m b_03 / d_u`` (J per metre of rise) -- the handle for the
exact potentials of :mod:`.search`.

The "simple model" of eq (21) (fixed rolling coefficient, no HVAC, no wind)
gives the comparison weights of :func:`simple_costs`, at the speed limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..greybox import GreyBoxModel, is_tail
from ..physics import PAPER_VEHICLE, SIMPLE_ROLLING_COEFF, G, VehicleParams, simple_energy
from .environment import Environment, LocalField, edge_conditions
from .network import Network
from .speed import optimal_speed, unit_energy

B03 = 8
"""Index of b_03 (the grade coefficient) in the 21-vector theta."""


@dataclass
class EdgeCosts:
    """Per-edge model inputs and weights (arrays of shape (n_edges,) unless noted)."""

    temperature_c: np.ndarray
    wind_ms: np.ndarray
    mass_kg: float
    beta: np.ndarray  # (n, 5)
    lo_ms: np.ndarray
    hi_ms: np.ndarray
    scale: np.ndarray  # L / d_u
    length_m: np.ndarray
    unit_distance_m: float
    kappa: np.ndarray  # J per m of rise
    speed_ms: np.ndarray
    energy_j: np.ndarray
    time_s: np.ndarray
    tail_basis: str = "cubic"

    def priced(
        self, mu: float, idx: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Speeds, energies and times minimising energy + mu * time per edge (all or ``idx``)."""
        sl = slice(None) if idx is None else idx
        if mu == 0.0 and idx is None:
            return self.speed_ms, self.energy_j, self.time_s
        beta, w = self.beta[sl], self.wind_ms[sl]
        v = optimal_speed(beta, w, self.lo_ms[sl], self.hi_ms[sl], mu * self.unit_distance_m, self.tail_basis)
        return v, unit_energy(beta, v, w, self.tail_basis) * self.scale[sl], self.length_m[sl] / v

    def energy_at(self, v: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Grey-box energy (J) of edges ``idx`` driven at speeds ``v``."""
        return unit_energy(self.beta[idx], v, self.wind_ms[idx], self.tail_basis) * self.scale[idx]


def edge_costs(
    network: Network,
    model: GreyBoxModel,
    env: Environment,
    local: LocalField | None = None,
    speed_fraction: tuple[float, float] = (0.6, 1.0),
) -> EdgeCosts:
    """Re-weight every edge for ``model`` and the environment (one vectorised pass)."""
    temp, wind = edge_conditions(network.direction, network.midpoint_xy, env, local)
    beta = model.coefficients(temp, env.mass_kg, 0.0, wind)
    lo = speed_fraction[0] * network.speed_limit_ms
    hi = speed_fraction[1] * network.speed_limit_ms
    tb = getattr(model, "tail_basis", "cubic")
    v = optimal_speed(beta, wind, lo, hi, 0.0, tb)
    scale = network.length_m / model.unit_distance_m
    b03 = np.where(is_tail(wind, model.wind_switch_ms), model.theta["tail"][B03], model.theta["main"][B03])
    beta[:, 1] += env.mass_kg * b03 * network.grade_sine  # b_0's m b_03 sin(theta), eq (12)
    return EdgeCosts(
        temperature_c=temp,
        wind_ms=wind,
        mass_kg=env.mass_kg,
        beta=beta,
        lo_ms=lo,
        hi_ms=hi,
        scale=scale,
        length_m=network.length_m,
        unit_distance_m=model.unit_distance_m,
        kappa=env.mass_kg * b03 / model.unit_distance_m,
        speed_ms=v,
        energy_j=unit_energy(beta, v, wind, tb) * scale,
        time_s=network.length_m / v,
        tail_basis=tb,
    )


def simple_costs(
    network: Network,
    mass_kg: float,
    params: VehicleParams = PAPER_VEHICLE,
    rolling_coeff: float = SIMPLE_ROLLING_COEFF,
) -> np.ndarray:
    """Eq (21) energy (J) of every edge at its speed limit: no wind, no HVAC, fixed f_r.

    Its gravity part is ``m g dz`` (potential coefficient ``m g``).
    """
    flat = simple_energy(network.speed_limit_ms, mass_kg, 0.0, params, rolling_coeff, distance=network.length_m)
    return flat + mass_kg * G * network.dz  # cos(theta) ~ 1 as in the grey-box
