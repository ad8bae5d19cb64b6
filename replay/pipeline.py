"""frames -> telemetry -> segments -> online estimator: the CAN path shared by replay and stream.

:class:`CanPipeline` chains :class:`gbe_filters.drivers.can_decode.CanDecoder`,
:class:`gbe_filters.drivers.segmenter.Segmenter` and an :class:`OnlineTracker` (the
estimator plus its prediction-error bookkeeping).  Every stage is stateful and
chunk-invariant, and :meth:`CanPipeline.state_dict` captures all of it, so a
checkpointed run resumes bit-identically.

Per segment the tracker predicts the energy *before* updating (that is the
error reported), then:

* steady segment: ``OnlineModel.update`` (which may still skip it: outside
  Table IV, speed out of range ...; counted by reason);
* flagged unsteady segment: prediction only, no update (``status =
  "unsteady"``; counted).
"""

from __future__ import annotations

import csv
import io
import math
from typing import Any

from gbe_filters.drivers.can_decode import CanDecoder
from gbe_filters.drivers.frames import CanFrames, LineStats
from gbe_filters.drivers.segmenter import Segmenter

from gbe_filters.errors import GbeError
from gbe_filters.greybox import PARAM_NAMES
from gbe_filters.online import SegmentUpdate
from gbe_filters.segment import Segment

WARMUP_SEGMENTS = 20
"""``mean_abs_rel_error_after_warmup`` counts segments after this many (issue 4)."""

CSV_COLUMNS = (
    "segment", "t_start", "duration_s", "distance_m", "speed_ms", "temperature_c", "mass_kg", "grade_deg",
    "wind_ms", "steady", "status", "reason", "regime", "measured_j", "predicted_j", "innovation_j",
    "predicted_std_j", "regen_j",
) + tuple(f"theta_{n}" for n in PARAM_NAMES)  # fmt: skip


class OnlineTracker:
    """Feed segments to an :class:`~gbe_filters.online.OnlineModel` and track prediction errors.

    Parameters
    ----------
    online : OnlineModel
    warmup : segments before ``mean_abs_rel_error_after_warmup`` starts counting
    """

    def __init__(self, online, warmup: int = WARMUP_SEGMENTS) -> None:
        self.online = online
        self.warmup = int(warmup)
        self.n = 0  # segments seen
        self.n_err = 0
        self.sum_err = 0.0
        self.n_err_after = 0
        self.sum_err_after = 0.0
        self.status: dict[str, int] = {}
        self.reasons: dict[str, int] = {}
        self.keep_rows = True  # False: count and update only (no per-segment rows)

    def process_many(self, segs: list[Segment]) -> list[dict[str, Any] | None]:
        """Predict every segment, update from the steady ones, and return their CSV rows.

        The regressors are computed in one vectorised call
        (:meth:`~gbe_filters.online.OnlineModel.step_many`); unsteady segments
        are predicted only (``status = "unsteady"``).
        """
        online = self.online
        return [self._record(s, online.step(s, update=bool(s.steady), prepared=p))
                for s, p in zip(segs, online.prepare(segs))]  # fmt: skip

    def process(self, seg: Segment) -> dict[str, Any] | None:
        """:meth:`process_many` for one segment."""
        return self.process_many([seg])[0]

    def _record(self, seg: Segment, up: SegmentUpdate) -> dict[str, Any] | None:
        self.n += 1
        status, reason = (("unsteady", "unsteady") if up.status == "predicted" else (up.status, up.reason))
        pred, meas, var = up.predicted_j, up.measured_j, up.predicted_var_j2
        self.status[status] = self.status.get(status, 0) + 1
        if reason:
            self.reasons[reason] = self.reasons.get(reason, 0) + 1
        if status in ("updated", "rejected", "buffered") and math.isfinite(pred) and meas != 0 and math.isfinite(meas):
            err = abs(pred - meas) / abs(meas)
            self.n_err += 1
            self.sum_err += err
            if self.n_err > self.warmup:
                self.n_err_after += 1
                self.sum_err_after += err
        if not self.keep_rows:
            return None
        theta = self.online.theta(up.regime or "main")
        row = {
            "segment": self.n, "t_start": seg.t_start, "duration_s": seg.duration_s, "distance_m": seg.distance_m,
            "speed_ms": seg.speed_ms, "temperature_c": seg.temperature_c, "mass_kg": seg.mass_kg,
            "grade_deg": seg.grade_deg, "wind_ms": seg.wind_ms, "steady": int(seg.steady), "status": status,
            "reason": reason or "", "regime": up.regime or "", "measured_j": meas, "predicted_j": pred,
            "innovation_j": meas - pred, "predicted_std_j": math.sqrt(var) if var >= 0 else math.nan,
            "regen_j": seg.regen_j,
        }  # fmt: skip
        row.update({f"theta_{n}": float(x) for n, x in zip(PARAM_NAMES, theta)})
        return row

    def errors(self) -> dict[str, float | int | None]:
        def mean(s: float, n: int) -> float | None:
            return s / n if n else None

        return {"mean_abs_rel_error": mean(self.sum_err, self.n_err), "segments_with_error": self.n_err,
                "mean_abs_rel_error_after_warmup": mean(self.sum_err_after, self.n_err_after),
                "segments_after_warmup": self.n_err_after}  # fmt: skip

    def state_dict(self) -> dict:
        return {"online": self.online.state_dict(), "n": self.n, "n_err": self.n_err, "sum_err": self.sum_err,
                "n_err_after": self.n_err_after, "sum_err_after": self.sum_err_after, "warmup": self.warmup,
                "status": dict(self.status), "reasons": dict(self.reasons)}  # fmt: skip

    def load_state_dict(self, d: dict) -> None:
        from gbe_filters.online import OnlineModel

        self.online = OnlineModel.from_state_dict(d["online"])
        self.n, self.n_err, self.n_err_after = int(d["n"]), int(d["n_err"]), int(d["n_err_after"])
        self.sum_err, self.sum_err_after = float(d["sum_err"]), float(d["sum_err_after"])
        self.warmup = int(d["warmup"])
        self.status, self.reasons = dict(d["status"]), dict(d["reasons"])


def format_rows(rows: list[dict[str, Any]], header: bool = False) -> str:
    """CSV text of rows (floats with repr precision)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    if header:
        w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


class CanPipeline:
    """Decoder -> segmenter -> tracker, fed chunk by chunk."""

    def __init__(self, decoder: CanDecoder, segmenter: Segmenter, tracker: OnlineTracker) -> None:
        self.decoder = decoder
        self.segmenter = segmenter
        self.tracker = tracker

    def feed(self, frames: CanFrames) -> list[dict[str, Any]]:
        """Process a chunk of frames; return the CSV rows of the segments it completed.

        With ``tracker.keep_rows = False`` the rows are not built (``None`` each).
        """
        tel = self.decoder.decode(frames)
        return self.tracker.process_many(self.segmenter.push(tel))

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
            from gbe_filters.errors import CheckpointError

            raise CheckpointError(f"checkpoint state is malformed ({type(exc).__name__}: {exc})") from None

    def summary(self, line_stats: LineStats | None = None) -> dict[str, Any]:
        """The ``--json`` summary (issue 4 keys first)."""
        ds = self.decoder.stats
        sc = self.segmenter.counts
        tr = self.tracker
        tot = self.segmenter.totals
        skipped = dict(tr.online.skipped)
        rejected_by = {**{k: v for k, v in sc.rejected.items()}, **{f"estimator_{k}": v for k, v in skipped.items()}}
        rejected_by["estimator_rejected"] = tr.status.get("rejected", 0)
        model = tr.online.current_model()
        out: dict[str, Any] = {
            "frames": ds.frames,
            "frames_decoded": ds.frames_decoded,
            "bad_lines": (line_stats or LineStats()).to_dict(),
            "distance_m": tot["distance_m"],
            "energy_out_j": tot["energy_out_j"],
            "regen_j": tot["regen_j"],
            "segments": sc.segments,
            "segments_rejected": int(sum(rejected_by.values())),
            "segments_updated": tr.status.get("updated", 0),
            "theta": model.theta_dict("main"),
            "theta_tail": model.theta_dict("tail"),
        }
        out.update(tr.errors())
        out.update({
            "segments_rejected_by": rejected_by,
            "segments_broken_by_gaps": sc.broken,
            "samples_nonfinite": sc.samples_nonfinite,
            "time_gaps": {"count": sc.gaps, "total_s": sc.gap_s},
            "duration_s": tot["duration_s"],
            "partial_segment": self.segmenter.partial(),
            "frames_unknown": ds.frames_unknown,
            "frames_unused": ds.frames_unused,
            "samples": ds.samples,
            "samples_waiting": ds.samples_waiting,
            "samples_stale": ds.samples_stale,
            "signals": ds.to_dict()["signals"],
            "estimator": tr.online.estimator,
            "profile": self.decoder.profile.name,
            "segment_m": self.segmenter.config.segment_m,
        })  # fmt: skip
        return out
