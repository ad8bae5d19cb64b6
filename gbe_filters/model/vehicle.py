"""The vehicle: everything the battery-side baseline (eq 1-5 with a drivetrain) needs, and its ranges.

:class:`Vehicle` is the typed description a vehicle file (TOML, see
:mod:`gbe_filters.model.vehicle_file`) or a preset turns into.  It carries

* the road load of eq (1)-(3): mass, C_D and A (and air density), the
  rolling resistance in the paper's form ``f = (c1 + c2 v^2)(1 - c3 T)``
  (eq 2; a constant coefficient is ``c2 = c3 = 0``) plus an optional
  mass-independent force linear in speed (the B term of published road-load
  coefficients, see :func:`gbe_filters.model.vehicle_file.road_load_to_rolling`);
* the drivetrain between battery and wheel: efficiency in traction and in
  regeneration, a regeneration power limit (optionally tapering with the state
  of charge, :mod:`gbe_filters.model.regen`) and a low-speed regen cut-off;
* the auxiliary base power and the HVAC law (:class:`~gbe_filters.model.hvac.HvacLaw`);
* the rotational-mass factor (kinetic energy ``0.5 * factor * m * v^2``; it
  does not enter the steady-state model);
* the environment ranges used for training and validity: temperature, grade,
  wind and speed, and the mass range ``kerb_mass_kg + payload_kg``.

:data:`PAPER` is the paper's car (Section II with c2 and C_D*rho*A inferred
from Tables VI-VII, see :mod:`gbe_filters.model.physics`): lossless drivetrain, no
auxiliary base power, eq (11), Table IV ranges.  With it every figure of the
toolbox is what it was before vehicles existed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from gbe_filters.errors import VehicleError
from gbe_filters.model.device import DeviceLaw, WarmUp
from gbe_filters.model.hvac import HvacLaw
from gbe_filters.model.inputs import SPEED_RANGE_MS, TABLE_IV_RANGES
from gbe_filters.model.physics import AIR_DENSITY_LAWS, PAPER_VEHICLE, AirDensityLaw, VehicleParams

PLANTS = ("physics", "fastsim")
"""Where a model's training data come from: the battery-side baseline or FASTSim."""

RANGE_KEYS = ("temperature_c", "mass_kg", "grade_deg", "wind_ms", "speed_ms")
"""Names of :attr:`Vehicle.ranges` (``mass_kg`` is derived from kerb mass and payload)."""

HVAC_TEMPERATURE_LIMITS_C = (-40.0, 60.0)
"""Temperatures a vehicle's range may span at all (the paper's eq 11 is fitted on [-20, 50])."""


DRIVER_KG = 75.0
"""One driver, as in the EU "mass in running order" (kerb mass + 75 kg)."""


UPPER_LIMITS: dict[str, tuple[float, str]] = {
    "kerb_mass_kg": (100_000.0, " kg"),
    "rotational_mass_factor": (3.0, ""),
    "cd": (3.0, ""),
    "area_m2": (30.0, " m^2"),
    "rolling_linear_n_per_ms": (10_000.0, " N/(m/s)"),
    "regen_max_w": (10e6, " W"),
    "regen_min_speed_ms": (50.0, " m/s"),
    "aux_w": (100_000.0, " W"),
}
"""Largest physical value of a vehicle's numbers (finite is not enough: a 1e300 field, or a kerb mass of
2^63 - 1 kg, gives a model of NaNs or a singular fit); a 100 t truck is inside."""
MIN_RANGE_WIDTH = {"temperature_c": 1.0, "grade_deg": 0.1, "wind_ms": 0.1, "speed_ms": 1.0}
"""Narrowest validity range the fit can sample (a 1e-9 m/s wide speed range makes its design singular)."""


def _num(name: str, x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise VehicleError(f"{name} must be a number (got {x!r})")
    try:
        x = float(x)
    except OverflowError:  # an integer of hundreds of digits
        raise VehicleError(
            f"{name} must be a number of physical size (got an integer of {len(str(abs(x)))} digits)"
        ) from None
    if math.isnan(x):
        raise VehicleError(f"{name} must be a number (got NaN)")
    return x


def _pair(name: str, x: Any) -> tuple[float, float]:
    if not isinstance(x, (list, tuple)) or len(x) != 2:
        raise VehicleError(f"{name} must be a pair [low, high] (got {x!r})")
    lo, hi = _num(f"{name}[0]", x[0]), _num(f"{name}[1]", x[1])
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise VehicleError(f"{name} must be finite with low < high (got [{lo:g}, {hi:g}])")
    return lo, hi


@dataclass(frozen=True)
class Vehicle:
    """One vehicle (see module docstring).  Validated on construction (:class:`~gbe_filters.errors.VehicleError`).

    Attributes
    ----------
    name, description, source : str
        Identity; ``source`` says where it came from (``preset:NAME``, a file path, ``fastsim:NAME``).
    kerb_mass_kg : float
        Kerb mass (kg, > 0).
    payload_kg : (float, float)
        Payload range (kg, >= 0): the mass range is kerb + payload.
    rotational_mass_factor : float
        Equivalent-mass factor of the rotating parts (>= 1).
    cd, area_m2, rho : float
        Drag coefficient, frontal area (m^2) and air density (kg/m^3) of eq (3).
    air_density_law : {"constant", "ideal-gas"}
        ``"constant"``: ``rho`` at every temperature (the paper's eq 3); ``"ideal-gas"``: ``rho`` is the
        density at 15 C and the drag follows ``rho (273.15 + 15) / (273.15 + T)``
        (:func:`~gbe_filters.model.physics.air_density_ratio`; our extension).
    c1, c2, c3 : float
        Rolling resistance of eq (2), c2 in s^2/m^2, c3 in 1/K.
    rolling_linear_n_per_ms : float
        Mass-independent road-load force per unit speed (N per m/s), the B term of road-load data.
    eta_traction, eta_regen : float
        Battery-to-wheel efficiency while driving, wheel-to-battery while regenerating (0, 1].
    regen_max_w : float
        Largest power the battery accepts from regeneration (W, > 0; ``inf`` = no limit).
    regen_min_speed_ms : float
        Below this speed the brakes are friction only (m/s, >= 0).
    regen_soc_taper_pct : (float, float) or None
        State of charge (percent, 0 <= start < end <= 100) over which the regeneration power limit falls
        linearly to ``regen_soc_taper_fraction`` of itself (needs a finite ``regen_max_w``); None = no taper.
    regen_soc_taper_fraction : float
        Fraction in [0, 1] of the regeneration power limit left at the taper's end and above.
    aux_w : float
        Auxiliary base power (12 V systems, electronics), W >= 0.
    hvac : HvacLaw
        Climate-system power against ambient temperature (inside the road-load polynomial's ``b_-1i``).
    device : DeviceLaw or None
        HVAC power as its own law in temperature and speed (:mod:`gbe_filters.model.device`); when set,
        the road-load sub-parameters carry no HVAC (``hvac`` is then ``none``).
    warmup : WarmUp
        Cabin warm-up energy per kelvin below the set-point (0: none).
    temperature_c, grade_deg, wind_ms, speed_ms : (float, float)
        Training and validity ranges (deg C, degrees, m/s with headwind positive, m/s).
    """

    name: str = "paper"
    description: str = ""
    source: str = ""
    kerb_mass_kg: float = 1000.0
    payload_kg: tuple[float, float] = (0.0, 200.0)
    rotational_mass_factor: float = 1.0
    cd: float = PAPER_VEHICLE.cd
    area_m2: float = PAPER_VEHICLE.area
    rho: float = PAPER_VEHICLE.rho
    air_density_law: AirDensityLaw = "constant"
    c1: float = PAPER_VEHICLE.c1
    c2: float = PAPER_VEHICLE.c2
    c3: float = PAPER_VEHICLE.c3
    rolling_linear_n_per_ms: float = 0.0
    eta_traction: float = 1.0
    eta_regen: float = 1.0
    regen_max_w: float = math.inf
    regen_min_speed_ms: float = 0.0
    regen_soc_taper_pct: tuple[float, float] | None = None
    regen_soc_taper_fraction: float = 0.0
    aux_w: float = 0.0
    hvac: HvacLaw = field(default_factory=HvacLaw)
    device: DeviceLaw | None = None
    warmup: WarmUp = field(default_factory=WarmUp)
    temperature_c: tuple[float, float] = TABLE_IV_RANGES["temperature_c"]
    grade_deg: tuple[float, float] = TABLE_IV_RANGES["grade_deg"]
    wind_ms: tuple[float, float] = TABLE_IV_RANGES["wind_ms"]
    speed_ms: tuple[float, float] = SPEED_RANGE_MS

    def __post_init__(self) -> None:
        for f in ("name", "description", "source"):
            if not isinstance(getattr(self, f), str):
                raise VehicleError(f"{f} must be a string (got {getattr(self, f)!r})")
        if not self.name.strip():
            raise VehicleError("name must not be empty")
        if not isinstance(self.hvac, HvacLaw):
            raise VehicleError("hvac must be an HvacLaw")
        if self.device is not None and not isinstance(self.device, DeviceLaw):
            raise VehicleError("device must be a DeviceLaw")
        if self.device is not None and self.hvac.law != "none":
            raise VehicleError(
                "a vehicle with a device law has hvac law 'none' (the HVAC power is the device law's)"
            )
        if not isinstance(self.warmup, WarmUp):
            raise VehicleError("warmup must be a WarmUp")
        if self.air_density_law not in AIR_DENSITY_LAWS:
            raise VehicleError(
                f"air_density_law must be one of {', '.join(AIR_DENSITY_LAWS)} (got {self.air_density_law!r})"
            )
        for fld in fields(self):  # not ``f``: that name is a str above
            if fld.type in ("float",):
                object.__setattr__(self, fld.name, _num(fld.name, getattr(self, fld.name)))
        for f in ("payload_kg", "temperature_c", "grade_deg", "wind_ms", "speed_ms"):
            object.__setattr__(self, f, _pair(f, getattr(self, f)))
        if self.regen_soc_taper_pct is not None:
            object.__setattr__(
                self, "regen_soc_taper_pct", _pair("regen_soc_taper_pct", self.regen_soc_taper_pct)
            )
        self._check_physical()

    def _check_physical(self) -> None:
        finite = [f.name for f in fields(self) if f.type == "float" and f.name != "regen_max_w"]
        for name in finite:
            if not math.isfinite(getattr(self, name)):
                raise VehicleError(f"{name} must be finite (got {getattr(self, name)})")
        checks = [
            (self.kerb_mass_kg > 0, "kerb_mass_kg must be > 0 kg"),
            (self.payload_kg[0] >= 0, "payload_kg must be >= 0 kg"),
            (self.rotational_mass_factor >= 1.0, "rotational_mass_factor must be >= 1"),
            (self.cd > 0 and self.area_m2 > 0, "cd and area_m2 must be > 0"),
            (0.5 <= self.rho <= 1.6, "rho must be an air density in [0.5, 1.6] kg/m^3"),
            (self.c1 >= 0 and self.c2 >= 0, "rolling coefficients c1, c2 must be >= 0"),
            (0 <= self.c3 < 0.02, "c3 must be in [0, 0.02) 1/K"),
            (self.rolling_linear_n_per_ms >= 0, "rolling_linear_n_per_ms must be >= 0"),
            (0 < self.eta_traction <= 1, "eta_traction must be in (0, 1]"),
            (0 <= self.eta_regen <= 1, "eta_regen must be in [0, 1]"),
            (self.regen_max_w > 0, "regen_max_w must be > 0 W"),
            (self.regen_min_speed_ms >= 0, "regen_min_speed_ms must be >= 0 m/s"),
            (
                self.regen_soc_taper_pct is None
                or 0.0 <= self.regen_soc_taper_pct[0] < self.regen_soc_taper_pct[1] <= 100.0,
                "regen_soc_taper_pct must be [start, end] with 0 <= start < end <= 100 (%)",
            ),
            (
                self.regen_soc_taper_pct is None or math.isfinite(self.regen_max_w),
                "a regen SOC taper scales the regen power limit: give regen_max_w (regen_max_kw)",
            ),
            (0 <= self.regen_soc_taper_fraction <= 1, "regen_soc_taper_fraction must be in [0, 1]"),
            (self.aux_w >= 0, "aux_w must be >= 0 W"),
            (self.speed_ms[0] > 0, "speed range must be > 0 m/s (the model has a 1/v term)"),
            (
                -30.0 <= self.grade_deg[0] and self.grade_deg[1] <= 30.0,
                "grade range must lie in [-30, 30] degrees",
            ),
            (
                HVAC_TEMPERATURE_LIMITS_C[0] <= self.temperature_c[0]
                and self.temperature_c[1] <= HVAC_TEMPERATURE_LIMITS_C[1],
                f"temperature range must lie in [{HVAC_TEMPERATURE_LIMITS_C[0]:g}, {HVAC_TEMPERATURE_LIMITS_C[1]:g}] C",
            ),
        ]
        checks += [
            (getattr(self, name) <= hi, f"{name} must be <= {hi:g}{unit}")
            for name, (hi, unit) in UPPER_LIMITS.items()
            if name != "regen_max_w" or math.isfinite(self.regen_max_w)
        ]
        checks += [
            (self.payload_kg[1] <= UPPER_LIMITS["kerb_mass_kg"][0], "payload_kg must be <= 100000 kg"),
            (self.speed_ms[1] <= 100.0, "speed range must lie below 100 m/s"),
            (-60.0 <= self.wind_ms[0] and self.wind_ms[1] <= 60.0, "wind range must lie in [-60, 60] m/s"),
            (
                1.0 - self.c3 * self.temperature_c[1] > 0.0,
                "1 - c3 T must stay > 0 over the temperature range",
            ),
        ]
        checks += [
            (
                getattr(self, name)[1] - getattr(self, name)[0] >= w,
                f"{name} range must be at least {w:g} wide",
            )
            for name, w in MIN_RANGE_WIDTH.items()
        ]
        for ok, msg in checks:
            if not ok:
                raise VehicleError(f"vehicle {self.name!r}: {msg}")
        f_max = (self.c1 + self.c2 * self.speed_ms[1] ** 2) * (1.0 - self.c3 * self.temperature_c[0])
        if f_max > 0.1:
            raise VehicleError(
                f"vehicle {self.name!r}: rolling coefficient reaches {f_max:.3g} at {self.speed_ms[1]:g} m/s "
                "(> 0.1: check the units of c2, s^2/m^2)"
            )

    # -- derived ------------------------------------------------------------
    @property
    def driving_mass_kg(self) -> float:
        """The mass a log without a mass column is driven at: kerb mass + one 75 kg driver, within the range.

        The EU "mass in running order" convention (kerb + 75 kg driver); the
        replay's mass when neither the log nor ``--mass`` gives one (a log
        profile describes a file format, not a car).
        """
        lo, hi = self.mass_range_kg
        return min(max(self.kerb_mass_kg + DRIVER_KG, lo), hi)

    @property
    def mass_range_kg(self) -> tuple[float, float]:
        """Training and validity range of the mass: kerb mass + payload range."""
        return (self.kerb_mass_kg + self.payload_kg[0], self.kerb_mass_kg + self.payload_kg[1])

    @property
    def ranges(self) -> dict[str, tuple[float, float]]:
        """Environment ranges by name (:data:`RANGE_KEYS`), the domain the model is trained on and valid in."""
        return {
            "temperature_c": self.temperature_c,
            "mass_kg": self.mass_range_kg,
            "grade_deg": self.grade_deg,
            "wind_ms": self.wind_ms,
            "speed_ms": self.speed_ms,
        }

    @property
    def params(self) -> VehicleParams:
        """The road-load constants as the wheel-side physics of :mod:`gbe_filters.model.physics` takes them."""
        hv = self.hvac.law if self.hvac.law in ("eq11", "table1") else "eq11"
        return VehicleParams(
            self.c1, self.c2, self.c3, self.cd, self.rho, self.area_m2, hv, self.air_density_law
        )

    def differences(self, other: Vehicle, identified: bool = False) -> list[str]:
        """The fields in which ``other`` describes another car than this one (empty: the same car).

        Compared: every field of :meth:`to_dict` but ``source`` and ``description`` (where a description
        came from), and but what a model learns or identifies on purpose: the device law's
        ``temperature_coeffs`` (learnt online from measured HVAC rows), the cabin ``warmup`` and the SOC taper's
        ``regen_soc_taper_fraction`` (the ``imm``'s ``warmup`` and ``taper`` link groups fold them into a saved
        model's vehicle, which the next day's replay must take with the same ``--vehicle``).  ``identified=True`` (a FASTSim
        record, whose drivetrain, HVAC law and warm-up :func:`~gbe_filters.fit.training.fit_model`
        identifies from the plant's runs) leaves out ``eta_traction``, ``eta_regen``,
        ``rotational_mass_factor``, ``hvac``, ``device`` and ``warmup`` too.
        """
        skip = {"source", "description", "warmup", "regen_soc_taper_fraction"}
        if identified:
            skip |= {"eta_traction", "eta_regen", "rotational_mass_factor", "hvac", "device", "warmup"}
        a, b = self.to_dict(), other.to_dict()
        for d in (a, b):
            dev = d.get("device")
            if isinstance(dev, dict):
                d["device"] = {k: v for k, v in dev.items() if k != "temperature_coeffs"}
        return sorted(k for k in set(a) | set(b) if k not in skip and a.get(k) != b.get(k))

    @property
    def k_aero(self) -> float:
        """0.5 C_D rho A (kg/m)."""
        return 0.5 * self.cd * self.rho * self.area_m2

    @property
    def lossless(self) -> bool:
        """True if the battery sees the wheel power unchanged (the paper's assumption)."""
        return (
            self.eta_traction == 1.0
            and self.eta_regen == 1.0
            and math.isinf(self.regen_max_w)
            and self.regen_min_speed_ms == 0.0
        )

    def kinetic_mass(self, mass_kg: float) -> float:
        """Equivalent mass of the kinetic energy: ``rotational_mass_factor * mass_kg``."""
        return self.rotational_mass_factor * float(mass_kg)

    def with_changes(self, **changes: Any) -> Vehicle:
        """A validated copy with fields changed."""
        return replace(self, **changes)

    # -- serialisation ------------------------------------------------------
    def to_dict(self) -> dict:
        """Plain JSON-able dict (``regen_max_w`` = None for no limit); :meth:`from_dict` inverts it.

        The SOC taper's two keys are written only for a vehicle that has one, and ``air_density_law``
        only when it is not ``"constant"``, so the vehicle of a model file without them holds what it held
        before they existed.
        """
        d = asdict(self)
        if self.air_density_law == "constant":
            del d["air_density_law"]
        d["hvac"] = self.hvac.to_dict()
        if self.warmup == WarmUp():  # the default (no warm-up): files without it read back the same
            del d["warmup"]
        else:
            d["warmup"] = self.warmup.to_dict()
        if self.device is None:
            del d["device"]
        else:
            d["device"] = self.device.to_dict()
        for k in ("payload_kg", "temperature_c", "grade_deg", "wind_ms", "speed_ms"):
            d[k] = list(d[k])
        d["regen_max_w"] = None if math.isinf(self.regen_max_w) else self.regen_max_w
        if self.regen_soc_taper_pct is None:
            del d["regen_soc_taper_pct"], d["regen_soc_taper_fraction"]
        else:
            d["regen_soc_taper_pct"] = list(self.regen_soc_taper_pct)
        return d

    @classmethod
    def from_dict(cls, d: Any) -> Vehicle:
        """Inverse of :meth:`to_dict`; raises :class:`~gbe_filters.errors.VehicleError` for unknown or malformed entries."""
        if not isinstance(d, dict):
            raise VehicleError("vehicle must be an object")
        known = {f.name for f in fields(cls)}
        unknown = sorted(map(repr, set(d) - known))
        if unknown:
            raise VehicleError(f"unknown vehicle field(s): {', '.join(unknown)}")
        kw = dict(d)
        if "hvac" in kw:
            h = kw["hvac"]
            if not isinstance(h, dict):
                raise VehicleError("hvac must be an object")
            hk = {f.name for f in fields(HvacLaw)}
            if set(h) - hk:
                raise VehicleError(f"unknown hvac field(s): {', '.join(sorted(set(h) - hk))}")
            kw["hvac"] = HvacLaw(**h)
        if "device" in kw:
            kw["device"] = None if kw["device"] is None else DeviceLaw.from_dict(kw["device"])
        if "warmup" in kw:
            w = kw["warmup"]
            if not isinstance(w, dict) or set(w) - {"capacity_j_per_k", "power_w"}:
                raise VehicleError("warmup must be an object with capacity_j_per_k and power_w")
            kw["warmup"] = WarmUp(**w)
        if kw.get("regen_max_w", 0.0) is None:
            kw["regen_max_w"] = math.inf
        return cls(**kw)


PAPER = Vehicle(
    name="paper",
    description="The paper's vehicle (Section II, Table IV): lossless, eq (11) HVAC, 1000-1200 kg",
    source="preset:paper",
)
"""The paper vehicle: lossless, eq (11), Table IV ranges (mass 1000-1200 kg)."""
