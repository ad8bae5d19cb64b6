"""Trace-integrated segments: the model's power regressor integrated along the driven speed trace.

The paper's update (Section IV) treats a segment as one steady-state point:
``E_seg = phi(v_mean, env)^T theta`` (eq 10, 12).  A real segment is driven
at changing speed: stops, accelerations, braking.  Its battery energy is the
integral of the battery power along the trace, and the grey-box gives that
power at every instant:

* the *power regressor* ``psi(v, env) = phi(v, env) v / d_u`` -- eq (10) in
  power form (energy per unit distance times distance per second); the
  device terms ``b_-1i`` give ``T^(i-1) / d_u`` (power drawn at standstill too);
* the kinetic power ``m_eff a v`` (rotating masses in ``m_eff``), known from the
  trace; the potential energy is already in ``psi`` (the m sin(th) term of ``b_0``);
* the drivetrain: the model's road-load part is battery-side *in traction*
  (a traction-trained model absorbs 1/eta_t, :mod:`gbe_filters.model.regen`), so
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
``regen`` and ``base`` groups, and ``warmup`` and ``taper`` below) learns a scale on the traction kinetic
energy (inertia and drivetrain losses in acceleration), a scale on the regenerated
energy (regeneration efficiency, friction braking) and a base power, with the
road-load groups acting on the traction intervals only; the others see the
sums as before.  The gross energy ``sum |E_interval| dt`` at the prior (energy
through the battery either way) scales the segment's measurement noise: the
scatter of a real segment grows with the energy that flows, not with its net.  When the telemetry
carries measured HVAC (and auxiliary) power, the device terms leave the
regressor for those intervals and the measured energy enters ``c`` instead
(its energy taken out of both the measurement and the model's HVAC terms).
For the paper's lossless car (eta 1, no limit) ``s`` is 1 everywhere.

*A vehicle with a device law* (:mod:`gbe_filters.model.device`, our
extension): its road-load sub-parameters were trained on propulsion alone,
so ``b_-1i`` are a propulsion term and draw nothing while the car stands
(``v`` below the law's stop speed).  The HVAC power is the law's,
``P_hvac(T, v)`` per sample, plus the vehicle's auxiliary base power, in the
known energy ``c`` -- at standstill too; where the HVAC power is measured the
measurement replaces the law (and ``b_-1i`` stay: they are not HVAC).  A
cabin warm-up (``warmup_w``, the segmenter's) is added where the law applies; its energy is also kept apart
(``WARMUP_J``), so that an estimator with the ``warmup`` link group learns a scale on the cabin's capacity.

*State of charge.*  Where the telemetry carries the battery's state of charge,
the interval's mean SOC tapers the link's power limit (``P_max`` above) for a
vehicle with a taper (:mod:`gbe_filters.model.regen`): near full charge the
prior classifies more regeneration intervals as held at the limit, whose
energy then enters ``c`` and leaves the regressor.  Unknown SOC (no column,
NaN at either end of the interval) is no taper.  The energy's slope in the
taper's end fraction (where the tapered limit holds) is also kept, so that an
estimator with the ``taper`` link group learns the fraction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gbe_filters.model.device import DeviceLaw, WarmUp
from gbe_filters.model.greybox import N_DEVICE, N_PARAMS, is_tail, tail_term
from gbe_filters.model.parameters import AIR_COLUMNS
from gbe_filters.model.physics import UNIT_DISTANCE_M, air_density_ratio
from gbe_filters.model.regen import RegenLimits

KNOWN = N_PARAMS
DEVICE = N_PARAMS + 1
REGEN_REGRESSOR = slice(N_PARAMS + 2, 2 * N_PARAMS + 2)
KINETIC = 2 * N_PARAMS + 2
REGEN_KNOWN = 2 * N_PARAMS + 3
GROSS = 2 * N_PARAMS + 4
LAW = slice(2 * N_PARAMS + 5, 2 * N_PARAMS + 9)
LAW_MEASURED = slice(2 * N_PARAMS + 9, 2 * N_PARAMS + 13)
LAW_MEASURED_J = 2 * N_PARAMS + 13
WARMUP_J = 2 * N_PARAMS + 14
TAPER_J = 2 * N_PARAMS + 15
N_TRACE = 2 * N_PARAMS + 16
"""Integrated quantities per interval (columns of :meth:`TraceModel.interval_rates`): the 21 regressor
entries, the known energy (``KNOWN``), the measured device energy (``DEVICE``) and the split by
traction/regeneration that link-aware estimators use: the regressor part of the regeneration intervals
(``REGEN_REGRESSOR``, 21), the kinetic energy of the traction intervals (``KINETIC``), the known energy of
the regeneration intervals (``REGEN_KNOWN``) and the gross energy ``|E|`` at the prior (``GROSS``).  A
device-law vehicle's law, linear in its temperature coefficients ``g``
(:meth:`~gbe_filters.model.device.DeviceLaw.basis`): ``U(v) [H, H^2, C, C^2]`` where the law applies
(``LAW``, 4; its energy at the vehicle's ``g`` is in ``KNOWN``) and where the HVAC power is measured
(``LAW_MEASURED``, 4), with the measured HVAC energy there (``LAW_MEASURED_J``: measured device power less
the vehicle's auxiliary power): what the online model learns the law from.  0 without a law.  The cabin
warm-up energy the model draws (``WARMUP_J``: the segmenter's warm-up where the law applies, at the vehicle's
capacity; in ``KNOWN`` too): what the ``warmup`` link group scales.  The energy's slope in the state-of-charge
taper's end fraction (``TAPER_J``, <= 0 per unit fraction: where the tapered limit holds at the prior,
:meth:`~gbe_filters.model.regen.RegenLimits.taper_fraction_slope`): what the ``taper`` link group learns the
fraction from."""


def _rows_dot(theta: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``theta @ rows`` summed row by row in a fixed order: each column's value does not depend on how many
    columns there are (a BLAS product's does, with its blocking), so the segmenter stays chunk-invariant."""
    acc = rows[0] * theta[0]
    tmp = np.empty_like(acc)
    for i in range(1, len(theta)):
        np.multiply(rows[i], theta[i], out=tmp)
        acc += tmp
    return acc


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
    device : the vehicle's device law, or None (the HVAC power is in ``b_-1i``).
    warmup : the vehicle's cabin warm-up (device-law vehicles; drawn by the segmenter's trips).
    air_density_law : the vehicle's (:func:`~gbe_filters.model.greybox.beta_design`).
    """

    theta_main: tuple[float, ...]
    theta_tail: tuple[float, ...]
    unit_distance_m: float = UNIT_DISTANCE_M
    wind_switch_ms: float = -10.0
    tail_basis: str = "cubic"
    regen: RegenLimits = RegenLimits()
    eta_traction: float = 1.0
    rotational_mass_factor: float = 1.0
    aux_w: float = 0.0
    kinetic_scale: float = 1.0
    base_w: float = 0.0
    device: DeviceLaw | None = None
    warmup: WarmUp = WarmUp()
    air_density_law: str = "constant"

    @classmethod
    def from_model(cls, model) -> TraceModel:
        """The trace model of a :class:`~gbe_filters.model.greybox.GreyBoxModel` (its prior, structure and vehicle)."""
        veh = model.vehicle
        return cls(
            tuple(float(x) for x in model.theta["main"]),
            tuple(float(x) for x in model.theta["tail"]),
            float(model.unit_distance_m),
            float(model.wind_switch_ms),
            model.tail_basis,
            model.regen,
            float(veh.eta_traction) if not model.regen.lossless else 1.0,
            float(veh.rotational_mass_factor),
            float(veh.aux_w),
            float(model.link["kinetic_scale"]),
            float(model.link["base_w"]),
            veh.device,
            veh.warmup,
            veh.air_density_law,
        )

    def power_basis(
        self,
        speed: np.ndarray,
        temperature: np.ndarray,
        mass: np.ndarray,
        grade_deg: np.ndarray,
        wind: np.ndarray,
    ) -> np.ndarray:
        """psi (n, 21): steady-state battery power in traction = psi^T theta (eq 10 in power form)."""
        return self._power_basis_t(
            *(np.asarray(a, dtype=float) for a in (speed, temperature, mass, grade_deg, wind))
        ).T

    def _power_basis_t(
        self, v: np.ndarray, t: np.ndarray, m: np.ndarray, grade_deg: np.ndarray, w: np.ndarray
    ) -> np.ndarray:
        """psi transposed, (21, n), row by row (eq 10 times v / d_u with eq 12's columns; C-contiguous rows).

        Each column of eq (12) belongs to one power of the speed basis, so the
        row is that column's environment term times ``v^k v / d_u`` (``v^k`` at
        ``max(v, 1e-9)``, as :func:`~gbe_filters.model.greybox.regressor` is evaluated): ``b_-1i`` give
        ``T^(i-1) / d_u`` (power at standstill too), ``b_0 * v``, ``b_1 * v^2``,
        ``b_2 * v^3``, ``b_3 g(v + w) v`` in the tail regime, 0 in the main one.
        """
        d_u = self.unit_distance_m
        n = v.shape[0]
        out = np.empty((N_PARAMS, n))
        out[0] = 1.0 / d_u  # b_-1i: T^(i-1) / d_u
        if self.device is not None:  # a propulsion term: nothing while standing (the law has its own value)
            out[0] = np.where(v < self.device.stop_speed_ms, 0.0, 1.0 / d_u)
        for i in range(1, N_DEVICE):
            np.multiply(out[i - 1], t, out=out[i])
        vf = np.maximum(v, 1e-9)  # the speed basis at v > 0 (a reversing sample: ~0 for the v^k, k >= 1)
        u0 = v / d_u  # b_0 row factor
        u1 = u0 * vf  # b_1
        u2 = u1 * vf  # b_2
        s = np.sin(np.deg2rad(grade_deg))
        mt = m * t
        ww = w * w
        np.multiply(m, u0, out=out[6])  # b0_1 m
        np.multiply(mt, u0, out=out[7])  # b0_2 m T
        np.multiply(m * s, u0, out=out[8])  # b0_3 m sin(th)
        out[9] = u0  # b0_4
        np.multiply(w, u0, out=out[10])  # b0_5 w
        np.multiply(ww, u0, out=out[11])  # b0_6 w^2
        out[12] = u1  # b1_1
        np.multiply(w, u1, out=out[13])  # b1_2 w
        np.multiply(ww, u1, out=out[14])  # b1_3 w^2
        np.multiply(m, u2, out=out[15])  # b2_1 m
        np.multiply(mt, u2, out=out[16])  # b2_2 m T
        out[17] = u2  # b2_3
        np.multiply(w, u2, out=out[18])  # b2_4 w
        np.multiply(ww, u2, out=out[19])  # b2_5 w^2
        tail = is_tail(w, self.wind_switch_ms)  # b3: (v+w)^3 (or v_r|v_r|) in the tail regime only
        if tail.any():
            np.multiply(np.where(tail, tail_term(vf + w, self.tail_basis), 0.0), u0, out=out[20])
        else:
            out[20] = 0.0
        if self.air_density_law != "constant":  # the drag's rows at the air's density (our extension)
            out[list(AIR_COLUMNS)] *= air_density_ratio(t, self.air_density_law)
        return out

    def interval_rates(
        self,
        t: np.ndarray,
        speed: np.ndarray,
        temperature: np.ndarray,
        mass: np.ndarray,
        grade_deg: np.ndarray,
        wind: np.ndarray,
        device_w: np.ndarray,
        soc_pct: np.ndarray | None = None,
    ) -> np.ndarray:
        """Per interval between consecutive samples: the rates (K, N_TRACE) of the integrated quantities.

        ``device_w`` is the measured HVAC + auxiliary power per sample (NaN
        where not measured: the model's device terms apply there); ``soc_pct``
        the battery's state of charge per sample in percent (None or NaN:
        unknown, the regeneration limit is not tapered).  Rates
        times the interval's duration are its contributions; the columns are
        described at :data:`N_TRACE`.  (A transposed view of
        :meth:`interval_rates_t`, which the segmenter uses.)
        """
        tt, v, temp, m, g, w, dev = (
            np.asarray(a, dtype=float) for a in (t, speed, temperature, mass, grade_deg, wind, device_w)
        )
        soc = None if soc_pct is None else np.asarray(soc_pct, dtype=float)
        return self.interval_rates_t(tt, v, temp, m, g, w, dev, soc_pct=soc).T

    def interval_rates_t(
        self,
        t: np.ndarray,
        v: np.ndarray,
        temperature: np.ndarray,
        mass: np.ndarray,
        grade_deg: np.ndarray,
        wind: np.ndarray,
        device_w: np.ndarray,
        out: np.ndarray | None = None,
        warmup_w: np.ndarray | None = None,
        soc_pct: np.ndarray | None = None,
    ) -> np.ndarray:
        """:meth:`interval_rates` transposed, (N_TRACE, K), float arrays in: one contiguous row per quantity.

        ``out``: an (N_TRACE, K) array (rows may be views) to write into.  ``warmup_w``: cabin warm-up
        power per interval (W; device-law vehicles, where the HVAC power is not measured).  ``soc_pct``:
        the state of charge per sample, percent (None = unknown: no taper of the regeneration limit).
        """
        dt = np.diff(t)
        K = dt.shape[0]
        psi = self._power_basis_t(v, temperature, mass, grade_deg, wind)
        if out is None:
            out = np.empty((N_TRACE, K))
        rate = out[:N_PARAMS]
        np.add(psi[:, 1:], psi[:, :-1], out=rate)
        rate *= 0.5  # trapezoid of psi
        m = 0.5 * (mass[1:] + mass[:-1]) * self.rotational_mass_factor
        with np.errstate(divide="ignore", invalid="ignore"):
            p_kin = np.where(
                dt > 0, 0.5 * m * (v[1:] ** 2 - v[:-1] ** 2) / dt, 0.0
            )  # exact dKE over the interval
        k = p_kin / self.eta_traction
        tail = is_tail(0.5 * (wind[1:] + wind[:-1]), self.wind_switch_ms)
        th_m = np.asarray(self.theta_main)
        road = rate[N_DEVICE:]
        q = _rows_dot(th_m[N_DEVICE:], road)  # road-load power at the battery (traction), at the prior
        if tail.any():
            th_t = np.asarray(self.theta_tail)
            q = np.where(tail, _rows_dot(th_t[N_DEVICE:], road), q)
        q += k
        vm = 0.5 * (v[1:] + v[:-1])
        regen = q < 0.0  # the prior's classification (the link acts there)
        if self.regen.lossless:
            c = k.copy()
            out[TAPER_J] = 0.0
        else:
            one = np.ones_like(q)
            soc = None  # the interval's state of charge (NaN where either end is unknown): the limit's taper
            if soc_pct is not None and self.regen.soc_taper_pct is not None:
                soc = 0.5 * (soc_pct[1:] + soc_pct[:-1])
            sl = self.regen.slope(q, one, vm, soc)  # a rate: the power limit over one second
            bound = self.regen.bound(q, one, vm, soc)
            c = bound - sl * (q - k)
            road *= sl
            # the energy's slope in the taper's end fraction, at the prior
            out[TAPER_J] = 0.0 if soc is None else self.regen.taper_fraction_slope(q, one, vm, soc)
        if self.kinetic_scale != 1.0:  # the learnt scale of the traction intervals' kinetic energy
            c = np.where(regen, c, c * self.kinetic_scale)
        rr = out[REGEN_REGRESSOR]
        rr[:N_DEVICE] = 0.0
        np.multiply(road, regen, out=rr[N_DEVICE:])
        out[KINETIC] = np.where(regen, 0.0, c)
        out[REGEN_KNOWN] = np.where(regen, c, 0.0)
        dev = device_w
        measured = np.isfinite(dev[1:]) & np.isfinite(dev[:-1])
        if self.device is not None:  # the law (and aux) where not measured, the measurement where it is
            law = self.device.power(temperature, v)
            law_rate = 0.5 * (law[1:] + law[:-1]) + self.aux_w
            if warmup_w is not None:
                law_rate = law_rate + warmup_w
                out[WARMUP_J] = np.where(measured, 0.0, warmup_w)
            else:
                out[WARMUP_J] = 0.0
            dev_rate = np.where(measured, 0.5 * (dev[1:] + dev[:-1]), 0.0)
            c = c + np.where(measured, dev_rate + self.base_w, law_rate)
            out[DEVICE] = np.where(measured, dev_rate, np.nan)
            basis = self.device.basis(temperature, v).T  # (4, n)
            b_rate = 0.5 * (basis[:, 1:] + basis[:, :-1])
            np.multiply(b_rate, ~measured, out=out[LAW])
            # the law learns from measured stretches at the set-point: not while a cold cabin warms up
            learn = measured if warmup_w is None else measured & ~(warmup_w > 0.0)
            np.multiply(b_rate, learn, out=out[LAW_MEASURED])
            out[LAW_MEASURED_J] = np.where(learn, dev_rate - self.aux_w, 0.0)
        elif (
            measured.any()
        ):  # measured devices: known energy in (and the learnt base power), the model's terms out
            dev_rate = np.where(measured, 0.5 * (dev[1:] + dev[:-1]), 0.0)
            rate[:N_DEVICE, measured] = 0.0
            c = c + dev_rate + np.where(measured, self.base_w, 0.0)
            out[DEVICE] = np.where(measured, dev_rate, np.nan)
        else:
            out[DEVICE] = np.nan
        if self.device is None:
            out[LAW] = 0.0
            out[LAW_MEASURED] = 0.0
            out[LAW_MEASURED_J] = 0.0
            out[WARMUP_J] = 0.0
        out[KNOWN] = c
        e0 = _rows_dot(th_m, rate)  # the interval's power at the prior
        if tail.any():
            e0 = np.where(tail, _rows_dot(np.asarray(self.theta_tail), rate), e0)
        out[GROSS] = np.abs(e0 + c)
        return out
