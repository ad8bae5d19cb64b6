"""Trace-integrated segments: the model's power regressor integrated along the driven speed trace.

The paper's update (Section IV) treats a segment as one steady-state point:
``E_seg = phi(v_mean, env)^T theta`` (eq 10, 12).  A real segment is driven
at changing speed: stops, accelerations, braking.  Its battery energy is the
integral of the battery power along the trace, and the grey-box gives that
power at every instant:

* the *power regressor* ``psi(v, env) = phi(v, env) v / d_u`` -- eq (10) in
  power form (energy per unit distance times distance per second); the
  device terms b_-1i give ``T^(i-1) / d_u`` (power drawn at standstill too);
* the kinetic power ``m_eff a v`` (rotating masses in ``m_eff``), known from the
  trace; the potential energy is already in ``psi`` (the m sin(th) term of b_0);
* the drivetrain: the model's road-load part is battery-side *in traction*
  (a traction-trained model absorbs 1/eta_t, :mod:`gbe_filters.regen`), so
  the road-load power at the battery is ``q = psi_road^T theta + m_eff a v / eta_t``
  in traction and passes the regeneration link (``eta_t eta_r``, power limit,
  cut-off) when ``q < 0``.

Per interval between two samples (trapezoid of psi, the exact kinetic-energy
change over the interval), classified traction/regeneration with the prior
``theta_0`` (so the sums can be accumulated as the trace streams by)::

    E_interval = [psi_dev, s psi_road]^T theta dt + c dt
    s, c : slope and offset of the link at q(theta_0)  (traction: s = 1, c = k;
           regeneration: s = eta_t eta_r, c = s k; at the power limit: s = 0,
           c = -P_max; below the cut-off: s = c = 0), k = m_eff a v / eta_t

The segment's regressor is the sum over its intervals -- still linear in the
learnt state, so every segment updates, steady or not.

*The split by traction and regeneration.*  The sums are also kept apart for
the intervals the prior classifies as regeneration (``q < 0``): their part of
the regressor and of the known energy, and the traction intervals' kinetic
energy ``k``.  An estimator with link terms (the ``imm`` kind's ``kinetic``,
``regen`` and ``base`` groups) learns a scale on the traction kinetic energy
(inertia and drivetrain losses in acceleration), a scale on the regenerated
energy (regeneration efficiency, friction braking) and a base power, with the
road-load groups acting on the traction intervals only; the others see the
sums as before.  The gross energy ``sum |E_interval| dt`` at the prior (energy
through the battery either way) scales the segment's measurement noise: the
scatter of a real segment grows with the energy that flows, not with its net.  When the telemetry
carries measured HVAC (and auxiliary) power, the device terms leave the
regressor for those intervals and the measured energy enters ``c`` instead
(its energy taken out of both the measurement and the model's HVAC terms).
For the paper's lossless car (eta 1, no limit) ``s`` is 1 everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .greybox import N_DEVICE, N_PARAMS, is_tail, regressor
from .regen import RegenLimits

KNOWN = N_PARAMS
DEVICE = N_PARAMS + 1
REGEN_REGRESSOR = slice(N_PARAMS + 2, 2 * N_PARAMS + 2)
KINETIC = 2 * N_PARAMS + 2
REGEN_KNOWN = 2 * N_PARAMS + 3
GROSS = 2 * N_PARAMS + 4
N_TRACE = 2 * N_PARAMS + 5
"""Integrated quantities per interval (columns of :meth:`TraceModel.interval_rates`): the 21 regressor
entries, the known energy (``KNOWN``), the measured device energy (``DEVICE``) and the split by
traction/regeneration that link-aware estimators use: the regressor part of the regeneration intervals
(``REGEN_REGRESSOR``, 21), the kinetic energy of the traction intervals (``KINETIC``), the known energy of
the regeneration intervals (``REGEN_KNOWN``) and the gross energy ``|E|`` at the prior (``GROSS``)."""


@dataclass(frozen=True)
class TraceModel:
    """What the segmenter needs of a model to integrate its regressor along a trace.

    Attributes
    ----------
    theta_main, theta_tail : prior sub-parameters (traction/regeneration classification only).
    unit_distance_m, wind_switch_ms, tail_basis : the model's structure.
    regen : the model's regeneration link.
    eta_traction : the vehicle's traction efficiency (kinetic power at the battery in traction).
    rotational_mass_factor : m_eff / m.
    aux_w : the vehicle's auxiliary base power (W), known when the HVAC power is measured and aux is not.
    kinetic_scale : the model's learnt scale of the kinetic energy in traction (``model.link``).
    base_w : the model's learnt base power (W) beside a measured HVAC/aux power (``model.link``).
    """

    theta_main: tuple[float, ...]
    theta_tail: tuple[float, ...]
    unit_distance_m: float = 500.0
    wind_switch_ms: float = -10.0
    tail_basis: str = "cubic"
    regen: RegenLimits = RegenLimits()
    eta_traction: float = 1.0
    rotational_mass_factor: float = 1.0
    aux_w: float = 0.0
    kinetic_scale: float = 1.0
    base_w: float = 0.0

    @classmethod
    def from_model(cls, model) -> TraceModel:
        """The trace model of a :class:`~gbe_filters.greybox.GreyBoxModel` (its prior, structure and vehicle)."""
        veh = model.vehicle
        return cls(tuple(float(x) for x in model.theta["main"]), tuple(float(x) for x in model.theta["tail"]),
                   float(model.unit_distance_m), float(model.wind_switch_ms), model.tail_basis, model.regen,
                   float(veh.eta_traction) if not model.regen.lossless else 1.0,
                   float(veh.rotational_mass_factor), float(veh.aux_w),
                   float(model.link["kinetic_scale"]), float(model.link["base_w"]))  # fmt: skip

    def power_basis(self, speed: np.ndarray, temperature: np.ndarray, mass: np.ndarray, grade_deg: np.ndarray,
                    wind: np.ndarray) -> np.ndarray:  # fmt: skip
        """psi (n, 21): steady-state battery power in traction = psi^T theta (eq 10 in power form)."""
        v = np.asarray(speed, dtype=float)
        phi = regressor(np.maximum(v, 1e-9), temperature, mass, grade_deg, wind, self.wind_switch_ms, self.tail_basis)
        psi = phi * (v / self.unit_distance_m)[:, None]
        t = np.asarray(temperature, dtype=float)
        psi[:, :N_DEVICE] = np.stack([t**i for i in range(N_DEVICE)], axis=1) / self.unit_distance_m  # P_d(T)
        return psi

    def interval_rates(
        self, t: np.ndarray, speed: np.ndarray, temperature: np.ndarray, mass: np.ndarray, grade_deg: np.ndarray,
        wind: np.ndarray, device_w: np.ndarray,
    ) -> np.ndarray:  # fmt: skip
        """Per interval between consecutive samples: the rates (K, N_TRACE) of the integrated quantities.

        ``device_w`` is the measured HVAC + auxiliary power per sample (NaN
        where not measured: the model's device terms apply there).  Rates
        times the interval's duration are its contributions; the columns are
        described at :data:`N_TRACE`.
        """
        v = np.asarray(speed, dtype=float)
        dt = np.diff(t)
        psi = self.power_basis(v, temperature, mass, grade_deg, wind)
        rate = 0.5 * (psi[1:] + psi[:-1])  # trapezoid of psi
        m = 0.5 * (mass[1:] + mass[:-1]) * self.rotational_mass_factor
        with np.errstate(divide="ignore", invalid="ignore"):
            p_kin = np.where(dt > 0, 0.5 * m * (v[1:] ** 2 - v[:-1] ** 2) / dt, 0.0)  # exact dKE over the interval
        k = p_kin / self.eta_traction
        tail = is_tail(0.5 * (wind[1:] + wind[:-1]), self.wind_switch_ms)
        th = np.where(tail[:, None], np.asarray(self.theta_tail), np.asarray(self.theta_main))
        q = np.einsum("kp,kp->k", rate[:, N_DEVICE:], th[:, N_DEVICE:]) + k  # road-load power at the battery (traction)
        vm = 0.5 * (v[1:] + v[:-1])
        if self.regen.lossless:
            s, c = np.ones_like(q), k
        else:
            s = self.regen.slope(q, np.ones_like(q), vm)  # a rate: the power limit over one second
            c = self.regen.bound(q, np.ones_like(q), vm) - s * (q - k)
        regen = q < 0.0  # the prior's classification (the link acts there)
        if self.kinetic_scale != 1.0:  # the learnt scale of the traction intervals' kinetic energy
            c = np.where(regen, c, c * self.kinetic_scale)
        out = np.zeros((len(dt), N_TRACE))
        out[:, :N_DEVICE] = rate[:, :N_DEVICE]
        out[:, N_DEVICE:N_PARAMS] = rate[:, N_DEVICE:] * s[:, None]
        out[:, KNOWN] = c
        out[regen, REGEN_REGRESSOR.start + N_DEVICE : REGEN_REGRESSOR.stop] = out[regen, N_DEVICE:N_PARAMS]
        out[:, KINETIC] = np.where(regen, 0.0, c)
        out[:, REGEN_KNOWN] = np.where(regen, c, 0.0)
        dev = np.asarray(device_w, dtype=float)
        measured = np.isfinite(dev[1:]) & np.isfinite(dev[:-1])
        dev_rate = np.where(measured, 0.5 * (dev[1:] + dev[:-1]), 0.0)
        if measured.any():  # measured devices: known energy in (and the learnt base power), the model's terms out
            out[measured, :N_DEVICE] = 0.0
            out[:, KNOWN] += dev_rate + np.where(measured, self.base_w, 0.0)
        out[:, DEVICE] = np.where(measured, dev_rate, np.nan)
        e0 = np.einsum("kp,kp->k", out[:, :N_PARAMS], th) + out[:, KNOWN]  # the interval's power at the prior
        out[:, GROSS] = np.abs(e0)
        return out
