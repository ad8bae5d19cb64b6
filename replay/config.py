"""Typed configuration of the replay / streaming pipeline: frames -> telemetry -> segments -> estimator.

One dataclass per stage, each usable directly from Python and built by the
command line from its options (:mod:`gbe_filters.replay.pipeline_args`):

* :class:`~gbe_filters.drivers.can_decode.DecoderConfig` -- profile, DBCs (decoder);
* :class:`~gbe_filters.drivers.segmenter.SegmenterConfig` -- segment length, steadiness, gaps;
* :class:`~gbe_filters.online.OnlineConfig` -- estimator kind and settings;
* :class:`ReplayConfig` -- the three above, the model file and the chunk size.

Example::

    from gbe_filters.drivers.can_decode import DecoderConfig
    from gbe_filters.online import OnlineConfig
    from gbe_filters.replay import ReplayConfig, replay_logs

    cfg = ReplayConfig(decoder=DecoderConfig(profile="gbe-sim"), online=OnlineConfig(estimator="kf-rw"))
    result = replay_logs(["drive.log.gz"], cfg)
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from typing import Any

from gbe_filters.drivers.can_decode import DecoderConfig
from gbe_filters.drivers.segmenter import SegmenterConfig
from gbe_filters.errors import InputError
from gbe_filters.online import OnlineConfig

DEFAULT_CHUNK_BYTES = 1 << 20
"""Decompressed bytes of log per chunk (results do not depend on it)."""


@dataclass(frozen=True, kw_only=True)
class ReplayConfig:
    """Everything that shapes a replay's or a stream's results.

    Attributes
    ----------
    decoder : DecoderConfig
    segmenter : SegmenterConfig
    online : OnlineConfig
    model : model file (JSON); None: the model shipped with the package.
    chunk_bytes : bytes of log per chunk (performance only).
    """

    decoder: DecoderConfig = field(default_factory=DecoderConfig)
    segmenter: SegmenterConfig = field(default_factory=SegmenterConfig)
    online: OnlineConfig = field(default_factory=OnlineConfig)
    model: str | os.PathLike | None = None
    chunk_bytes: int = DEFAULT_CHUNK_BYTES

    def __post_init__(self) -> None:
        for name, typ in (("decoder", DecoderConfig), ("segmenter", SegmenterConfig), ("online", OnlineConfig)):
            if not isinstance(getattr(self, name), typ):
                raise InputError(f"ReplayConfig.{name} must be a {typ.__name__}, got {type(getattr(self, name)).__name__}")
        if not (isinstance(self.chunk_bytes, int) and self.chunk_bytes >= 1024):
            raise InputError(f"chunk_bytes must be an integer >= 1024, got {self.chunk_bytes!r}")

    def load_model(self) -> Any:
        """The model of :attr:`model`, or the bundled default."""
        from gbe_filters.greybox import GreyBoxModel

        return GreyBoxModel.load(self.model) if self.model is not None else GreyBoxModel.default()

    def settings(self) -> dict[str, Any]:
        """The settings a checkpoint must agree with to be resumed (absolute paths, plain values)."""
        return {
            "decoder": self.decoder.settings(),
            "segmenter": asdict(self.segmenter),
            "online": self.online.to_dict(),
            "model": None if self.model is None else os.path.abspath(self.model),
        }
