"""The one telemetry type every driver produces (columnar, numpy arrays).

A CAN log, a live bus, a SUMO co-simulation and a CSV log all end up as
:class:`Telemetry` chunks: time-ordered samples of speed, battery power and the
environment.  The segmenter (:mod:`gbe_filters.drivers.segmenter`) turns them into
:class:`gbe_filters.model.segment.Segment` objects.

Units and signs (the one place they are defined): SI units; ``power_w`` is
the battery's terminal power V*I, **discharge positive** (regeneration and
charging negative), and it *includes* every consumer: ``hvac_w`` (heating and
air conditioning) and ``aux_w`` (the other auxiliaries: 12 V DC/DC, pumps,
electronics) are measured parts of it, consumption positive, NaN where the
source does not measure them.  ``wind_ms`` is the signed headwind (the
component against the direction of travel), ``grade_deg`` is positive uphill.
``soc_pct`` is the battery's state of charge in percent (0-100) as its
management system reports it, NaN where unknown.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from gbe_filters.errors import InputError


@dataclass
class Telemetry:
    """A chunk of time-ordered telemetry samples (all arrays of equal length).

    Attributes
    ----------
    t : seconds (source clock), strictly increasing within a chunk
    speed_ms : vehicle speed, m/s (>= 0)
    power_w : battery power V*I, W, discharge positive
    temperature_c : ambient temperature, deg C
    grade_deg : road grade, degrees (uphill positive)
    mass_kg : vehicle mass, kg
    wind_ms : wind component along the heading, m/s, positive = headwind
    hvac_w : HVAC power, W, consumption positive (NaN where unknown)
    aux_w : other auxiliary power, W, consumption positive (NaN where unknown); optional:
        omitted or None gives NaN for every sample, so the first eight fields
        can be given positionally as before
    cabin_c : cabin air temperature, deg C (NaN where unknown); optional like ``aux_w``.  Only its
        value at a trip's start is used: the cabin warm-up of a device-law vehicle
        (:mod:`gbe_filters.model.device`)
    soc_pct : battery state of charge, percent 0-100 (NaN where unknown); optional like ``aux_w``
    """

    t: np.ndarray
    speed_ms: np.ndarray
    power_w: np.ndarray
    temperature_c: np.ndarray
    grade_deg: np.ndarray
    mass_kg: np.ndarray
    wind_ms: np.ndarray
    hvac_w: np.ndarray
    aux_w: np.ndarray | None = None
    cabin_c: np.ndarray | None = None
    soc_pct: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = None
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:  # only the optional fields may be omitted (t comes first, so n is known)
                v = np.full(n, np.nan)
            a = np.asarray(v, dtype=float)
            if a.ndim == 0:
                a = a.reshape(1)
            setattr(self, f.name, a)
            if n is None:
                n = a.shape[0]
            elif a.shape[0] != n:
                raise InputError(f"Telemetry field {f.name} has {a.shape[0]} samples, expected {n}")

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def empty(cls) -> Telemetry:
        z = np.zeros(0)
        return cls(z, z, z, z, z, z, z, z, z, z)

    @classmethod
    def concat(cls, chunks: list[Telemetry]) -> Telemetry:
        if not chunks:
            return cls.empty()
        return cls(*(np.concatenate([getattr(c, f.name) for c in chunks]) for f in fields(cls)))

    def slice(self, start: int, stop: int) -> Telemetry:
        return Telemetry(*(getattr(self, f.name)[start:stop] for f in fields(self)))
