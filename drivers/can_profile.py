"""Signal profiles: which DBC signals carry the telemetry fields, with unit and sign.

A profile is a small TOML file::

    name = "gbe-sim"
    description = "the project's simulated vehicle"
    dbc = ["gbe_sim.dbc"]          # default DBC(s), relative to the profile file
    dbc_hint = "..."               # shown when no DBC is given and none is bundled

    [signals]
    speed       = { signal = "VehicleSpeed", unit = "km/h" }
    voltage     = { signal = "PackVoltage", unit = "V" }
    current     = { signal = "PackCurrent", unit = "A", discharge = "positive" }
    temperature = { signal = "AmbientTemperature", unit = "degC" }
    hvac_power  = { signal = "HvacPower", unit = "W" }                 # optional
    grade       = { signal = "RoadGrade", unit = "deg" }               # optional
    mass        = { signal = "VehicleMass", unit = "kg" }              # optional
    wind        = { signal = "HeadwindSpeed", unit = "m/s", positive = "headwind" }  # optional

    [defaults]                     # used where an optional field has no signal (or no value yet)
    mass_kg = 1100.0
    wind_ms = 0.0
    grade_deg = 0.0

Each field except ``current`` may also be a *list* of such tables whose values
are summed (e.g. two HVAC consumers).  Per signal: ``message`` (name or frame id) to pick one
of several messages carrying a signal of that name, ``scale`` (extra factor
after the unit, e.g. 50 for "50 W/bit"), ``sign`` (+1/-1), ``valid = [lo, hi]``
(decoded values outside are dropped and counted).

Bundled profiles are addressed by name (``gbe-sim``, ``leaf-ze1``) or any
profile by path.  Errors (missing or unreadable file, bad TOML, unknown keys,
a signal no DBC has) raise :class:`ProfileError` / :class:`DbcError`, one line each.
"""

from __future__ import annotations

import logging
import math
import os
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from gbe_filters.errors import DbcError, ProfileError

logger = logging.getLogger(__name__)

REQUIRED_FIELDS = ("speed", "voltage", "current", "temperature")
OPTIONAL_FIELDS = ("hvac_power", "grade", "mass", "wind")
FIELDS = REQUIRED_FIELDS + OPTIONAL_FIELDS

# unit -> (factor, offset) onto the telemetry unit: value_si = raw * factor + offset
UNITS: dict[str, dict[str, tuple[float, float]]] = {
    "speed": {"m/s": (1.0, 0.0), "km/h": (1 / 3.6, 0.0), "kph": (1 / 3.6, 0.0), "mph": (0.44704, 0.0)},
    "voltage": {"V": (1.0, 0.0), "mV": (1e-3, 0.0), "kV": (1e3, 0.0)},
    "current": {"A": (1.0, 0.0), "mA": (1e-3, 0.0), "kA": (1e3, 0.0)},
    "temperature": {"degC": (1.0, 0.0), "C": (1.0, 0.0), "K": (1.0, -273.15), "degF": (5 / 9, -160 / 9)},
    "hvac_power": {"W": (1.0, 0.0), "kW": (1e3, 0.0)},
    "grade": {"deg": (1.0, 0.0), "rad": (180 / math.pi, 0.0), "percent": (math.nan, 0.0)},
    "mass": {"kg": (1.0, 0.0), "t": (1e3, 0.0)},
    "wind": {"m/s": (1.0, 0.0), "km/h": (1 / 3.6, 0.0)},
}
"""Accepted units per field (grade in percent is converted with atan)."""

PHYSICAL_LIMITS: dict[str, tuple[float, float]] = {
    "speed": (-150.0, 150.0),  # m/s (540 km/h; reverse allowed, clamped to 0 later)
    "voltage": (0.0, 2000.0),  # V
    "current": (-5000.0, 5000.0),  # A
    "temperature": (-80.0, 100.0),  # degC, ambient
    "hvac_power": (-50_000.0, 50_000.0),  # W
    "grade": (-45.0, 45.0),  # deg
    "mass": (50.0, 100_000.0),  # kg
    "wind": (-100.0, 100.0),  # m/s
}
"""Physical range of each field in its telemetry unit: decoded values outside are dropped and counted
(``invalid``) even when the profile gives no ``valid`` range, so one corrupt but finite value (a float32
3e38 km/h) can never enter the integration."""

SCALE_RANGE = (1e-9, 1e9)
"""Magnitudes a profile ``scale`` may have."""

DEFAULT_FALLBACKS = {"mass_kg": 1100.0, "wind_ms": 0.0, "grade_deg": 0.0, "hvac_w": math.nan}
"""Fallback values of the optional fields (paper vehicle mass, still air, flat road, HVAC unknown)."""

_FALLBACK_OF_FIELD = {"mass": "mass_kg", "wind": "wind_ms", "grade": "grade_deg", "hvac_power": "hvac_w"}
_SIGN_WORDS = {
    "current": ("discharge", {"positive": 1.0, "negative": -1.0}),
    "wind": ("positive", {"headwind": 1.0, "tailwind": -1.0}),
    "grade": ("positive", {"uphill": 1.0, "downhill": -1.0}),
}
_SPEC_KEYS = {"signal", "message", "unit", "scale", "sign", "valid", "discharge", "positive"}
_TOP_KEYS = {"name", "description", "dbc", "dbc_hint", "signals", "defaults"}
BUNDLED_PROFILES = ("gbe-sim", "leaf-ze1")




@dataclass(frozen=True)
class SignalSpec:
    """One DBC signal feeding a telemetry field: value = sign * scale * (raw * factor + offset)."""

    field: str
    signal: str
    message: str | int | None = None
    unit: str = ""
    factor: float = 1.0
    offset: float = 0.0
    percent_grade: bool = False
    valid: tuple[float, float] = (-math.inf, math.inf)

    @property
    def limits(self) -> tuple[float, float]:
        """The physical range of this field (:data:`PHYSICAL_LIMITS`), in the telemetry unit."""
        return PHYSICAL_LIMITS[self.field]

    def convert(self, x):
        """Decoded DBC value(s) -> telemetry unit (numpy arrays welcome)."""
        import numpy as np

        x = np.asarray(x, dtype=float)
        if self.percent_grade:
            return self.factor * np.rad2deg(np.arctan(x / 100.0)) + self.offset
        return x * self.factor + self.offset


@dataclass
class CanProfile:
    """A parsed signal profile (see module docstring)."""

    name: str
    source: str
    signals: dict[str, list[SignalSpec]]
    defaults: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_FALLBACKS))
    dbc: list[Path] = field(default_factory=list)
    dbc_hint: str = ""
    description: str = ""


def _spec(field_name: str, d: object, src: str) -> SignalSpec:
    where = f"{src}: signals.{field_name}"
    if not isinstance(d, dict):
        raise ProfileError(f"{where} must be a table like {{ signal = \"Name\", unit = \"...\" }}")
    unknown = set(d) - _SPEC_KEYS
    if unknown:
        raise ProfileError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    sig = d.get("signal")
    if not isinstance(sig, str) or not sig:
        raise ProfileError(f"{where}: 'signal' (the DBC signal name) is required")
    units = UNITS[field_name]
    unit = d.get("unit")
    if unit not in units:
        raise ProfileError(f"{where}: unit {unit!r} not one of {', '.join(units)}")
    factor, offset = units[unit]
    percent = field_name == "grade" and unit == "percent"
    if percent:
        factor = 1.0
    try:
        scale = float(d.get("scale", 1.0))
        sign = float(d.get("sign", 1.0))
    except (TypeError, ValueError):
        raise ProfileError(f"{where}: scale and sign must be numbers") from None
    if not (math.isfinite(scale) and SCALE_RANGE[0] <= abs(scale) <= SCALE_RANGE[1]) or sign not in (1.0, -1.0):
        raise ProfileError(f"{where}: scale must be finite with magnitude in [{SCALE_RANGE[0]:g}, {SCALE_RANGE[1]:g}], "
                           "sign +1 or -1")  # fmt: skip
    if field_name in _SIGN_WORDS:
        key, words = _SIGN_WORDS[field_name]
        word = d.get(key)
        if word is None and field_name == "current":
            raise ProfileError(f"{where}: say which sign is discharge: discharge = \"positive\" or \"negative\"")
        if word is not None:
            if word not in words:
                raise ProfileError(f"{where}: {key} must be one of {', '.join(words)}")
            sign *= words[word]
    for k in ("discharge", "positive"):
        if k in d and (field_name not in _SIGN_WORDS or _SIGN_WORDS[field_name][0] != k):
            raise ProfileError(f"{where}: key {k!r} does not apply to {field_name}")
    valid = d.get("valid", [-math.inf, math.inf])
    try:
        lo, hi = (float(x) for x in valid)
    except (TypeError, ValueError):
        raise ProfileError(f"{where}: valid must be [low, high]") from None
    if not lo <= hi:
        raise ProfileError(f"{where}: valid range [{lo}, {hi}] is empty")
    msg = d.get("message")
    if msg is not None and not isinstance(msg, str | int) or isinstance(msg, bool):
        raise ProfileError(f"{where}: message must be a message name or frame id")
    k = scale * sign
    return SignalSpec(field_name, sig, msg, unit, factor * k, offset * k, percent, (lo, hi))


def parse_profile(text: str, src: str = "profile", base: Path | None = None) -> CanProfile:
    """Parse profile TOML text; ``base`` is the directory relative DBC paths refer to."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{src}: not valid TOML ({str(exc).splitlines()[0]})") from None
    except RecursionError:
        raise ProfileError(f"{src}: not valid TOML (nested too deeply)") from None
    unknown = set(d) - _TOP_KEYS
    if unknown:
        raise ProfileError(f"{src}: unknown key(s) {', '.join(sorted(unknown))} (expected {', '.join(sorted(_TOP_KEYS))})")
    sigs = d.get("signals")
    if not isinstance(sigs, dict):
        raise ProfileError(f"{src}: a [signals] table is required")
    bad = set(sigs) - set(FIELDS)
    if bad:
        raise ProfileError(f"{src}: unknown field(s) {', '.join(sorted(bad))} in [signals] (fields: {', '.join(FIELDS)})")
    missing = [f for f in REQUIRED_FIELDS if f not in sigs]
    if missing:
        raise ProfileError(f"{src}: [signals] lacks required field(s) {', '.join(missing)}")
    signals: dict[str, list[SignalSpec]] = {}
    for name, v in sigs.items():
        terms = v if isinstance(v, list) else [v]
        if not terms:
            raise ProfileError(f"{src}: signals.{name} is an empty list")
        if name == "current" and len(terms) > 1:  # its frames are the sample times: a second one would be ignored
            raise ProfileError(f"{src}: signals.current must be one signal (its frames are the telemetry samples)")
        signals[name] = [_spec(name, t, src) for t in terms]
    defaults = dict(DEFAULT_FALLBACKS)
    dd = d.get("defaults", {})
    if not isinstance(dd, dict) or set(dd) - set(DEFAULT_FALLBACKS):
        raise ProfileError(f"{src}: [defaults] may only set {', '.join(DEFAULT_FALLBACKS)}")
    for k, v in dd.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or (k != "hvac_w" and not math.isfinite(v)):
            raise ProfileError(f"{src}: defaults.{k} must be a finite number")
        defaults[k] = float(v)
    dbc = d.get("dbc", [])
    if isinstance(dbc, str):
        dbc = [dbc]
    if not isinstance(dbc, list) or not all(isinstance(x, str) for x in dbc):
        raise ProfileError(f"{src}: dbc must be a file name or a list of them")
    base = base or Path(".")
    for key in ("name", "description", "dbc_hint"):
        if not isinstance(d.get(key, ""), str):
            raise ProfileError(f"{src}: {key} must be a string")
    return CanProfile(
        name=d.get("name") or Path(src).stem,
        source=src,
        signals=signals,
        defaults=defaults,
        dbc=[base / x for x in dbc],
        dbc_hint=d.get("dbc_hint", ""),
        description=d.get("description", ""),
    )


def bundled_profile_path(name: str) -> Path:
    """Path of a bundled profile (``gbe-sim`` -> ``gbe_filters/data/gbe-sim.toml``)."""
    return Path(str(resources.files("gbe_filters.data").joinpath(f"{name}.toml")))


def profile_path(name_or_path: str | os.PathLike) -> Path:
    """The file a profile name or path refers to (a path first, then a bundled name); raises :class:`ProfileError`."""
    s = os.fspath(name_or_path)
    path = Path(s)
    if not path.exists() and s in BUNDLED_PROFILES:
        path = bundled_profile_path(s)
    if not path.exists():
        raise ProfileError(f"no such profile: {s} (bundled profiles: {', '.join(BUNDLED_PROFILES)}; or give a .toml path)")
    return path


def load_profile(name_or_path: str | os.PathLike) -> CanProfile:
    """Load a profile by bundled name or by path; raises :class:`ProfileError`.

    Only a regular file of at most :data:`gbe_filters.fileio.MAX_SMALL_FILE_BYTES` is read.
    """
    from gbe_filters.fileio import read_limited

    s = os.fspath(name_or_path)
    path = profile_path(s)
    raw = read_limited(path, "profile", ProfileError)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProfileError(f"{s}: profile is not UTF-8 text (byte {exc.start})") from None
    profile = parse_profile(text, s, path.parent)
    logger.debug("loaded signal profile %s from %s", profile.name, path)
    return profile


def load_dbcs(paths: list[str | os.PathLike]) -> list[tuple[str, object]]:
    """Load DBC (or other cantools) databases, ``strict=False``; raises :class:`DbcError`."""
    import cantools

    out = []
    for p in paths:
        s = os.fspath(p)
        if not os.path.isfile(s):
            raise DbcError(f"{s}: no such DBC file" if not os.path.exists(s) else f"{s}: not a file")
        from gbe_filters.fileio import read_limited

        read_limited(s, "DBC", DbcError)  # a regular file of bounded size, before cantools reads it
        try:
            db = cantools.database.load_file(s, strict=False)
        except Exception as exc:  # cantools raises many types (ParseError, KeyError, UnicodeDecodeError ...)
            why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise DbcError(f"{s}: cannot read DBC ({why[:200]})") from None
        if not getattr(db, "messages", None):
            raise DbcError(f"{s}: no CAN messages in this database")
        logger.debug("loaded DBC %s (%d messages)", s, len(db.messages))
        out.append((s, db))
    return out


@dataclass(frozen=True)
class BoundSignal:
    """A profile signal resolved to a DBC message and signal object."""

    spec: SignalSpec
    dbc: str
    message: object  # cantools Message
    signal: object  # cantools Signal


def _message_matches(msg, want: str | int | None) -> bool:
    if want is None:
        return True
    if isinstance(want, int):
        return msg.frame_id == want
    w = want.strip()
    try:
        return msg.frame_id == int(w, 0)
    except ValueError:
        return msg.name == w


def bind_profile(profile: CanProfile, dbcs: list[tuple[str, object]]) -> dict[str, list[BoundSignal]]:
    """Resolve every profile signal in the DBCs; raises :class:`ProfileError` if one is missing or ambiguous."""
    names = ", ".join(Path(p).name for p, _ in dbcs) or "no DBC"
    out: dict[str, list[BoundSignal]] = {}
    for fname, specs in profile.signals.items():
        bound = []
        for spec in specs:
            hits = []
            for path, db in dbcs:
                for msg in db.messages:
                    if not _message_matches(msg, spec.message):
                        continue
                    for sig in msg.signals:
                        if sig.name == spec.signal:
                            hits.append(BoundSignal(spec, path, msg, sig))
            if not hits:
                extra = f" in message {spec.message}" if spec.message is not None else ""
                raise ProfileError(f"profile {profile.name}: signal {spec.signal!r} ({fname}){extra} is in none of the DBCs ({names})")
            ids = {(h.message.frame_id, h.message.name) for h in hits}
            if len(ids) > 1:
                where = ", ".join(f"{n} (0x{i:X})" for i, n in sorted(ids))
                raise ProfileError(f"profile {profile.name}: signal {spec.signal!r} ({fname}) is in several messages: {where}; set message = ...")
            bound.append(hits[0])
        out[fname] = bound
    return out


def resolve_dbc_paths(profile: CanProfile, dbc_args: list[str] | None) -> list[str]:
    """DBCs to use: the ones given, else the profile's defaults."""
    if dbc_args:
        return [os.fspath(p) for p in dbc_args]
    if not profile.dbc:
        hint = f" ({profile.dbc_hint})" if profile.dbc_hint else ""
        raise ProfileError(f"profile {profile.name} ships no DBC: give the DBC file(s){hint}")
    return [os.fspath(p) for p in profile.dbc]
