"""Vehicle files (TOML) and the bundled presets -> :class:`~gbe_filters.model.vehicle.Vehicle`.

A vehicle file::

    name = "my-car"
    description = "what it is"

    [mass]
    kerb_kg = 1500.0                 # required
    payload_kg = [75.0, 450.0]       # required: driver only .. full; mass range = kerb + payload
    rotational_factor = 1.04         # optional (default 1)

    [aero]                           # cd + frontal_area_m2, or cda_m2 alone
    cd = 0.28
    frontal_area_m2 = 2.3
    air_density = 1.2                # optional (default 1.225)
    air_density_law = "ideal-gas"    # optional: "constant" (default) | "ideal-gas": air_density is
                                     # then the density at 15 C, and the drag scales as 288.15 / (273.15 + T)

    [rolling]
    model = "constant"               # "paper" | "constant" | "road-load"
    coefficient = 0.0085             # constant: f = coefficient
    # paper:     c1, c2 (s^2/m^2), c3 (1/K): f = (c1 + c2 v^2)(1 - c3 T), eq (2)
    # road-load: a_n, b_n_per_ms, c_n_per_ms2  or  a_lbf, b_lbf_per_mph, c_lbf_per_mph2
    #            (EPA test-car-list target coefficients), test_mass_kg (default kerb + 136 kg),
    #            c3 (default 0), test_temperature_c (default 20)

    [drivetrain]
    eta_traction = 0.90              # battery -> wheel, (0, 1]
    eta_regen = 0.85                 # wheel -> battery, [0, 1]
    regen_max_kw = 50.0              # optional (default: no limit)
    regen_min_speed_kmh = 8.0        # optional (default 0)
    regen_soc_taper_pct = [90.0, 98.0]   # optional: the regen limit falls linearly over this SOC (%) ...
    regen_soc_taper_fraction = 0.0       # ... to this fraction of regen_max_kw (default 0; needs regen_max_kw)

    [auxiliary]
    base_w = 250.0                   # optional (default 0)

    [hvac]
    law = "parametric"               # "eq11" | "table1" | "parametric" | "none"
    setpoint_c = 21.0                # parametric law: see gbe_filters.model.hvac
    heating_w_per_k = 100.0
    cooling_w_per_k = 60.0
    base_w = 150.0
    smoothing_k = 6.0

    [device]                         # optional: HVAC power as its own law in T and speed
    setpoint_c = 22.0                # (gbe_filters.model.device; then [hvac] law = "none")
    temperature_coeffs = [70.0, 0.2, -10.0, 2.3]   # a_h W/K, b_h W/K^2, a_c W/K, b_c W/K^2 at U = 1
    speed_knots_ms = [1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 18.0, 28.0]   # optional (these)
    speed_shape = [0.19, 0.36, 0.54, 0.81, 1.0, 1.19, 1.32, 1.48] # optional (all 1)
    standstill_shape = 1.8           # optional (1)
    smoothing_k = 1.0                # optional (1 K)

    [warmup]                         # optional: cabin warm-up from a cold start
    capacity_kj_per_k = 75.0         # electrical kJ per kelvin below the set-point
    power_kw = 4.0                   # optional (4 kW), drawn on top of the law until spent

    [ranges]                         # optional, defaults: Table IV and 5-44 m/s
    temperature_c = [-20.0, 50.0]
    grade_deg = [-4.0, 4.0]
    wind_ms = [-20.0, 20.0]
    speed_ms = [5.0, 44.0]

Unknown keys, missing required keys, wrong types and non-physical values are
one-line :class:`~gbe_filters.errors.VehicleError` s naming the file and key.

Road-load conversion (:func:`road_load_to_rolling`): a coast-down's
``F(v) = A + B v + C v^2`` at the test mass is split into rolling resistance
``c1 = A / (m_t g (1 - c3 T_t))`` (proportional to mass, eq 2), a
mass-independent speed-linear force ``B`` (drivetrain and bearing drag; the
grey-box's b_11 absorbs it exactly) and ``c2 = (C - 0.5 rho C_D A) / (m_t g (1 - c3 T_t))``:
the part of C that the aerodynamic drag of the ``[aero]`` section does not explain (with
``air_density_law = "ideal-gas"``, the drag of the test air at ``T_t``).
"""

from __future__ import annotations

import math
import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, NotRequired, TypedDict

from gbe_filters.errors import VehicleError
from gbe_filters.files.fileio import read_limited
from gbe_filters.model.device import DeviceLaw, WarmUp
from gbe_filters.model.hvac import HvacLaw
from gbe_filters.model.physics import AIR_DENSITY_LAWS, AirDensityLaw, G, air_density_ratio
from gbe_filters.model.vehicle import PAPER, Vehicle

LBF_N = 4.4482216152605
"""Newton per pound-force."""
MPH_MS = 0.44704
"""m/s per mile per hour."""
EPA_TEST_MASS_ADD_KG = 136.0
"""EPA equivalent test weight: curb weight + 300 lb (40 CFR 86.129)."""

PRESET_DIR = "vehicles"
DEFAULT_PRESET = "paper"

_ROLLING_MODELS: dict[str, tuple[set[str], set[str]]] = {
    # rolling.model: (required keys, optional keys)
    "paper": ({"c1", "c2", "c3"}, set()),
    "constant": ({"coefficient"}, set()),
    "road-load": (
        set(),
        {"a_n", "b_n_per_ms", "c_n_per_ms2", "a_lbf", "b_lbf_per_mph", "c_lbf_per_mph2"}
        | {"test_mass_kg", "c3", "test_temperature_c"},
    ),
}

_SECTIONS: dict[str, tuple[set[str], set[str]]] = {
    # section: (required keys, optional keys)
    "mass": ({"kerb_kg", "payload_kg"}, {"rotational_factor"}),
    "aero": (set(), {"cd", "frontal_area_m2", "cda_m2", "air_density", "air_density_law"}),
    "rolling": ({"model"}, set().union(*(req | opt for req, opt in _ROLLING_MODELS.values()))),
    "drivetrain": (
        {"eta_traction", "eta_regen"},
        {"regen_max_kw", "regen_min_speed_kmh", "regen_soc_taper_pct", "regen_soc_taper_fraction"},
    ),
    "auxiliary": (set(), {"base_w"}),
    "hvac": ({"law"}, {"setpoint_c", "heating_w_per_k", "cooling_w_per_k", "base_w", "smoothing_k"}),
    "ranges": (set(), {"temperature_c", "grade_deg", "wind_ms", "speed_ms"}),
    "device": (
        {"setpoint_c", "temperature_coeffs"},
        {"smoothing_k", "speed_knots_ms", "speed_shape", "standstill_shape", "stop_speed_ms"},
    ),
    "warmup": ({"capacity_kj_per_k"}, {"power_kw"}),
}
_REQUIRED_SECTIONS = ("mass", "aero", "rolling", "drivetrain", "hvac")
_TOP = {"name", "description"}


class RollingFields(TypedDict):
    """The rolling-resistance fields of :class:`Vehicle` a vehicle file's [rolling] section gives."""

    c1: float
    c2: float
    c3: float
    rolling_linear_n_per_ms: NotRequired[float]


class _AeroFields(TypedDict):
    cd: float
    area_m2: float
    rho: float
    air_density_law: AirDensityLaw


def _number(src: str, key: str, x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise VehicleError(f"{src}: {key} must be a number (got {x!r})")
    if abs(x) > 10**15 or not math.isfinite(x):  # 400-digit integers and 1e300 are no vehicle's figures
        raise VehicleError(f"{src}: {key} must be a finite number of physical size (got {str(x)[:40]})")
    return float(x)


def road_load_to_rolling(
    a_n: float,
    b_n_per_ms: float,
    c_n_per_ms2: float,
    test_mass_kg: float,
    k_aero: float,
    c3: float = 0.0,
    test_temperature_c: float = 20.0,
) -> RollingFields:
    """Road-load coefficients F = A + B v + C v^2 (SI) -> rolling fields of :class:`~gbe_filters.model.vehicle.Vehicle` (module docstring)."""
    if not (a_n >= 0 and b_n_per_ms >= 0 and c_n_per_ms2 > 0 and test_mass_kg > 0):
        raise VehicleError("road-load coefficients need A >= 0, B >= 0, C > 0 and a test mass > 0")
    if not (0.0 <= c3 < 0.02 and -40.0 <= test_temperature_c <= 60.0 and 1.0 - c3 * test_temperature_c > 0.0):
        raise VehicleError(
            "road-load c3 must be in [0, 0.02) 1/K and test_temperature_c in [-40, 60] C with 1 - c3 T > 0"
        )
    denom = test_mass_kg * G * (1.0 - c3 * test_temperature_c)
    c2 = (c_n_per_ms2 - k_aero) / denom
    if c2 < -1e-12:
        raise VehicleError(
            f"road-load C = {c_n_per_ms2:.4g} N/(m/s)^2 is below the aerodynamic drag 0.5 rho C_D A = "
            f"{k_aero:.4g} of the [aero] section: lower C_D*A or check the units"
        )
    return {"c1": a_n / denom, "c2": max(c2, 0.0), "c3": c3, "rolling_linear_n_per_ms": b_n_per_ms}


def _check_keys(src: str, d: dict) -> None:
    unknown = sorted(map(repr, set(d) - _TOP - set(_SECTIONS)))
    if unknown:
        raise VehicleError(
            f"{src}: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(_TOP | set(_SECTIONS)))})"
        )
    if "name" not in d:
        raise VehicleError(f"{src}: missing key 'name'")
    for sec in _REQUIRED_SECTIONS:
        if sec not in d:
            raise VehicleError(f"{src}: missing section [{sec}]")
    for sec, (req, opt) in _SECTIONS.items():
        if sec not in d:
            continue
        body = d[sec]
        if not isinstance(body, dict):
            raise VehicleError(f"{src}: [{sec}] must be a table")
        bad = sorted(map(repr, set(body) - req - opt))
        if bad:
            raise VehicleError(
                f"{src}: unknown key(s) in [{sec}]: {', '.join(bad)} (known: {', '.join(sorted(req | opt))})"
            )
        miss = sorted(req - set(body))
        if miss:
            raise VehicleError(f"{src}: missing key(s) in [{sec}]: {', '.join(miss)}")


def _aero(src: str, a: dict) -> _AeroFields:
    rho = _number(src, "aero.air_density", a.get("air_density", PAPER.rho))
    law = a.get("air_density_law", "constant")
    if law not in AIR_DENSITY_LAWS:
        raise VehicleError(
            f"{src}: aero.air_density_law must be one of {', '.join(map(repr, AIR_DENSITY_LAWS))} (got {law!r})"
        )
    if "cda_m2" in a:
        if "frontal_area_m2" in a:
            raise VehicleError(f"{src}: give [aero] cd and frontal_area_m2, or cda_m2 -- not both")
        cda = _number(src, "aero.cda_m2", a["cda_m2"])
        cd = _number(src, "aero.cd", a.get("cd", 0.3))
        if cd <= 0 or cda <= 0:
            raise VehicleError(f"{src}: aero cd and cda_m2 must be > 0")
        return {"cd": cd, "area_m2": cda / cd, "rho": rho, "air_density_law": law}
    for k in ("cd", "frontal_area_m2"):
        if k not in a:
            raise VehicleError(f"{src}: missing key(s) in [aero]: {k} (or give cda_m2)")
    return {
        "cd": _number(src, "aero.cd", a["cd"]),
        "area_m2": _number(src, "aero.frontal_area_m2", a["frontal_area_m2"]),
        "rho": rho,
        "air_density_law": law,
    }


def _rolling(
    src: str, r: dict, kerb_kg: float, k_aero: float, density_law: str = "constant"
) -> RollingFields:
    model = r["model"]
    allowed = _ROLLING_MODELS
    if model not in allowed:
        raise VehicleError(f"{src}: rolling.model must be one of {', '.join(allowed)} (got {model!r})")
    req, opt = allowed[model]
    keys = set(r) - {"model"}
    extra = sorted(keys - req - opt)
    if extra:
        raise VehicleError(f"{src}: [rolling] model {model!r} does not take {', '.join(extra)}")
    miss = sorted(req - keys)
    if miss:
        raise VehicleError(f"{src}: [rolling] model {model!r} needs {', '.join(miss)}")
    num = {k: _number(src, f"rolling.{k}", r[k]) for k in keys}
    if model == "paper":
        return {"c1": num["c1"], "c2": num["c2"], "c3": num["c3"]}
    if model == "constant":
        return {"c1": num["coefficient"], "c2": 0.0, "c3": 0.0}
    si, imp = ("a_n", "b_n_per_ms", "c_n_per_ms2"), ("a_lbf", "b_lbf_per_mph", "c_lbf_per_mph2")
    if all(k in num for k in si) and not any(k in num for k in imp):
        a, b, c = (num[k] for k in si)
    elif all(k in num for k in imp) and not any(k in num for k in si):
        a, b, c = (
            num["a_lbf"] * LBF_N,
            num["b_lbf_per_mph"] * LBF_N / MPH_MS,
            num["c_lbf_per_mph2"] * LBF_N / MPH_MS**2,
        )
    else:
        raise VehicleError(
            f"{src}: [rolling] road-load needs a_n, b_n_per_ms, c_n_per_ms2 or a_lbf, b_lbf_per_mph, "
            "c_lbf_per_mph2 (one complete set)"
        )
    test_mass = num.get("test_mass_kg", kerb_kg + EPA_TEST_MASS_ADD_KG)
    test_t = num.get("test_temperature_c", 20.0)
    if -40.0 <= test_t <= 60.0:  # the drag in C is the test air's (road_load_to_rolling checks the range)
        k_aero = k_aero * float(air_density_ratio(test_t, density_law))
    return road_load_to_rolling(a, b, c, test_mass, k_aero, num.get("c3", 0.0), test_t)


def _taper(src: str, dt: dict) -> tuple[float, float] | None:
    """The [drivetrain] SOC taper of the regen limit, ``[start, end]`` in percent (None: no taper)."""
    if "regen_soc_taper_pct" not in dt:
        if "regen_soc_taper_fraction" in dt:
            raise VehicleError(
                f"{src}: drivetrain.regen_soc_taper_fraction needs regen_soc_taper_pct = [start, end]"
            )
        return None
    t = dt["regen_soc_taper_pct"]
    if not isinstance(t, list) or len(t) != 2:
        raise VehicleError(f"{src}: drivetrain.regen_soc_taper_pct must be [start, end] in % (got {t!r})")
    return (
        _number(src, "drivetrain.regen_soc_taper_pct[0]", t[0]),
        _number(src, "drivetrain.regen_soc_taper_pct[1]", t[1]),
    )


def vehicle_from_toml_dict(d: Any, src: str = "vehicle") -> Vehicle:
    """Build a :class:`~gbe_filters.model.vehicle.Vehicle` from a parsed vehicle file (module docstring); raises :class:`~gbe_filters.errors.VehicleError`."""
    if not isinstance(d, dict):
        raise VehicleError(f"{src}: not a table")
    _check_keys(src, d)
    try:
        name, desc = d["name"], d.get("description", "")
        if not isinstance(name, str) or not isinstance(desc, str):
            raise VehicleError("name and description must be strings")
        mass = d["mass"]
        kerb = _number(src, "mass.kerb_kg", mass["kerb_kg"])
        aero = _aero(src, d["aero"])
        k_aero = 0.5 * aero["cd"] * aero["rho"] * aero["area_m2"]
        rolling = _rolling(src, d["rolling"], kerb, k_aero, aero["air_density_law"])
        dt = d["drivetrain"]
        regen_kw = (
            _number(src, "drivetrain.regen_max_kw", dt["regen_max_kw"]) if "regen_max_kw" in dt else math.inf
        )
        hv = dict(d["hvac"])
        hvac = HvacLaw(**hv)
        device = DeviceLaw.from_dict(dict(d["device"])) if "device" in d else None
        wu = d.get("warmup", {})
        warmup = WarmUp(
            1000.0 * _number(src, "warmup.capacity_kj_per_k", wu.get("capacity_kj_per_k", 0.0)),
            1000.0 * _number(src, "warmup.power_kw", wu.get("power_kw", 4.0)),
        )
        ranges: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in d.get("ranges", {}).items()
        }
        return Vehicle(
            name=name,
            description=desc,
            source=src,
            kerb_mass_kg=kerb,
            payload_kg=mass["payload_kg"],
            rotational_mass_factor=mass.get("rotational_factor", 1.0),
            **aero,
            **rolling,
            eta_traction=dt["eta_traction"],
            eta_regen=dt["eta_regen"],
            regen_max_w=1000.0 * regen_kw,
            regen_min_speed_ms=_number(
                src, "drivetrain.regen_min_speed_kmh", dt.get("regen_min_speed_kmh", 0.0)
            )
            / 3.6,
            regen_soc_taper_pct=_taper(src, dt),
            regen_soc_taper_fraction=_number(
                src, "drivetrain.regen_soc_taper_fraction", dt.get("regen_soc_taper_fraction", 0.0)
            ),
            aux_w=d.get("auxiliary", {}).get("base_w", 0.0),
            hvac=hvac,
            device=device,
            warmup=warmup,
            **ranges,
        )
    except VehicleError as exc:
        msg = str(exc)
        raise VehicleError(msg if msg.startswith(src) else f"{src}: {msg}") from None
    except TypeError as exc:  # a wrong type reaching a dataclass
        raise VehicleError(f"{src}: {exc}") from None


def load_vehicle_file(path: str | os.PathLike) -> Vehicle:
    """Read a vehicle file (TOML)."""
    src = str(path)
    try:  # a regular file of bounded size only: a FIFO or a device is refused, never read without limit
        text = read_limited(path, "vehicle file", VehicleError).decode("utf-8")
    except OSError as exc:
        raise VehicleError(f"{src}: cannot read vehicle file ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise VehicleError(f"{src}: not UTF-8 text") from None
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise VehicleError(f"{src}: TOML error: {exc}") from None
    except RecursionError:
        raise VehicleError(f"{src}: TOML error: nested too deeply") from None
    return vehicle_from_toml_dict(d, src)


def _preset_root():
    return resources.files("gbe_filters.data").joinpath(PRESET_DIR)


def preset_names() -> list[str]:
    """Names of the bundled presets, the default (``paper``) first."""
    names = sorted(p.name[:-5] for p in _preset_root().iterdir() if p.name.endswith(".toml"))
    return [DEFAULT_PRESET] + [n for n in names if n != DEFAULT_PRESET]


def load_preset(name: str) -> Vehicle:
    """A bundled preset by name (``gbe vehicles`` lists them)."""
    names = preset_names()
    if name not in names:
        raise VehicleError(
            f"unknown vehicle preset {name!r} (presets: {', '.join(names)}; or give a .toml file)"
        )
    res = _preset_root().joinpath(f"{name}.toml")
    try:
        d = tomllib.loads(res.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:  # pragma: no cover - bundled files are tested
        raise VehicleError(f"preset {name}: TOML error: {exc}") from None
    return vehicle_from_toml_dict(d, f"preset:{name}")


def resolve_vehicle(spec: str | os.PathLike | Vehicle | None) -> Vehicle:
    """A :class:`~gbe_filters.model.vehicle.Vehicle` from a preset name, a ``.toml`` path, ``fastsim:NAME`` or a Vehicle (None: ``paper``)."""
    if spec is None:
        return PAPER
    if isinstance(spec, Vehicle):
        return spec
    s = str(spec)
    if s.startswith("fastsim:"):
        from gbe_filters.fit.fastsim_plant import fastsim_vehicle

        return fastsim_vehicle(s[len("fastsim:") :])
    if s == DEFAULT_PRESET:
        return PAPER
    if s.endswith(".toml") or os.sep in s or Path(s).exists():
        return load_vehicle_file(s)
    return load_preset(s)
