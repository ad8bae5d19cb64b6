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
    soc         = { signal = "StateOfCharge", unit = "%" }             # optional: battery state of charge
    grade       = { signal = "RoadGrade", unit = "deg" }               # optional
    mass        = { signal = "VehicleMass", unit = "kg" }              # optional
    wind        = { signal = "HeadwindSpeed", unit = "m/s", positive = "headwind" }  # optional

    [defaults]                     # used where an optional field has no signal (or no value yet)
    wind_ms = 0.0
    grade_deg = 0.0

Each field except ``current`` may also be a *list* of such tables whose values
are summed (e.g. two HVAC consumers).  Per signal: ``message`` (name or frame id) to pick one
of several messages carrying a signal of that name, ``scale`` (extra factor
after the unit, e.g. 50 for "50 W/bit"), ``sign`` (+1/-1), ``valid = [lo, hi]``
(decoded values outside are dropped and counted).

Bundled profiles are addressed by name (``gbe-sim``, ``leaf-ze1``) or any
profile by path.  Errors (missing or unreadable file, bad TOML, unknown keys,
a signal no DBC has) raise :class:`~gbe_filters.errors.ProfileError` / :class:`~gbe_filters.errors.DbcError`, one line each.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, cast

from gbe_filters.errors import DbcError, ProfileError

from .profile_file import bundled_profile_path as bundled_profile_path  # re-exported
from .profile_file import field_table, find_profile, parse_toml, read_profile_text
from .units import CONVERSION_KEYS, PHYSICAL_LIMITS, convert_values, parse_conversion
from .units import UNITS as UNITS  # re-exported: the unit table lives in drivers/units.py

if TYPE_CHECKING:
    from cantools.database.can import Database, Message, Signal

logger = logging.getLogger(__name__)

REQUIRED_FIELDS = ("speed", "voltage", "current", "temperature")
OPTIONAL_FIELDS = ("hvac_power", "grade", "mass", "wind", "soc")
FIELDS = REQUIRED_FIELDS + OPTIONAL_FIELDS

DEFAULT_FALLBACKS = {"mass_kg": 1100.0, "wind_ms": 0.0, "grade_deg": 0.0, "hvac_w": math.nan}
"""Fallback values of the optional fields (paper vehicle mass, still air, flat road, HVAC unknown)."""

_FALLBACK_OF_FIELD = {"mass": "mass_kg", "wind": "wind_ms", "grade": "grade_deg", "hvac_power": "hvac_w"}
_SPEC_KEYS = {"signal", "message"} | CONVERSION_KEYS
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
        """The physical range of this field (:data:`~gbe_filters.drivers.units.PHYSICAL_LIMITS`), in the telemetry unit."""
        return PHYSICAL_LIMITS[self.field]

    def convert(self, x):
        """Decoded DBC value(s) -> telemetry unit (numpy arrays welcome)."""
        return convert_values(x, self.factor, self.offset, self.percent_grade)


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
        raise ProfileError(f'{where} must be a table like {{ signal = "Name", unit = "..." }}')
    unknown = set(d) - _SPEC_KEYS
    if unknown:
        raise ProfileError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    sig = d.get("signal")
    if not isinstance(sig, str) or not sig:
        raise ProfileError(f"{where}: 'signal' (the DBC signal name) is required")
    conv = parse_conversion(field_name, d, where)
    msg = d.get("message")
    if msg is not None and not isinstance(msg, str | int) or isinstance(msg, bool):
        raise ProfileError(f"{where}: message must be a message name or frame id")
    return SignalSpec(
        field_name, sig, msg, conv.unit, conv.factor, conv.offset, conv.percent_grade, conv.valid
    )


def parse_profile(text: str, src: str = "profile", base: Path | None = None) -> CanProfile:
    """Parse profile TOML text; ``base`` is the directory relative DBC paths refer to."""
    d = parse_toml(text, src)
    sigs = field_table(d, src, _TOP_KEYS, "signals", FIELDS, REQUIRED_FIELDS)
    signals: dict[str, list[SignalSpec]] = {}
    for name, v in sigs.items():
        terms = v if isinstance(v, list) else [v]
        if not terms:
            raise ProfileError(f"{src}: signals.{name} is an empty list")
        if (
            name == "current" and len(terms) > 1
        ):  # its frames are the sample times: a second one would be ignored
            raise ProfileError(
                f"{src}: signals.current must be one signal (its frames are the telemetry samples)"
            )
        signals[name] = [_spec(name, t, src) for t in terms]
    defaults = dict(DEFAULT_FALLBACKS)
    dd = d.get("defaults", {})
    if isinstance(dd, dict) and "mass_kg" in dd:
        raise ProfileError(
            f"{src}: defaults.mass_kg: a profile describes a log's format, not a car: the mass comes from the log's column, --mass or the model's vehicle (--vehicle)"
        )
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


def profile_path(name_or_path: str | os.PathLike) -> Path:
    """The file a profile name or path refers to (a path first, then a bundled name); raises :class:`~gbe_filters.errors.ProfileError`."""
    return find_profile(os.fspath(name_or_path), BUNDLED_PROFILES)


def load_profile(name_or_path: str | os.PathLike) -> CanProfile:
    """Load a profile by bundled name or by path; raises :class:`~gbe_filters.errors.ProfileError`."""
    s = os.fspath(name_or_path)
    path = find_profile(s, BUNDLED_PROFILES)
    profile = parse_profile(read_profile_text(path, s), s, path.parent)
    logger.debug("loaded signal profile %s from %s", profile.name, path)
    return profile


_DBC_CACHE: dict[tuple[str, str], Database] = {}
"""Parsed databases by (real path, SHA-256 of the bytes read): read-only once parsed (the decoder
only looks messages up), so a fleet's thousands of pipelines parse each DBC once (6 ms each)."""
_DBC_CACHE_SIZE = 16


def load_dbcs(paths: Sequence[str | os.PathLike]) -> list[tuple[str, Database]]:
    """Load DBC (or other cantools) databases, ``strict=False``; raises :class:`~gbe_filters.errors.DbcError`."""
    import cantools

    out: list[tuple[str, Database]] = []
    for p in paths:
        s = os.fspath(p)
        if not os.path.isfile(s):
            raise DbcError(f"{s}: no such DBC file" if not os.path.exists(s) else f"{s}: not a file")
        from gbe_filters.files.fileio import read_limited

        data = read_limited(s, "DBC", DbcError)  # a regular file of bounded size, before cantools reads it
        key = (os.path.realpath(s), hashlib.sha256(data).hexdigest())
        if key in _DBC_CACHE:  # the same file with the same bytes (a fleet builds a pipeline per vehicle)
            out.append((s, _DBC_CACHE[key]))
            continue
        try:
            db = cantools.database.load_file(s, strict=False)
        except Exception as exc:  # cantools raises many types (ParseError, KeyError, UnicodeDecodeError ...)
            why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise DbcError(f"{s}: cannot read DBC ({why[:200]})") from None
        if not getattr(db, "messages", None):
            raise DbcError(f"{s}: no CAN messages in this database")
        db = cast("Database", db)  # it has messages: a CAN database, not a diagnostics one
        logger.debug("loaded DBC %s (%d messages)", s, len(db.messages))
        if len(_DBC_CACHE) >= _DBC_CACHE_SIZE:
            _DBC_CACHE.pop(next(iter(_DBC_CACHE)))
        _DBC_CACHE[key] = db
        out.append((s, db))
    return out


@dataclass(frozen=True)
class BoundSignal:
    """A profile signal resolved to a DBC message and signal object."""

    spec: SignalSpec
    dbc: str
    message: Message  # cantools Message
    signal: Signal  # cantools Signal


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


def bind_profile(profile: CanProfile, dbcs: Sequence[tuple[str, Database]]) -> dict[str, list[BoundSignal]]:
    """Resolve every profile signal in the DBCs; raises :class:`~gbe_filters.errors.ProfileError` if one is missing or ambiguous."""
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
                raise ProfileError(
                    f"profile {profile.name}: signal {spec.signal!r} ({fname}){extra} is in none of the DBCs ({names})"
                )
            ids = {(h.message.frame_id, h.message.name) for h in hits}
            if len(ids) > 1:
                where = ", ".join(f"{n} (0x{i:X})" for i, n in sorted(ids))
                raise ProfileError(
                    f"profile {profile.name}: signal {spec.signal!r} ({fname}) is in several messages: {where}; set message = ..."
                )
            bound.append(hits[0])
        out[fname] = bound
    return out


def resolve_dbc_paths(profile: CanProfile, dbc_args: Sequence[str | os.PathLike] | None) -> list[str]:
    """DBCs to use: the ones given, else the profile's defaults."""
    if dbc_args:
        return [os.fspath(p) for p in dbc_args]
    if not profile.dbc:
        hint = f" ({profile.dbc_hint})" if profile.dbc_hint else ""
        raise ProfileError(f"profile {profile.name} ships no DBC: give the DBC file(s){hint}")
    return [os.fspath(p) for p in profile.dbc]
