"""frames -> telemetry -> segments -> online estimator: the one pipeline of replay, stream and fleet.

:func:`build_pipeline` turns a :class:`~gbe_filters.replay.config.ReplayConfig`
into a :class:`CanPipeline` -- :class:`~gbe_filters.drivers.can_decode.CanDecoder`,
:class:`~gbe_filters.drivers.segmenter.Segmenter` and an
:class:`~gbe_filters.replay.tracker.OnlineTracker`.  Every stage is stateful
and chunk-invariant, and :meth:`CanPipeline.state_dict` captures all of it, so
a checkpointed run resumes bit-identically.  :func:`summarize` is the one
summary (``--json``) of every command that estimates: replay, stream, fleet,
sumo, demo.
"""

from __future__ import annotations

import logging
from typing import Any

from gbe_filters.drivers.can_decode import CanDecoder
from gbe_filters.drivers.frames import CanFrames, LineStats
from gbe_filters.drivers.segmenter import Segmenter
from gbe_filters.errors import CheckpointError, GbeError
from gbe_filters.online import EstimatorSpec, OnlineModel
from gbe_filters.trace import TraceModel

from .config import ReplayConfig
from .tracker import OnlineTracker

logger = logging.getLogger(__name__)


class CanPipeline:
    """Decoder -> segmenter -> tracker, fed chunk by chunk."""

    def __init__(self, decoder: CanDecoder, segmenter: Segmenter, tracker: OnlineTracker) -> None:
        self.decoder = decoder
        self.segmenter = segmenter
        self.tracker = tracker

    @property
    def online(self) -> OnlineModel:
        return self.tracker.online

    def feed(self, frames: CanFrames) -> list[dict[str, Any] | None]:
        """Process a chunk of frames; return the CSV rows of the segments it completed.

        With ``tracker.keep_rows = False`` the rows are not built (``None`` each).
        """
        return self.tracker.process_many(self.segmenter.push(self.decoder.decode(frames)))

    def state_dict(self) -> dict:
        return {"decoder": self.decoder.state_dict(), "segmenter": self.segmenter.state_dict(),
                "tracker": self.tracker.state_dict()}  # fmt: skip

    def load_state_dict(self, d: dict) -> None:
        try:
            self.decoder.load_state_dict(d["decoder"])
            self.segmenter.load_state_dict(d["segmenter"])
            self.tracker.load_state_dict(d["tracker"])
        except GbeError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise CheckpointError(f"checkpoint state is malformed ({type(exc).__name__}: {exc})") from None

    def summary(self, line_stats: LineStats | None = None) -> dict[str, Any]:
        """:func:`summarize` of this pipeline."""
        return summarize(self.segmenter, self.tracker, self.decoder, line_stats)


def build_pipeline(config: ReplayConfig, *, estimator: EstimatorSpec | None = None) -> CanPipeline:
    """A fresh pipeline for ``config``; ``estimator``: estimator objects or a factory instead of the kind."""
    model = config.load_model()
    online = OnlineModel(model, config.online, estimator=estimator)
    segmenter = Segmenter(config.segmenter, TraceModel.from_model(model))
    return CanPipeline(config.decoder.build(), segmenter, OnlineTracker(online))


def summarize(
    segmenter: Segmenter, tracker: OnlineTracker, decoder: CanDecoder | None = None,
    line_stats: LineStats | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The summary of an estimating run: segmentation, estimation (and decoding, when frames were decoded).

    The first keys are the ones every command reports (``distance_m``,
    ``energy_out_j``, ``segments``, ``segments_updated``, ``theta`` ...), then
    the error figures, the counts by reason, and the decoder's counts.
    """
    sc, tot, online = segmenter.counts, segmenter.totals, tracker.online
    rejected_by = {**sc.rejected, **{f"estimator_{k}": v for k, v in online.skipped.items()}}
    rejected_by["estimator_rejected"] = tracker.status.get("rejected", 0)
    model = online.current_model()
    out: dict[str, Any] = {}
    if decoder is not None:
        ds = decoder.stats
        out.update({"frames": ds.frames, "frames_decoded": ds.frames_decoded,
                    "bad_lines": (line_stats or LineStats()).to_dict()})  # fmt: skip
    out.update({
        "distance_m": tot["distance_m"],
        "energy_out_j": tot["energy_out_j"],
        "regen_j": tot["regen_j"],
        "duration_s": tot["duration_s"],
        "segments": sc.segments,
        "segments_steady": sc.steady,
        "segments_rejected": int(sum(rejected_by.values())),
        "segments_updated": tracker.status.get("updated", 0),
        "segments_extrapolated": online.n_extrapolated,
        "theta": model.theta_dict("main"),
        "theta_tail": model.theta_dict("tail"),
    })  # fmt: skip
    out.update(tracker.errors())
    out.update({
        "segments_rejected_by": rejected_by,
        "segments_broken_by_gaps": sc.broken,
        "samples_nonfinite": sc.samples_nonfinite,
        "samples_out_of_range": sc.samples_out_of_range,
        "time_gaps": {"count": sc.gaps, "total_s": sc.gap_s},
        "partial_segment": segmenter.partial(),
        "estimator": online.estimator,
        "saturation": online.config.saturation,
        "prior_rel_std": online.config.prior_rel_std,
        "segment_m": segmenter.config.segment_m,
    })  # fmt: skip
    st = online.stats()  # the learnt noise; the imm's group scales and the groups the data cannot inform
    out.update({"noise": st["noise"], "unobservable_groups": st["unobservable_groups"],
                "correction_groups": st["estimators"]["main"].get("groups")})  # fmt: skip
    if decoder is not None:
        ds = decoder.stats
        out.update({"frames_unknown": ds.frames_unknown, "frames_unused": ds.frames_unused, "samples": ds.samples,
                    "samples_waiting": ds.samples_waiting, "samples_stale": ds.samples_stale,
                    "signals": ds.to_dict()["signals"], "profile": decoder.profile.name})  # fmt: skip
    return out


def text_summary(s: dict[str, Any]) -> str:
    """Human-readable lines of a :func:`summarize` dict."""
    err, erw = s.get("mean_abs_rel_error"), s.get("mean_abs_rel_error_after_warmup")
    lines = []
    if "frames" in s:
        bad = s["bad_lines"]
        lines.append(f"frames {s['frames']} (decoded {s['frames_decoded']}, unknown id {s['frames_unknown']}), "
                     f"bad lines {bad['total']}"
                     + (f" {({k: v['count'] for k, v in bad['kinds'].items()})}" if bad["total"] else ""))  # fmt: skip
    lines += [
        f"distance {s['distance_m'] / 1000:.3f} km, net battery energy {s['energy_out_j'] / 3.6e6:.4f} kWh "
        f"(regen {s['regen_j'] / 3.6e6:.4f} kWh)",
        f"segments {s['segments']} (updated {s['segments_updated']}, rejected {s['segments_rejected']}"
        + (f", extrapolated {s['segments_extrapolated']}" if s.get("segments_extrapolated") else "") + ")",
        "mean |rel error| " + ("n/a" if err is None else f"{100 * err:.2f}%")
        + ", after warm-up " + ("n/a" if erw is None else f"{100 * erw:.2f}%"),
    ]  # fmt: skip
    groups = s.get("correction_groups")
    if groups:
        lines.append("correction " + ", ".join(f"{g} x{v['scale']:.3f}" for g, v in groups.items())
                     + (f"; not observable here (held at the prior): {', '.join(s['unobservable_groups'])}"
                        if s.get("unobservable_groups") else ""))  # fmt: skip
    if s.get("noise"):
        lines.append(f"segment noise {100 * s['noise']['rel']:.2f}% ({s['noise']['model']})")
    return "\n".join(lines)
