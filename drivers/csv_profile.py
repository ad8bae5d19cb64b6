"""CSV signal profiles: which columns of a time-series log carry the telemetry fields.

A CSV profile is a TOML file like a CAN profile (:mod:`.can_profile`), with a
``[columns]`` table where a CAN profile has ``[signals]``::

    name = "leafspy"
    description = "LeafSpy Pro CSV log (Nissan Leaf)"

    [csv]
    delimiter = ","
    encoding = "latin-1"          # any ASCII-compatible codec
    header = "auto"               # "auto" (a first line naming the columns is the header), "yes", "no"
    fields = [155, 158, 159]      # accepted field counts of a file without header (default: its first row's)
    extra_fields = 1              # rows may carry this many unnamed fields after the last named one
    skip_lines = 0                # lines before the header (titles ...)
    comment = ""                  # lines starting with this are skipped (not counted)

    [segmenter]
    max_gap_s = 30.0              # the segmenter's gap limit for this log format

    [columns]
    time        = { column = "epoch time", index = 134, unit = "s" }
    speed       = { column = "Speed", index = 4, unit = "km/h", valid = [-20, 200] }
    voltage     = { column = "Pack Volts", index = 8, unit = "V", valid = [200, 450] }
    current     = { column = "Pack Amps", index = 9, unit = "A", discharge = "positive" }
    temperature = { column = "Ambient", index = 130, unit = "degF", valid = [-40, 140] }
    hvac_power  = [ { column = "Est Pwr A/C(50w)", index = 139, unit = "W", scale = 50 },
                    { column = "Est Pwr Htr(250w)", index = 140, unit = "W", scale = 250 } ]
    aux_power   = { column = "Aux Pwr(100w)", index = 136, unit = "W", scale = 100 }
    soc         = { column = "SOC", index = 6, unit = "%", scale = 1e-4, valid = [0, 1000000] }
    elevation   = { column = "Elv", index = 3, unit = "m", valid = [1, 9000] }

    [grade]                       # grade from the elevation column (see drivers/elevation.py)
    window_m = 300.0              # or from acceleration = { column = ..., unit = "m/s^2" }: window_s

    [defaults]                    # fields the log does not have (not the mass: a profile is not a car)
    wind_ms = 0.0

Fields: ``time``, ``speed``, ``temperature`` and either ``power`` or both
``voltage`` and ``current`` are required; ``hvac_power``, ``aux_power``,
``soc`` (the battery's state of charge, unit ``%`` or ``fraction``, kept in percent; it tapers
the regeneration limit of a vehicle that has a taper, :mod:`gbe_filters.model.regen`),
``cabin_temperature`` (the cabin's air temperature, units as ``temperature``: its value when a trip
starts starts the cabin warm-up of a vehicle with an HVAC law, :mod:`gbe_filters.model.device`),
``grade`` *or* what to derive it from (``elevation``, :mod:`~gbe_filters.drivers.elevation`;
``acceleration``, a longitudinal accelerometer, :mod:`.accel_grade`; with
both, ``[grade] source`` says which is used while a file has it -- a file
without it falls back to the other), ``mass``, ``wind`` are optional.  Per field a
table with

============  ==========================================================================================
``column``    the header name (surrounding blanks ignored), or a list of alternative names
``index``     0-based column number: used when the file has no header (or no ``column`` is given)
``product``   instead of one column: a list of 2-8 columns (names, indices or ``{column, index}``
              tables) whose product is the raw value (the i3's heater voltage x current)
``unit``      with ``scale``, ``sign``, ``valid``, and the sign words ``discharge`` (current, power) and
              ``positive`` (grade, wind): exactly as in CAN profiles (:mod:`.units`); ``valid`` is the
              plausibility range of the raw value (a product's raw value is the product)
``format``    time only: a ``strptime`` format for date-time text (naive times are taken as UTC);
              otherwise time is a number in ``unit`` (relative seconds or Unix epoch seconds alike)
``optional``  in a list (``power``, ``hvac_power``, ``aux_power``: the terms are summed): a term whose
              column a file lacks is left out instead of making the whole field unknown
============  ==========================================================================================

A required field's column missing from a file is a :class:`~gbe_filters.errors.LogError` for that
file; an optional field's makes the field unknown (its default) for that
file.  Errors in the profile itself raise :class:`~gbe_filters.errors.ProfileError`, one line.
Bundled: ``leafspy`` and ``tum-i3`` (by name; any other profile by path).
"""

from __future__ import annotations

import codecs
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TypeGuard, cast

from gbe_filters.checks import number
from gbe_filters.errors import InputError, ProfileError

from .accel_grade import AccelGradeConfig
from .can_profile import BUNDLED_PROFILES as CAN_BUNDLED_PROFILES
from .elevation import GRADE_MODES, GradeConfig
from .profile_file import field_table, find_profile, parse_toml, read_profile_text
from .segmenter import SegmenterConfig
from .units import CONVERSION_KEYS, Conversion, parse_conversion

BUNDLED_CSV_PROFILES = ("leafspy", "tum-i3")

REQUIRED = ("time", "speed", "temperature")
POWER_FIELDS = ("power", "voltage", "current")
OPTIONAL = (
    "hvac_power",
    "aux_power",
    "soc",
    "cabin_temperature",
    "elevation",
    "acceleration",
    "grade",
    "mass",
    "wind",
)
FIELDS = REQUIRED + POWER_FIELDS + OPTIONAL
SUMMED = ("power", "hvac_power", "aux_power")
"""Fields that may be a list of terms (summed)."""

CSV_DEFAULTS = {"mass_kg": 1100.0, "wind_ms": 0.0, "grade_deg": 0.0, "hvac_w": math.nan, "aux_w": math.nan}
"""Values of the fields a log does not have (still air, flat road, HVAC/aux unknown).

``mass_kg`` is not a profile's to set (a profile describes a file format, not a
car): the replay sets it with :meth:`CsvProfile.with_defaults` from ``--mass`` or
the model's vehicle (:attr:`~gbe_filters.model.vehicle.Vehicle.driving_mass_kg`)."""

MAX_FACTORS = 8
MAX_INDEX = 1_000_000
_SPEC_KEYS = CONVERSION_KEYS | {"column", "index", "product", "optional", "format"}
_TOP_KEYS = {"name", "description", "csv", "segmenter", "columns", "grade", "defaults"}
_CSV_KEYS = {
    "delimiter",
    "encoding",
    "header",
    "fields",
    "extra_fields",
    "skip_lines",
    "comment",
    "quotechar",
}
_GRADE_KEYS = {"window_m", "mode", "max_step_m", "max_step_grade", "min_span_m", "max_lookahead_s"}
_ACCEL_GRADE_KEYS = {"window_s", "min_span_s", "max_grade_deg"}
GRADE_SOURCES = ("elevation", "acceleration")
_HEADER = {"auto": "auto", "yes": "yes", "no": "no", True: "yes", False: "no"}


@dataclass(frozen=True)
class ColumnRef:
    """One column: alternative header names and/or a 0-based index."""

    names: tuple[str, ...] = ()
    index: int | None = None

    def describe(self) -> str:
        if self.names:
            return " or ".join(repr(n) for n in self.names)
        return f"column #{self.index}"


@dataclass(frozen=True)
class ColumnSpec:
    """A telemetry field's source: one column or a product of columns, and its conversion."""

    field: str
    refs: tuple[ColumnRef, ...]
    conv: Conversion
    optional: bool = False
    time_format: str | None = None
    label: str = ""


@dataclass(frozen=True)
class CsvFormat:
    """How the file is written."""

    delimiter: str = ","
    encoding: str = "utf-8"
    header: str = "auto"
    fields: tuple[int, ...] = ()
    extra_fields: int = 0
    skip_lines: int = 0
    comment: str = ""
    quotechar: str = '"'


@dataclass(frozen=True)
class CsvProfile:
    """A parsed CSV profile (see the module docstring)."""

    name: str
    source: str
    columns: dict[str, tuple[ColumnSpec, ...]]
    format: CsvFormat = field(default_factory=CsvFormat)
    defaults: dict[str, float] = field(default_factory=lambda: dict(CSV_DEFAULTS))
    max_gap_s: float = 5.0
    grade: GradeConfig = field(default_factory=GradeConfig)
    description: str = ""
    grade_source: str | None = None
    accel_grade: AccelGradeConfig = field(default_factory=AccelGradeConfig)

    def segmenter_config(self, **overrides) -> SegmenterConfig:
        """A :class:`~gbe_filters.drivers.segmenter.SegmenterConfig` with this profile's gap limit (``overrides`` win)."""
        return SegmenterConfig(**{"max_gap_s": self.max_gap_s, **overrides})

    def with_defaults(self, **values: float) -> CsvProfile:
        """A copy with some defaults replaced, e.g. ``profile.with_defaults(mass_kg=1600.0)``."""
        d = dict(self.defaults)
        for k, v in values.items():
            d[k] = _default_value(k, v, "defaults")
        return replace(self, defaults=d)


# -- parsing ------------------------------------------------------------------
def _is_int(x: object) -> TypeGuard[int]:
    return isinstance(x, int) and not isinstance(x, bool)


def _ref(x: object, where: str) -> ColumnRef:
    """A column reference: name, list of names, index, or a {column, index} table."""
    if isinstance(x, dict):
        unknown = set(x) - {"column", "index"}
        if unknown:
            raise ProfileError(f"{where}: unknown key(s) {', '.join(sorted(unknown))} in a product column")
        return _ref_parts(x.get("column"), x.get("index"), where)
    if _is_int(x):
        return _ref_parts(None, x, where)
    return _ref_parts(x, None, where)


def _ref_parts(column: object, index: object, where: str) -> ColumnRef:
    names: tuple[str, ...] = ()
    if column is not None:
        alts = column if isinstance(column, list) else [column]
        if not alts or not all(isinstance(a, str) and a.strip() for a in alts):
            raise ProfileError(f"{where}: column must be a non-empty header name or a list of them")
        names = tuple(cast(str, a).strip() for a in alts)  # all str: checked above
    if index is not None and not (_is_int(index) and 0 <= index <= MAX_INDEX):
        raise ProfileError(f"{where}: index must be a whole number 0..{MAX_INDEX} (0 = first column)")
    if not names and index is None:
        raise ProfileError(f'{where}: say which column: column = "Header name" and/or index = N')
    return ColumnRef(names, cast(int | None, index))  # None or an int in range: checked above


def _column_spec(fname: str, d: object, where: str, in_list: bool) -> ColumnSpec:
    if not isinstance(d, dict):
        raise ProfileError(f'{where} must be a table like {{ column = "Name", unit = "..." }}')
    unknown = set(d) - _SPEC_KEYS
    if unknown:
        raise ProfileError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    if "product" in d:
        if "column" in d or "index" in d:
            raise ProfileError(f"{where}: give either product = [...] or column/index, not both")
        fac = d["product"]
        if not isinstance(fac, list) or not 2 <= len(fac) <= MAX_FACTORS:
            raise ProfileError(f"{where}: product must be a list of 2 to {MAX_FACTORS} columns")
        refs = tuple(_ref(x, f"{where}.product[{i}]") for i, x in enumerate(fac))
    else:
        refs = (_ref_parts(d.get("column"), d.get("index"), where),)
    opt = d.get("optional", False)
    if not isinstance(opt, bool):
        raise ProfileError(f"{where}: optional must be true or false")
    if opt and not in_list:
        raise ProfileError(f"{where}: optional applies to a term of a summed list ({', '.join(SUMMED)})")
    fmt = d.get("format")
    if fmt is not None:
        if fname != "time" or not isinstance(fmt, str) or "%" not in fmt:
            raise ProfileError(
                f'{where}: format (a strptime pattern like "%m/%d/%Y %H:%M:%S") applies to time only'
            )
        if "unit" in d or "product" in d:
            raise ProfileError(f"{where}: a time given by format has no unit and no product")
        d = {**d, "unit": "s"}
    conv = parse_conversion(fname, d, where)
    return ColumnSpec(fname, refs, conv, opt, fmt)


def _default_value(k: str, v: object, where: str) -> float:
    if k not in CSV_DEFAULTS:
        raise ProfileError(f"{where}: unknown default {k!r} (defaults: {', '.join(CSV_DEFAULTS)})")
    if k in ("hvac_w", "aux_w") and isinstance(v, float) and math.isnan(v):
        return v  # nan: unknown (the log's column, else nothing)
    must = "a finite number or nan (unknown)" if k in ("hvac_w", "aux_w") else None
    return _number(f"{where}.{k}", v, lo=0.0 if k == "mass_kg" else None, lo_open=True, must=must)


def _number(name: str, v: object, **bounds: Any) -> float:
    """A number of a profile (:func:`gbe_filters.checks.number`), refused as a :class:`ProfileError`."""
    try:
        return number(v, name, **bounds)
    except InputError as exc:
        raise ProfileError(str(exc)) from None


def _table(d: dict, key: str, src: str, allowed: set[str]) -> dict:
    t = d.get(key, {})
    if not isinstance(t, dict):
        raise ProfileError(f"{src}: [{key}] must be a table")
    unknown = set(t) - allowed
    if unknown:
        raise ProfileError(
            f"{src}: unknown key(s) {', '.join(sorted(unknown))} in [{key}] (keys: {', '.join(sorted(allowed))})"
        )
    return t


def _one_char(v: object, what: str, src: str, allow_empty: bool = False) -> str:
    if not isinstance(v, str) or len(v) > 1 or (not v and not allow_empty) or v in "\r\n" and v:
        raise ProfileError(f"{src}: csv.{what} must be one character (got {v!r})")
    return v


def _csv_format(d: dict, src: str) -> CsvFormat:
    t = _table(d, "csv", src, _CSV_KEYS)
    delim = _one_char(t.get("delimiter", ","), "delimiter", src)
    quote = _one_char(t.get("quotechar", '"'), "quotechar", src)
    if quote == delim:
        raise ProfileError(f"{src}: csv.delimiter and csv.quotechar must differ")
    enc = t.get("encoding", "utf-8")
    try:
        ok = isinstance(enc, str) and '\n,;\t"'.encode(codecs.lookup(enc).name) == b'\n,;\t"'
    except (LookupError, UnicodeError):
        ok = False
    if not ok:
        raise ProfileError(
            f"{src}: csv.encoding {enc!r} is not a known ASCII-compatible encoding (e.g. utf-8, latin-1)"
        )
    header = t.get("header", "auto")
    if not isinstance(header, str | bool) or header not in _HEADER:
        raise ProfileError(f'{src}: csv.header must be "auto", "yes" or "no"')
    nf = t.get("fields", [])
    if not isinstance(nf, list) or not all(_is_int(x) and 1 <= x <= MAX_INDEX for x in nf):
        raise ProfileError(f"{src}: csv.fields must be a list of field counts (whole numbers >= 1)")
    extra = t.get("extra_fields", 0)
    if not _is_int(extra) or not 0 <= extra <= 1000:
        raise ProfileError(f"{src}: csv.extra_fields must be a whole number 0..1000")
    skip = t.get("skip_lines", 0)
    if not _is_int(skip) or not 0 <= skip <= MAX_INDEX:
        raise ProfileError(f"{src}: csv.skip_lines must be a whole number >= 0")
    comment = t.get("comment", "")
    if not isinstance(comment, str) or "\n" in comment or "\r" in comment:
        raise ProfileError(f"{src}: csv.comment must be a string on one line")
    return CsvFormat(delim, codecs.lookup(enc).name, _HEADER[header], tuple(nf), extra, skip, comment, quote)


def _grade_config(
    d: dict, src: str, max_gap_s: float, cols: dict
) -> tuple[str | None, GradeConfig, AccelGradeConfig]:
    """The ``[grade]`` table: the grade source (elevation or acceleration column) and each stage's settings."""
    t = _table(d, "grade", src, _GRADE_KEYS | _ACCEL_GRADE_KEYS | {"source"})
    have = [k for k in GRADE_SOURCES if k in cols]
    source = t.get("source")
    if source is None:
        if len(have) > 1:
            raise ProfileError(
                f"{src}: both elevation and acceleration columns: say which gives the grade "
                f'([grade] source = "elevation" or "acceleration")'
            )
        source = have[0] if have else None
    elif source not in GRADE_SOURCES:
        raise ProfileError(f"{src}: grade.source must be one of {', '.join(GRADE_SOURCES)}")
    elif source not in cols:
        raise ProfileError(f"{src}: grade.source is {source!r} but [columns] has no {source} column")
    kw: dict[str, Any] = {}
    akw: dict[str, Any] = {}
    for k, v in t.items():
        if k == "source":
            continue
        if k == "mode":
            if v not in GRADE_MODES:
                raise ProfileError(f"{src}: grade.mode must be one of {', '.join(GRADE_MODES)}")
        (akw if k in _ACCEL_GRADE_KEYS else kw)[k] = v if k == "mode" else _number(f"{src}: grade.{k}", v)
    try:
        return source, GradeConfig(**kw, max_gap_s=max_gap_s), AccelGradeConfig(**akw, max_gap_s=max_gap_s)
    except ValueError as exc:  # InputError: a setting out of range
        raise ProfileError(f"{src}: [grade] {exc}") from None


def parse_csv_profile(text: str, src: str = "profile") -> CsvProfile:
    """Parse CSV-profile TOML text; raises :class:`~gbe_filters.errors.ProfileError`."""
    d = parse_toml(text, src)
    cols = field_table(d, src, _TOP_KEYS, "columns", FIELDS, REQUIRED)
    has_vi = "voltage" in cols or "current" in cols
    if ("power" in cols) == has_vi or (has_vi and not ("voltage" in cols and "current" in cols)):
        raise ProfileError(f"{src}: [columns] needs either power or both voltage and current")
    if "grade" in cols and any(k in cols for k in GRADE_SOURCES):
        raise ProfileError(
            f"{src}: give a grade column or a column to derive it from (elevation, acceleration), not both"
        )
    columns: dict[str, tuple[ColumnSpec, ...]] = {}
    for name in FIELDS:
        if name not in cols:
            continue
        v = cols[name]
        where = f"{src}: columns.{name}"
        if isinstance(v, list):
            if name not in SUMMED:
                raise ProfileError(
                    f"{where} must be one column (only {', '.join(SUMMED)} may be a list, summed)"
                )
            if not v:
                raise ProfileError(f"{where} is an empty list")
            specs = [_column_spec(name, x, f"{where}[{i}]", True) for i, x in enumerate(v)]
            if all(s.optional for s in specs):
                raise ProfileError(f"{where}: at least one term must not be optional")
            columns[name] = tuple(replace(s, label=f"{name}[{i}]") for i, s in enumerate(specs))
        else:
            columns[name] = (replace(_column_spec(name, v, where, False), label=name),)
    gap = _table(d, "segmenter", src, {"max_gap_s"}).get("max_gap_s", 5.0)
    gap = _number(f"{src}: segmenter.max_gap_s", gap, lo=0.0, lo_open=True)
    defaults = dict(CSV_DEFAULTS)
    table = _table(d, "defaults", src, set(CSV_DEFAULTS))
    if "mass_kg" in table:
        raise ProfileError(
            f"{src}: defaults.mass_kg: a profile describes a log's format, not a car: the mass comes from the log's column, --mass or the model's vehicle (--vehicle)"
        )
    for k, v in table.items():
        defaults[k] = _default_value(k, v, f"{src}: defaults")
    for key in ("name", "description"):
        if not isinstance(d.get(key, ""), str):
            raise ProfileError(f"{src}: {key} must be a string")
    source, grade, accel_grade = _grade_config(d, src, float(gap), cols)
    return CsvProfile(
        name=d.get("name") or Path(src).stem,
        source=src,
        columns=columns,
        format=_csv_format(d, src),
        defaults=defaults,
        max_gap_s=float(gap),
        grade=grade,
        description=d.get("description", ""),
        grade_source=source,
        accel_grade=accel_grade,
    )


def load_csv_profile(name_or_path: str | os.PathLike) -> CsvProfile:
    """Load a CSV profile by bundled name (``leafspy``, ``tum-i3``) or by path; raises :class:`~gbe_filters.errors.ProfileError`."""
    s = os.fspath(name_or_path)
    path = find_profile(s, BUNDLED_CSV_PROFILES)
    return parse_csv_profile(read_profile_text(path, s), s)


def profile_kind(name_or_path: str | os.PathLike) -> str:
    """``"csv"`` or ``"can"``: which driver a profile (bundled name or path) is for.

    A bundled name answers directly; a file is a CSV profile if it has a
    ``[columns]`` table and a CAN profile if it has ``[signals]``.  Raises
    :class:`~gbe_filters.errors.ProfileError` (missing file, bad TOML, neither or both tables).
    """
    s = os.fspath(name_or_path)
    if not Path(s).exists():
        if s in BUNDLED_CSV_PROFILES:
            return "csv"
        if s in CAN_BUNDLED_PROFILES:
            return "can"
    path = find_profile(s, BUNDLED_CSV_PROFILES + CAN_BUNDLED_PROFILES)
    d = parse_toml(read_profile_text(path, s), s)
    has_cols, has_sigs = isinstance(d.get("columns"), dict), isinstance(d.get("signals"), dict)
    if has_cols == has_sigs:
        raise ProfileError(
            f"{s}: a profile has either a [columns] table (CSV logs) or a [signals] table (CAN), "
            + ("not both" if has_cols else "found neither")
        )
    return "csv" if has_cols else "can"
