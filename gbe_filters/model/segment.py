"""The unit-distance ``Segment``: input of both online update paths.

Drivers (CAN replay, live bus, SUMO) integrate telemetry into segments; the
estimators and the comparison API consume them.  Nothing downstream knows the
source.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class Segment:
    """One driven segment, already reduced to steady-state quantities.

    Attributes
    ----------
    distance_m : float
        Distance driven (m), normally the unit distance (500 m).
    duration_s : float
        Time taken (s).
    speed_ms : float
        Mean speed = distance / duration (m/s).
    energy_j : float
        Net battery energy delivered over the segment (J, discharge positive).
        Mean-speed segments (the paper's): corrected for the change of
        kinetic energy (steady-state equivalent).  Trace-integrated segments
        (``regressor`` set): the battery energy as measured.
    temperature_c, mass_kg, grade_deg, wind_ms : float
        Mean environment over the segment (wind positive = headwind).
    t_start : float
        Timestamp of the segment's start (s, source clock).
    regen_j : float
        Energy recovered (charging) within the segment, J >= 0 (informational).
    steady : bool
        False if the speed varied too much to count as steady (flagged; a label
        only for trace-integrated segments, which update either way).
    regressor : tuple of 21 floats or None
        Trace-integrated segments (:mod:`gbe_filters.model.trace`): the model's
        power regressor integrated along the segment's speed trace, so that
        ``energy_j = regressor^T theta + known_j``; None for mean-speed segments.
    known_j : float
        The known part of the energy: kinetic energy through the drivetrain,
        regeneration held at the power limit, measured device energy (J).
    device_j : float
        Measured HVAC + auxiliary energy over the segment (J; NaN where not measured).
    regen_regressor : tuple of 21 floats or None
        Trace-integrated segments: the part of ``regressor`` from the intervals the prior classifies as
        regeneration (road-load power < 0).
    kinetic_j : float
        The part of ``known_j`` from the traction intervals' kinetic energy (J).
    regen_known_j : float
        The part of ``known_j`` from the regeneration intervals (J; their kinetic energy through the link,
        or the power limit); the rest of ``known_j`` is measured device energy.
    gross_j : float
        Sum of ``|energy|`` over the segment's intervals at the prior (J): the energy through the battery
        either way (scales the measurement noise); NaN for mean-speed segments.
    device_s : float
        Time within the segment with measured device power (s; there the model's device terms are out of
        ``regressor``).
    law_regressor, law_measured_regressor : tuple of 4 floats or None
        A device-law vehicle's law basis ``U(v) [H, H^2, C, C^2]`` integrated over the segment where the
        law applies (its energy at the vehicle's coefficients is in ``known_j``) and where the HVAC power
        is measured (:mod:`gbe_filters.model.device`); None without a law.
    law_measured_j : float
        The measured HVAC energy over the measured part (J; device energy less the vehicle's auxiliary
        power): what the law is learnt from.
    warmup_j : float
        A device-law vehicle's cabin warm-up energy in the segment (J, at the vehicle's capacity; in ``known_j``
        too): what the ``warmup`` link group scales.  0 without one, and where the HVAC power is measured.
    taper_j : float
        The segment energy's slope in the state-of-charge taper's end fraction (J per unit fraction, <= 0, at the
        prior: where the tapered regeneration limit holds): what the ``taper`` link group learns the fraction
        from.  0 without a taper or a state of charge.
    sampling_var_j2 : float
        Variance (J^2) of ``energy_j`` as an estimate of the true energy from the power's samples alone: the
        trapezoid of instantaneous power samples misses what the power did between them
        (:mod:`gbe_filters.drivers.segmenter`, S1-S3: the estimation variance of a line integral from point
        samples, from the segment's own samples).  0 where unknown (a segment not made from samples).
    """

    distance_m: float
    duration_s: float
    speed_ms: float
    energy_j: float
    temperature_c: float
    mass_kg: float
    grade_deg: float
    wind_ms: float
    t_start: float = 0.0
    regen_j: float = 0.0
    steady: bool = True
    regressor: tuple[float, ...] | None = None
    known_j: float = 0.0
    device_j: float = math.nan
    regen_regressor: tuple[float, ...] | None = None
    kinetic_j: float = 0.0
    regen_known_j: float = 0.0
    gross_j: float = math.nan
    device_s: float = 0.0
    law_regressor: tuple[float, ...] | None = None
    law_measured_regressor: tuple[float, ...] | None = None
    law_measured_j: float = 0.0
    sampling_var_j2: float = 0.0
    warmup_j: float = 0.0
    taper_j: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)
