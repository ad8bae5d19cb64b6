"""Model file: JSON with a schema version, sub-parameters by name and covariances.

Layout (schema 5)::

    {
      "format": "gbe-filters/greybox-model",
      "schema_version": 5,
      "param_names": ["b_m1_1", ...],
      "unit_distance_m": 500.0,
      "wind_switch_ms": -10.0,
      "hysteresis_ms": [-12.0, -10.0],
      "tail_basis": "cubic",
      "regimes": {"main": {"theta": {name: value}, "cov": [[...]]}, "tail": {...}},
      "vehicle": {...},                  # gbe_filters.model.vehicle.Vehicle.to_dict()
      "ranges": {"temperature_c": [lo, hi], "mass_kg": [...], "grade_deg": [...],
                 "wind_ms": [...], "speed_ms": [...]},
      "plant": "physics",                # or "fastsim"
      "link": {"kinetic_scale": 1.1, "regen_scale": 0.9, "base_w": 300.0},   # optional: learnt online
      "metadata": {...}
    }

Floats are written with ``repr`` precision, so save/load round-trips exactly.

Schema policy (see ``CHANGELOG.md``): every field that changes what a model
predicts bumps the version; every older version stays readable (the tests
load a golden file of each, ``tests/data/model_schema<N>.json``); a key this
version does not know -- at the top level, in a regime or in ``link`` -- is
refused with a one-line :class:`~gbe_filters.errors.ModelFileError` naming it (``metadata`` is
free-form).  The versions:

- **1** (0.1.0): the paper vehicle's model: ``param_names``,
  ``unit_distance_m``, ``wind_switch_ms``, ``hysteresis_ms``, ``tail_basis``,
  ``regimes``, ``metadata``.  Loads as a model of the paper vehicle.
- **2**: + ``vehicle``, ``ranges`` (the model's validity), ``plant``.  A
  schema-2 file may carry ``link`` (written before schema 3 named it) and it
  is read as schema 3 reads it.
- **3**: + ``link`` (optional: corrections of the trace-integrated regressor
  learnt online; absent = no correction).  A reader of schema 2 ignored it
  silently, so files that carry it say 3.
- **4**: optional ``online_state``: the complete state of the online model that learnt it
  (``gbe replay --save-model``), with which ``gbe replay --model`` continues exactly where the
  replay that saved it stopped.  The vehicle may carry a device law and a cabin warm-up
  (``vehicle.device``, ``vehicle.warmup``; :mod:`gbe_filters.model.device`):
  the HVAC power beside the sub-parameters, which then carry no HVAC; and a
  regeneration limit that tapers with the state of charge
  (``vehicle.regen_soc_taper_pct``, ``vehicle.regen_soc_taper_fraction``).  A
  file of an older schema with any of them is refused
  (:data:`SCHEMA_4_VEHICLE_KEYS`).
- **5**: the vehicle may carry ``air_density_law`` (``"ideal-gas"``: the aerodynamic sub-parameters
  hold the drag at 15 C and their columns scale with the air's density,
  :data:`~gbe_filters.model.parameters.AIR_COLUMNS`; absent = ``"constant"``, as before).  An older file carrying it is refused
  (:data:`SCHEMA_5_VEHICLE_KEYS`).
"""

from __future__ import annotations

import json
import logging
import math
import os
from importlib import resources
from typing import TYPE_CHECKING, Any

import numpy as np

from gbe_filters.errors import InputError, ModelFileError, VehicleError
from gbe_filters.model.parameters import DEFAULT_LINK, N_PARAMS, PARAM_NAMES, REGIMES, TAIL_BASES, check_link
from gbe_filters.model.physics import UNIT_DISTANCE_M
from gbe_filters.model.vehicle import PAPER, PLANTS, RANGE_KEYS, Vehicle

if TYPE_CHECKING:  # pragma: no cover - the model module imports this one, not the other way round
    from gbe_filters.model.greybox import GreyBoxModel

logger = logging.getLogger(__name__)

FORMAT = "gbe-filters/greybox-model"
SCHEMA_VERSION = 5
READABLE_VERSIONS = (1, 2, 3, 4, 5)

_KEYS_V1 = frozenset(
    {
        "format",
        "schema_version",
        "param_names",
        "unit_distance_m",
        "wind_switch_ms",
        "hysteresis_ms",
        "tail_basis",
        "regimes",
        "metadata",
    }
)
KNOWN_KEYS: dict[int, frozenset[str]] = {
    1: _KEYS_V1,
    2: _KEYS_V1 | {"vehicle", "ranges", "plant", "link"},
    3: _KEYS_V1 | {"vehicle", "ranges", "plant", "link"},
    4: _KEYS_V1 | {"vehicle", "ranges", "plant", "link", "online_state"},
    5: _KEYS_V1 | {"vehicle", "ranges", "plant", "link", "online_state"},
}
"""The top-level keys each schema version has (anything else is refused)."""
DEFAULT_MODEL_RESOURCE = "default_model.json"
SCHEMA_4_VEHICLE_KEYS = frozenset({"device", "warmup", "regen_soc_taper_pct", "regen_soc_taper_fraction"})
"""Vehicle fields that schema 4 added: each changes predictions, so an older file carrying one is refused."""
SCHEMA_5_VEHICLE_KEYS = frozenset({"air_density_law"})
"""Vehicle fields that schema 5 added (refused in an older file, as :data:`SCHEMA_4_VEHICLE_KEYS`)."""

MAX_ABS_VALUE = 1e15
"""Largest magnitude of a theta or covariance entry on load (the trained model's are below 3e7).

Values beyond it cannot come from a fit and would overflow the energy
predictions (squared speeds times theta) into inf; such files are refused.
"""


def model_to_dict(model: GreyBoxModel) -> dict:
    """Serialisable dict of a model (see module docstring)."""
    return {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "param_names": list(PARAM_NAMES),
        "unit_distance_m": model.unit_distance_m,
        "wind_switch_ms": model.wind_switch_ms,
        "hysteresis_ms": list(model.hysteresis_ms),
        "tail_basis": model.tail_basis,
        "regimes": {
            r: {
                "theta": {n: float(x) for n, x in zip(PARAM_NAMES, model.theta[r])},
                "cov": [[float(x) for x in row] for row in model.cov[r]],
            }
            for r in REGIMES
        },
        "vehicle": model.vehicle.to_dict(),
        "ranges": {k: [float(lo), float(hi)] for k, (lo, hi) in model.ranges.items()},
        "plant": model.plant,
        **({"link": dict(model.link)} if model.link != DEFAULT_LINK else {}),
        "metadata": model.metadata,
    }


def _fail(src: str, why: str) -> ModelFileError:
    return ModelFileError(f"{src}: not a valid gbe-filters model file ({why})")


def model_fields(d: object, src: str = "model") -> dict[str, Any]:
    """The checked fields of a parsed model file: the keyword arguments of :class:`~gbe_filters.model.greybox.GreyBoxModel`.

    ``GreyBoxModel.from_dict(d)`` builds the model from them. Raises :class:`~gbe_filters.errors.ModelFileError`.
    """
    if not isinstance(d, dict):
        raise _fail(src, "top level is not a JSON object")
    if d.get("format") != FORMAT:
        raise _fail(src, f"format is {d.get('format')!r}, expected {FORMAT!r}")
    ver = d.get("schema_version")
    if isinstance(ver, bool) or ver not in READABLE_VERSIONS:
        raise ModelFileError(
            f"{src}: unknown model schema version {ver!r} (this version reads {', '.join(map(str, READABLE_VERSIONS))})"
        )
    unknown = sorted(set(d) - KNOWN_KEYS[ver])
    if unknown:
        raise _fail(
            src,
            f"unknown key {unknown[0]!r} for schema {ver}"
            + (f" (and {len(unknown) - 1} more)" if len(unknown) > 1 else ""),
        )
    if d.get("param_names") != list(PARAM_NAMES):
        raise _fail(src, "param_names do not match the 21 sub-parameters of Table III")
    regimes = d.get("regimes")
    if not isinstance(regimes, dict) or set(regimes) != set(REGIMES):
        raise _fail(src, f"regimes must be exactly {list(REGIMES)}")
    theta, cov = {}, {}
    for r in REGIMES:
        block = regimes[r]
        if not isinstance(block, dict) or not isinstance(block.get("theta"), dict):
            raise _fail(src, f"regime {r!r} has no theta object")
        if set(block) - {"theta", "cov"}:
            raise _fail(src, f"regime {r!r}: unknown key {sorted(set(block) - {'theta', 'cov'})[0]!r}")
        th = block["theta"]
        if set(th) != set(PARAM_NAMES):
            raise _fail(src, f"regime {r!r}: theta names do not match Table III")
        try:
            theta[r] = np.array([_number(th[n]) for n in PARAM_NAMES])
            c = np.array(block.get("cov"), dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise _fail(src, f"regime {r!r}: non-numeric theta or cov") from None
        if c.shape != (N_PARAMS, N_PARAMS):
            raise _fail(src, f"regime {r!r}: cov must be {N_PARAMS}x{N_PARAMS}, got shape {c.shape}")
        if not (np.all(np.isfinite(theta[r])) and np.all(np.isfinite(c))):
            raise _fail(src, f"regime {r!r}: NaN or inf in theta or cov")
        if max(np.abs(theta[r]).max(), np.abs(c).max()) > MAX_ABS_VALUE:
            raise _fail(src, f"regime {r!r}: theta or cov beyond +-{MAX_ABS_VALUE:g}")
        if not np.allclose(c, c.T, rtol=1e-10, atol=0.0):
            raise _fail(src, f"regime {r!r}: cov is not symmetric")
        why = covariance_problem(c)
        if why is not None:
            raise _fail(src, f"regime {r!r}: cov {why}")
        cov[r] = c
    try:
        ud = _number(d.get("unit_distance_m", UNIT_DISTANCE_M))
        sw = _number(d.get("wind_switch_ms", -10.0))
        hy = tuple(_number(x) for x in d.get("hysteresis_ms", (-12.0, -10.0)))
    except (TypeError, ValueError, OverflowError):
        raise _fail(src, "unit_distance_m, wind_switch_ms or hysteresis_ms is not numeric") from None
    if not (math.isfinite(ud) and 1.0 <= ud <= 1e5) or len(hy) != 2:
        raise _fail(src, "unit_distance_m must be in [1, 1e5] m and hysteresis_ms a pair")
    if not all(math.isfinite(x) and abs(x) <= 100.0 for x in (sw, *hy)):
        raise _fail(src, "wind_switch_ms and hysteresis_ms must be finite wind speeds within +-100 m/s")
    tb = d.get("tail_basis", "cubic")
    if tb not in TAIL_BASES:
        raise _fail(src, f"tail_basis must be one of {list(TAIL_BASES)}, got {tb!r}")
    meta = d.get("metadata", {})
    if not isinstance(meta, dict):
        raise _fail(src, "metadata is not an object")
    if not isinstance(meta.get("config", {}), dict):
        raise _fail(src, "metadata.config is not an object")
    veh_d = d.get("vehicle")
    if ver < 4 and isinstance(veh_d, dict) and (SCHEMA_4_VEHICLE_KEYS & set(veh_d)):
        key = sorted(SCHEMA_4_VEHICLE_KEYS & set(veh_d))[0]
        raise _fail(src, f"vehicle.{key} needs schema 4 (the file says {ver})")
    if ver < 5 and isinstance(veh_d, dict) and (SCHEMA_5_VEHICLE_KEYS & set(veh_d)):
        key = sorted(SCHEMA_5_VEHICLE_KEYS & set(veh_d))[0]
        raise _fail(src, f"vehicle.{key} needs schema 5 (the file says {ver})")
    vehicle, ranges, plant = _vehicle_block(d, src) if ver >= 2 else (PAPER, PAPER.ranges, "physics")
    try:
        links = check_link(d.get("link"))
    except InputError as exc:
        raise _fail(src, str(exc)) from None
    return {
        "theta": theta,
        "cov": cov,
        "unit_distance_m": ud,
        "wind_switch_ms": sw,
        "hysteresis_ms": hy,
        "metadata": meta,
        "tail_basis": tb,
        "vehicle": vehicle,
        "ranges": ranges,
        "plant": plant,
        "link": links,
    }


def _vehicle_block(d: dict, src: str) -> tuple[Vehicle, dict[str, tuple[float, float]], str]:
    """Schema 2: the vehicle, its ranges and the plant of a model file."""
    try:
        vehicle = Vehicle.from_dict(d.get("vehicle"))
    except (VehicleError, TypeError) as exc:
        raise _fail(src, f"vehicle: {exc}") from None
    rg = d.get("ranges")
    if not isinstance(rg, dict) or set(rg) != set(RANGE_KEYS):
        raise _fail(src, f"ranges must name exactly {', '.join(RANGE_KEYS)}")
    ranges: dict[str, tuple[float, float]] = {}
    for k in RANGE_KEYS:
        pair = rg[k]
        try:  # a list of two numbers: a string "56" is not the pair [5, 6]
            if not isinstance(pair, list) or len(pair) != 2:
                raise TypeError(k)
            lo, hi = (_number(x) for x in pair)
        except (TypeError, ValueError, OverflowError):
            raise _fail(src, f"ranges.{k} is not a pair of numbers") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise _fail(src, f"ranges.{k} must be finite with low < high")
        ranges[k] = (lo, hi)
    plant = d.get("plant")
    if plant not in PLANTS:
        raise _fail(src, f"plant must be one of {list(PLANTS)}, got {plant!r}")
    return vehicle, ranges, plant


MIN_CORRELATION_EIGENVALUE = 1e-12
"""Smallest eigenvalue a covariance's correlation matrix (over the sub-parameters with a variance) may
have on load; the trained and learnt models' are above 1e-7, a rank-deficient one is ~1e-16."""


def covariance_problem(c: np.ndarray) -> str | None:
    """What makes ``c`` (symmetric, finite) unusable as a covariance, or None.

    A negative variance, no variance at all, a sub-parameter of zero variance with non-zero
    covariances, or a matrix that is not positive definite over the sub-parameters that have a
    variance (its correlation matrix's smallest eigenvalue below :data:`MIN_CORRELATION_EIGENVALUE`,
    e.g. rank 1).  A zero row and column (a fixed sub-parameter) is allowed.
    """
    var = np.diag(c)
    if np.any(var < 0.0):
        return "has a negative variance"
    free = var > 0.0
    if not free.any():
        return "is zero"
    if np.any(c[~free] != 0.0):
        return "has covariances of a sub-parameter with zero variance"
    s = np.sqrt(var[free])
    low = float(np.linalg.eigvalsh(c[np.ix_(free, free)] / np.outer(s, s)).min())
    if not low > MIN_CORRELATION_EIGENVALUE:
        return f"is not positive definite (smallest correlation eigenvalue {low:.2g})"
    return None


def _number(x: object) -> float:
    """A JSON number as float (bools and strings refused; a huge integer raises OverflowError)."""
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise TypeError(f"not a number: {type(x).__name__}")
    return float(x)


def save_model(model: GreyBoxModel, path: str | os.PathLike, online_state: dict | None = None) -> None:
    """Write atomically (:func:`~gbe_filters.files.atomic.write_atomic`) so a crash never leaves half a file.

    ``online_state``: an online model's complete state
    (:meth:`~gbe_filters.filters.online.OnlineModel.state_dict`), kept beside the learnt model so that a
    replay given this file continues it exactly (:func:`read_model_and_state`).
    """
    from gbe_filters.files.atomic import write_atomic

    d = model_to_dict(model)
    bad = sum(
        int(np.count_nonzero(~np.isfinite(np.asarray(a, dtype=float))))
        for r in REGIMES
        for a in (model.theta[r], model.cov[r])
    )
    if bad:  # a file no reader would take (and a NaN is not JSON): nothing is written
        raise ModelFileError(f"{path}: not written: the model has {bad} non-finite numbers (NaN or inf)")
    if online_state is not None:
        d["online_state"] = online_state
    try:
        text = json.dumps(d, indent=1)
    except (TypeError, ValueError) as exc:  # an online state (or metadata) JSON cannot hold: nothing written
        raise ModelFileError(f"{path}: not written: {exc}") from None
    write_atomic(path, text, compress=False)
    logger.info("wrote model file %s", path)


def read_model_and_state(path: str | os.PathLike) -> tuple[dict[str, Any], dict | None]:
    """The checked fields (:func:`model_fields`) of a model file and the online state it carries (or None), read once.

    The state is what ``gbe replay --save-model`` kept beside the learnt model; it is checked where it is
    restored (:meth:`~gbe_filters.filters.online.OnlineModel.from_state_dict`).
    """
    from gbe_filters.files.fileio import read_limited

    src = str(path)
    d = _decode(read_limited(path, "model file", ModelFileError), src)
    fields = model_fields(d, src)
    state = d.get("online_state")
    if state is not None and not isinstance(state, dict):
        raise _fail(src, "online_state is not an object")
    return fields, state


def read_model_file(path: str | os.PathLike) -> dict[str, Any]:
    """The checked fields (:func:`model_fields`) of a model file written by :func:`save_model` or ``gbe fit``."""
    from gbe_filters.files.fileio import read_limited

    if not isinstance(path, (str, bytes, os.PathLike)):
        raise ModelFileError(f"a model file is named by a path, got {type(path).__name__}")
    src = str(path)
    return parse_model_file(read_limited(path, "model file", ModelFileError), src)


def parse_model_file(raw: bytes, src: str) -> dict[str, Any]:
    """The checked fields of a model file's bytes (``src`` names it in errors)."""
    return model_fields(_decode(raw, src), src)


def _decode(raw: bytes, src: str) -> Any:
    """A model file's bytes as JSON (``src`` names it in errors)."""
    try:
        return json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise _fail(src, "not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise _fail(src, f"JSON error at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise _fail(src, "JSON nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise _fail(src, f"unreadable number ({str(exc)[:100]})") from None


def read_default_model() -> dict[str, Any]:
    """The checked fields of the model shipped as package data (made by ``gbe fit`` with its defaults)."""
    res = resources.files("gbe_filters.data").joinpath(DEFAULT_MODEL_RESOURCE)
    return parse_model_file(res.read_bytes(), f"<package>/{DEFAULT_MODEL_RESOURCE}")
