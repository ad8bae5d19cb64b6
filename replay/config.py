"""Typed configuration of the replay / streaming pipeline: frames -> telemetry -> segments -> estimator.

One dataclass per stage, each usable directly from Python and built by the
command line from its options (:mod:`gbe_filters.replay.pipeline_args`):

* :class:`~gbe_filters.drivers.can_decode.DecoderConfig` -- profile, DBCs (decoder);
* :class:`~gbe_filters.drivers.segmenter.SegmenterConfig` -- segment length, steadiness, gaps;
* :class:`~gbe_filters.filters.online.OnlineConfig` -- estimator kind and settings;
* :class:`ReplayConfig` -- the three above, the model file and the chunk size.

Example::

    from gbe_filters.drivers.can_decode import DecoderConfig
    from gbe_filters.filters.online import OnlineConfig
    from gbe_filters.replay import ReplayConfig, replay_logs

    cfg = ReplayConfig(decoder=DecoderConfig(profile="gbe-sim"), online=OnlineConfig(estimator="kf-rw"))
    result = replay_logs(["drive.log.gz"], cfg)
"""

from __future__ import annotations

import functools
import logging
import os
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from gbe_filters.checks import optional_number
from gbe_filters.drivers.can_decode import DecoderConfig
from gbe_filters.drivers.segmenter import SegmenterConfig
from gbe_filters.errors import InputError
from gbe_filters.filters.online import OnlineConfig

logger = logging.getLogger(__name__)

DEFAULT_CHUNK_BYTES = 1 << 20
"""Decompressed bytes of log per chunk (results do not depend on it)."""


@dataclass(frozen=True, kw_only=True)
class ReplayConfig:
    """Everything that shapes a replay's or a stream's results.

    Attributes
    ----------
    decoder : DecoderConfig
        Its ``profile`` is a CAN signal profile or a CSV profile
        (:mod:`gbe_filters.drivers.csv_profile`: time-series logs such as
        LeafSpy's); a CSV profile needs no DBC.
    segmenter : SegmenterConfig
    online : OnlineConfig
    model : model file (JSON); None: ``vehicle``'s model, else the model shipped with the package.
    vehicle : a vehicle preset name, vehicle file or ``fastsim:NAME``; without ``model`` its model is
        fitted on first use (``gbe fit --vehicle`` defaults, a few seconds); with ``model`` the model's
        vehicle must be this one.
    mass_kg : vehicle mass when the log has none (default: the model's vehicle's driving mass).
    max_gap_s : time-gap limit of the segmenter; None: the CSV profile's, else the segmenter's.
    chunk_bytes : bytes of log per chunk (performance only).
    """

    decoder: DecoderConfig = field(default_factory=DecoderConfig)
    segmenter: SegmenterConfig = field(default_factory=SegmenterConfig)
    online: OnlineConfig = field(default_factory=OnlineConfig)
    model: str | os.PathLike | None = None
    vehicle: str | os.PathLike | None = None
    mass_kg: float | None = None
    max_gap_s: float | None = None
    chunk_bytes: int = DEFAULT_CHUNK_BYTES

    def __post_init__(self) -> None:
        for name, typ in (
            ("decoder", DecoderConfig),
            ("segmenter", SegmenterConfig),
            ("online", OnlineConfig),
        ):
            if not isinstance(getattr(self, name), typ):
                raise InputError(
                    f"ReplayConfig.{name} must be a {typ.__name__}, got {type(getattr(self, name)).__name__}"
                )
        if not (isinstance(self.chunk_bytes, int) and self.chunk_bytes >= 1024):
            raise InputError(f"chunk_bytes must be an integer >= 1024, got {self.chunk_bytes!r}")
        optional_number(self.mass_kg, "mass_kg", lo=50.0, hi=100_000.0)
        optional_number(self.max_gap_s, "max_gap_s", lo=1e-3, hi=3600.0)

    def load_model(self) -> Any:
        """The model: :attr:`model`, else :attr:`vehicle`'s fitted model, else the bundled default."""
        return self.load_model_and_state()[0]

    def load_model_and_state(self) -> tuple[Any, dict | None]:
        """:meth:`load_model`, and the online state the model file carries (``gbe replay --save-model``) or None."""
        from gbe_filters.model.greybox import GreyBoxModel
        from gbe_filters.model.modelfile import read_model_and_state

        if self.model is not None:
            fields, state = read_model_and_state(self.model)
            model = GreyBoxModel(**fields)
            if self.vehicle is not None:
                check_model_vehicle(model, os.fspath(self.vehicle), self.model)
            return model, state
        if self.vehicle is not None:
            return fitted_vehicle_model(os.fspath(self.vehicle)), None
        return GreyBoxModel.default(), None

    def settings(self) -> dict[str, Any]:
        """The settings a checkpoint must agree with to be resumed (absolute paths, plain values)."""
        return {
            "decoder": self.decoder.settings(),
            "segmenter": asdict(self.segmenter),
            "online": self.online.to_dict(),
            "model": None if self.model is None else os.path.abspath(self.model),
            "vehicle": None if self.vehicle is None else _vehicle_key(self.vehicle),
            "mass_kg": self.mass_kg,
            "max_gap_s": self.max_gap_s,
        }


def _vehicle_key(vehicle: str | os.PathLike) -> str:
    s = os.fspath(vehicle)
    return os.path.abspath(s) if os.path.exists(s) else s


def check_model_vehicle(model: Any, vehicle: str, model_path: str | os.PathLike) -> None:
    """Refuse (InputError) a model that is not of ``vehicle`` (``--vehicle`` with ``--model``): another name,
    or the same name describing another car (:meth:`~gbe_filters.model.vehicle.Vehicle.differences`: an
    edited vehicle file, a preset of another version), named field by field."""
    want = vehicle_model_spec(vehicle)
    got = model.vehicle
    if got.name != want.name:
        raise InputError(f"--model {os.fspath(model_path)} is of vehicle {got.name!r}, not {want.name!r}")
    diff = want.differences(got, identified=vehicle.startswith("fastsim:"))
    if diff:
        shown = ", ".join(
            f"{k} {getattr(got, k, '?')!r} in the model, {getattr(want, k, '?')!r} in {vehicle}"
            for k in diff[:3]
        )
        raise InputError(
            f"--model {os.fspath(model_path)} is of another {want.name!r} than --vehicle {vehicle}: {shown}"
            + (f" (and {len(diff) - 3} more)" if len(diff) > 3 else "")
        )


def vehicle_model_spec(vehicle: str | os.PathLike) -> Any:
    """The :class:`~gbe_filters.model.vehicle.Vehicle` of a preset name, vehicle file or ``fastsim:NAME``."""
    from gbe_filters.model.vehicle_file import resolve_vehicle

    return resolve_vehicle(os.fspath(vehicle))


FIT_CACHE_FORMAT = "gbe-fit-1"


def _fit_cache_entry(cfg: Any) -> Any:
    """The cache file of a fit (None: cache off): keyed by every training setting, the vehicle's
    whole description, FASTSim's version for its plant and the source of the fitting code."""
    from gbe_filters.files.cache import cache_dir, cache_key

    d = cache_dir("fits")
    if d is None:
        return None
    extra = ""
    if cfg.plant == "fastsim":
        from importlib.metadata import PackageNotFoundError, version

        try:
            extra = version("fastsim")
        except PackageNotFoundError:
            extra = "none"
    key = cache_key(FIT_CACHE_FORMAT, repr(cfg), extra, modules=("gbe_filters", "gbe_filters.drivers"))
    return d / f"{key}.json"


@functools.lru_cache(maxsize=8)
def fitted_vehicle_model(vehicle: str, use_cache: bool = True) -> Any:
    """The grey-box model of a vehicle with ``gbe fit --vehicle`` defaults (deterministic).

    Fitted once per process, and kept in the user's cache (:mod:`gbe_filters.files.cache`) so that the
    next process loads it in milliseconds; the key changes with the vehicle's description, the training
    settings and the fitting code, so an edited vehicle file or a new version refits.
    """
    import time

    from gbe_filters.fit.training import DEFAULT_SIZES, TrainingConfig, fit_model
    from gbe_filters.model.greybox import GreyBoxModel

    veh = vehicle_model_spec(vehicle)
    t0 = time.perf_counter()
    plant: Literal["physics", "fastsim"] = "fastsim" if vehicle.startswith("fastsim:") else "physics"
    n_sets, n_points = DEFAULT_SIZES[plant]  # gbe fit's (a FASTSim cruise takes ~35 ms)
    cfg = TrainingConfig(vehicle=veh, plant=plant, n_sets=n_sets, n_points=n_points)
    entry = _fit_cache_entry(cfg) if use_cache else None
    if entry is not None and entry.is_file():
        try:
            model = GreyBoxModel.load(entry)
        except Exception as exc:  # a damaged entry: fit again and replace it
            logger.debug("fit cache entry %s not usable (%s): refitting", entry, exc)
        else:
            logger.info("model of vehicle %s from the cache (%.2f s)", veh.name, time.perf_counter() - t0)
            return model
    model = fit_model(cfg)
    logger.info(
        "fitted the model of vehicle %s (%d sets, %.1f s)", veh.name, cfg.n_sets, time.perf_counter() - t0
    )
    if entry is not None:
        try:
            model.save(entry)
        except Exception as exc:  # a full disk must not fail the command: the model is fitted
            logger.debug("could not write fit cache entry %s (%s)", entry, exc)
    return model
