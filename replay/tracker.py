"""Per-segment bookkeeping of an online model: prediction before update, errors, CSV rows.

:class:`OnlineTracker` feeds segments to an :class:`~gbe_filters.online.OnlineModel`
through its public API (:meth:`~gbe_filters.online.OnlineModel.prepare` and
:meth:`~gbe_filters.online.OnlineModel.step`): the energy is predicted *before*
the update (that is the error reported), then

* steady segment: updated (the model may still skip it: outside its ranges,
  speed out of range ...; counted by reason);
* flagged unsteady segment: prediction only, no update (``status = "unsteady"``).
"""

from __future__ import annotations

import csv
import io
import math
from typing import Any

from gbe_filters.greybox import PARAM_NAMES
from gbe_filters.online import OnlineModel, SegmentUpdate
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

    def __init__(self, online: OnlineModel, warmup: int = WARMUP_SEGMENTS) -> None:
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
        self.online = OnlineModel.from_state_dict(d["online"], estimator=self.online.estimator_spec)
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
