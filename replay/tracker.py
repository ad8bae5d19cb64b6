"""Per-segment bookkeeping of an online model: prediction before update, errors, CSV rows.

:class:`OnlineTracker` feeds segments to an :class:`~gbe_filters.filters.online.OnlineModel`
through its public API (:meth:`~gbe_filters.filters.online.OnlineModel.prepare` and
:meth:`~gbe_filters.filters.online.OnlineModel.step`): the energy is predicted *before*
the update (that is the error reported), then

* steady or trace-integrated segment: updated (the model may still skip it:
  outside its ranges, speed out of range ...; counted by reason);
* flagged unsteady mean-speed segment: prediction only, no update (``status = "unsteady"``).
"""

from __future__ import annotations

import copy
import csv
import io
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from gbe_filters.errors import GbeError
from gbe_filters.filters.noise import SEGMENT_CORRELATION_LAGS, segment_correlation, trip_structure_rel2
from gbe_filters.filters.online import OnlineModel, SegmentUpdate
from gbe_filters.model.greybox import PARAM_NAMES, GreyBoxModel
from gbe_filters.model.segment import Segment

WARMUP_SEGMENTS = 20
"""``mean_abs_rel_error_after_warmup`` counts segments after this many (issue 4)."""

CSV_COLUMNS = (
    "segment",
    "log",
    "t_start",
    "duration_s",
    "distance_m",
    "speed_ms",
    "temperature_c",
    "mass_kg",
    "grade_deg",
    "wind_ms",
    "steady",
    "status",
    "reason",
    "regime",
    "extrapolated",
    "measured_j",
    "predicted_j",
    "innovation_j",
    "predicted_std_j",
    "parameter_std_j",
    "sampling_std_j",
    "regen_j",
    "known_j",
    "device_j",
) + tuple(f"theta_{n}" for n in PARAM_NAMES)


Z90 = 1.6448536269514722
"""The standard normal's 95 % quantile: +-Z90 sigma is the central 90 % interval."""
COVERAGE_OK = (0.80, 0.97)
"""A 90 % interval covering a fraction of segments outside this range is reported as inconsistent."""
MEDIAN_TRIP_MIN_J = 3.6e6
"""The trips the median trip-ahead error is taken over: at least 1 kWh measured."""
MIN_CONSISTENCY_SEGMENTS = 30
"""Fewest segments the coverage is judged on (binomial sd at 90 %: 5.5 points at 30 segments)."""


@dataclass
class ErrorStats:
    """Prediction-error sums of a run or a trip (each prediction made before its segment's update).

    ``mean_abs_rel_error`` is over the *steady* segments used for an update (the
    steady-state figure the paper validates, comparable across regressors);
    ``wape`` -- ``sum |predicted - measured| / sum |measured|`` -- over every
    segment with a prediction (stop-and-go included); ``measured_j`` and
    ``predicted_j`` sum the same segments.  Segments outside the model's ranges
    count too: their prediction is made (flagged extrapolated) even when the
    model does not learn from them.
    """

    n_rel: int = 0
    sum_rel: float = 0.0
    n_all: int = 0
    abs_err_j: float = 0.0
    abs_meas_j: float = 0.0
    measured_j: float = 0.0
    predicted_j: float = 0.0

    def add(self, pred: float, meas: float, steady_update: bool) -> None:
        if not (math.isfinite(pred) and math.isfinite(meas)):
            return
        self.n_all += 1
        self.abs_err_j += abs(pred - meas)
        self.abs_meas_j += abs(meas)
        self.measured_j += meas
        self.predicted_j += pred
        if steady_update and meas != 0:
            self.n_rel += 1
            self.sum_rel += abs(pred - meas) / abs(meas)

    @property
    def mean_abs_rel_error(self) -> float | None:
        return self.sum_rel / self.n_rel if self.n_rel else None

    @property
    def wape(self) -> float | None:
        return self.abs_err_j / self.abs_meas_j if self.abs_meas_j > 0 else None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class OnlineTracker:
    """Feed segments to an :class:`~gbe_filters.filters.online.OnlineModel` and track prediction errors.

    :meth:`start_trip` begins a new trip (e.g. the next input file): its
    segments' errors and sums are kept apart as well (:attr:`trips`).

    Parameters
    ----------
    online : OnlineModel
    warmup
        Segments before the ``..._after_warmup`` figures start counting.
    """

    def __init__(self, online: OnlineModel, warmup: int = WARMUP_SEGMENTS) -> None:
        self.online = online
        self.warmup = int(warmup)
        self.n = 0  # segments seen
        self.total = ErrorStats()
        self.after = ErrorStats()  # after the warm-up
        self.trips: list[dict[str, Any]] = []  # {"name", "stats": ErrorStats, "segments": int}
        self.status: dict[str, int] = {}
        self.reasons: dict[str, int] = {}
        self.keep_rows = True  # False: count and update only (no per-segment rows)
        self.reference: OnlineModel | None = None  # the frozen prior, predicting beside (for the plot)
        self.plot_records: list[list] | None = None
        # with a plot: per trip, the learnt consumption change at its start (gbe_filters.model.curve)
        self.trip_corrections: list[dict[str, Any]] | None = None
        # where the HVAC/auxiliary energy came from: measured (a known input) or the model's law
        self.hvac = {
            "segments_measured": 0,
            "segments_partly_measured": 0,
            "segments_model_law": 0,
            "measured_j": 0.0,
            "measured_s": 0.0,
        }
        self.hvac_complete = True  # False after resuming a checkpoint written before the report existed
        self.outside: dict[
            str, int
        ] = {}  # segments whose mean environment is outside the model's ranges, by field
        # consistency of the predictive distribution over the segments after the first trip (or all, one trip)
        self.ahead: OnlineModel | None = None  # the trip in progress's frozen copy (trip-ahead prediction)
        self.structure = {
            "trips": 0,
            "sum_excess": 0.0,
            "sum_g2": 0.0,
        }  # the trip-level structure term so far
        # the lag products of normalised innovations within trips (segment_correlation), and the trip in
        # progress's last SEGMENT_CORRELATION_LAGS of them
        self.correlation = _empty_correlation()
        self.recent_z: list[float] = []
        self.consistency = {"segments": 0, "nis_sum": 0.0, "inside_90": 0}
        self.consistency_first = {"segments": 0, "nis_sum": 0.0, "inside_90": 0}

    def enable_plot(self) -> None:
        """Keep, per segment, what :func:`~gbe_filters.replay.replay_plot.replay_figure` draws (and the prior's
        prediction beside the estimator's)."""
        self.reference = OnlineModel(self.online.model, estimator="none")
        self.plot_records = []
        self.trip_corrections = []

    def rows_for_plot(self) -> dict[str, Any]:
        """Per segment (arrays): trip, distance, measured, predicted (before update), prior's prediction, steady."""
        import numpy as np

        rec = self.plot_records or []
        cols: list[Sequence[Any]] = list(zip(*rec)) if rec else [[]] * 6
        return {
            "trip": list(cols[0]),
            "distance_m": np.array(cols[1], float),
            "measured_j": np.array(cols[2], float),
            "predicted_j": np.array(cols[3], float),
            "prior_j": np.array(cols[4], float),
            "steady": np.array(cols[5], bool),
            "corrections": list(self.trip_corrections or []),  # per trip, at its start
        }

    def start_trip(self, name: str, totals: dict[str, float] | None = None) -> None:
        """Errors of the following segments also go to a new trip ``name``; ``totals``: the segmenter's at its start.

        The trip is also predicted *ahead*: by a copy of the online model as it stands now, which learns
        nothing inside the trip (``predicted_ahead_j``, ``predicted_ahead_std_j`` of :meth:`trip_summaries`).
        """
        self._close_ahead()
        if self.trip_corrections is not None:
            from gbe_filters.model.curve import consumption_change

            change = consumption_change(self.online.current_model(), self.online.model)
            self.trip_corrections.append({"trip": str(name), **change})
        self.ahead = copy.deepcopy(self.online)  # (any estimator, also a plug-in without a saved state)
        self.recent_z = []  # pairs are counted within a trip
        self.trips.append(
            {
                "name": str(name),
                "segments": 0,
                "extrapolated": 0,
                "stats": ErrorStats(),
                "start": dict(totals or {}),
                "ahead": {
                    "regressors": {},
                    "offset_j": 0.0,
                    "noise_var_j2": 0.0,
                    "segments": 0,
                    "structure_rel2": self._structure_rel2(),  # known before the trip: causal
                    "noise_corr": self.segment_correlation(),  # so is the innovations' correlation
                    "noise_cov_j2": 0.0,  # 2 sum_k rho_k sum_i sigma_i sigma_(i-k) over the trip's segments
                    "noise_sd_recent": [],  # the last segments' noise std (J), newest last
                    "gross_j": 0.0,  # sum of the segments' |ahead prediction| (J): what the structure term scales
                },
            }
        )

    def current_model(self) -> GreyBoxModel:
        """The online model's :meth:`~gbe_filters.filters.online.OnlineModel.current_model`, its ``predictive``
        metadata with the trip-level structure term learnt so far, the trip in progress counted as if it ended now
        (``trip_structure_rel``, relative std: what the next trip would be predicted with), and the sums it is learnt
        from (``trip_structure``: trips, sum of excess, sum of G^2, G a trip's gross energy; a replay that starts from
        the saved model takes them up, :meth:`resume_structure`)."""
        model = self.online.current_model()
        pred = dict(model.metadata.get("predictive", {}))
        sums = self._structure_so_far()
        pred["trip_structure_rel"] = math.sqrt(
            trip_structure_rel2(int(sums["trips"]), sums["sum_excess"], sums["sum_g2"])
        )
        pred["trip_structure"] = sums
        pred["segment_correlation"] = self.segment_correlation()
        pred["segment_correlation_sums"] = {k: list(v) for k, v in self.correlation.items()}
        model.metadata["predictive"] = pred
        return model

    def segment_correlation(self) -> list[float]:
        """The normalised innovations' autocorrelation within trips at lags 1 .. 3, learnt so far
        (:func:`~gbe_filters.filters.noise.segment_correlation`): what a trip's noise variance adds."""
        return segment_correlation(self.correlation["sums"], self.correlation["pairs"])

    def _learn_correlation(self, z: float) -> None:
        """One more normalised innovation of the trip in progress into the lag products (one whose products
        overflow -- a std of 1e-200 -- is left out, as if not predicted)."""
        c = self.correlation
        lags = range(1, min(len(self.recent_z), SEGMENT_CORRELATION_LAGS) + 1)
        terms = [z * z] + [z * self.recent_z[-k] for k in lags]
        sums = [s + x for s, x in zip(c["sums"], terms)]
        if not all(math.isfinite(s) for s in sums):
            return
        for k, s in enumerate(sums):
            c["sums"][k] = s
            c["pairs"][k] += 1
        self.recent_z = (self.recent_z + [z])[-SEGMENT_CORRELATION_LAGS:]

    def resume_structure(self, model: GreyBoxModel) -> bool:
        """Take up the trip structure term's sums a saved model carries (``metadata.predictive.trip_structure``), so
        that replaying one log a day learns it as one replay over all days does (the pipeline does so when it
        continues the model's online state: the sums are its predictions'); False (nothing taken) for a model
        without them or with values that are not a count and sums >= 0 that give a finite term.  The innovations'
        lag products (``segment_correlation_sums``) are taken up alike, on their own (where valid).  A model saved
        before the term scaled with the gross energy carries ``sum_p2`` (the net energies' squares, each at most its
        gross's): it is taken as ``sum_g2``, which errs towards a wider term."""
        pred = model.metadata.get("predictive") if isinstance(model.metadata, dict) else None
        corr = _correlation_from(pred.get("segment_correlation_sums") if isinstance(pred, dict) else None)
        if corr is not None:
            self.correlation = corr
        sums = pred.get("trip_structure") if isinstance(pred, dict) else None
        if not isinstance(sums, dict):
            return False
        try:
            n, ex = sums["trips"], float(sums["sum_excess"])
            p2 = float(sums["sum_g2"] if "sum_g2" in sums else sums["sum_p2"])
        except (KeyError, TypeError, ValueError):
            return False
        if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= 2**53:
            return False
        if not (
            0.0 <= ex < math.inf and 0.0 <= p2 < math.inf and math.isfinite(trip_structure_rel2(n, ex, p2))
        ):
            return False
        self.structure = {"trips": n, "sum_excess": ex, "sum_g2": p2}
        return True

    def _structure_rel2(self) -> float:
        """The trip-level model-structure variance, relative (sigma_s^2), learnt from the trips so far
        (:func:`~gbe_filters.filters.noise.trip_structure_rel2`: pooled with a prior, Student-t inflated)."""
        st = self.structure
        return trip_structure_rel2(int(st["trips"]), st["sum_excess"], st["sum_g2"])

    def _close_ahead(self) -> None:
        """The trip in progress's ahead prediction into plain numbers (its frozen copy is let go)."""
        if self.ahead is not None and self.trips and "regressors" in self.trips[-1].get("ahead", {}):
            a = self.trips[-1]["ahead"]
            mean, var = self._open_prediction(a)
            s2 = float(a.get("structure_rel2", 0.0))
            g = _gross(a, mean)
            self.trips[-1]["ahead"] = {
                "predicted_j": mean,
                "var_j2": var + s2 * g * g,
                "segments": a["segments"],
                "structure_rel2": s2,
                "gross_j": g,
            }
            self.structure = self._taught(self.structure, a["segments"], mean, var, g)
        self.ahead = None

    def _open_prediction(self, a: dict[str, Any]) -> tuple[float, float]:
        """The trip in progress's ahead prediction (J) and its variance without the structure term (J^2), from its
        summed terms ``a`` by the trip's frozen copy (which must exist)."""
        assert self.ahead is not None
        noise = a["noise_var_j2"] + float(a.get("noise_cov_j2", 0.0))  # the segments' noises, correlated
        return self.ahead.predict_sum(
            {r: np.asarray(x) for r, x in a["regressors"].items()}, a["offset_j"], noise
        )

    def _taught(self, sums: dict, segments: int, mean: float, var: float, gross: float) -> dict:
        """The structure term's sums with the last trip's ahead prediction (mean, var; gross energy) in, where it
        teaches it."""
        meas = self.trips[-1]["stats"].measured_j
        if not (segments and gross > 0.0 and math.isfinite(meas)):
            return sums
        return {
            "trips": sums["trips"] + 1,
            "sum_excess": sums["sum_excess"] + max((mean - meas) ** 2 - var, 0.0),
            "sum_g2": sums["sum_g2"] + gross * gross,
        }

    def _structure_so_far(self) -> dict:
        """The structure term's sums with the trip in progress in as if it ended now (the state is not changed):
        what a model saved at the end of a log carries, so that the next log's replay from it predicts its
        trip as one replay over both does."""
        a = self.trips[-1].get("ahead", {}) if self.trips else {}
        if self.ahead is None or "regressors" not in a:
            return dict(self.structure)
        mean, var = self._open_prediction(a)
        return self._taught(dict(self.structure), a["segments"], mean, var, _gross(a, mean))

    def _add_ahead(self, seg: Segment) -> None:
        """A segment of the trip in progress, predicted by the trip's frozen copy (its terms summed)."""
        if self.ahead is None or not self.trips:
            return
        a = self.trips[-1].get("ahead")
        if a is None or "regressors" not in a:
            return
        terms = self.ahead.segment_terms(seg)
        if terms is None:
            return
        regime, phi, offset, nvar = terms
        if (
            a.get("gross_j") is not None
        ):  # None: resumed from a checkpoint that did not keep it (|mean| is used)
            a["gross_j"] += abs(self.ahead.predict_sum({regime: phi}, offset)[0])
        acc = a["regressors"].get(regime)
        a["regressors"][regime] = phi if acc is None else np.asarray(acc) + phi
        a["offset_j"] += offset
        a["noise_var_j2"] += nvar
        sd = math.sqrt(max(nvar, 0.0))
        recent = a.get("noise_sd_recent", [])
        for k, rho in enumerate(a.get("noise_corr", ()), start=1):
            if k <= len(recent):
                a["noise_cov_j2"] += 2.0 * rho * sd * recent[-k]
        a["noise_sd_recent"] = (recent + [sd])[-SEGMENT_CORRELATION_LAGS:]
        a["segments"] += 1

    def trip_summaries(self, totals: dict[str, float]) -> list[dict[str, Any]]:
        """Per trip: ``log``, distance and net battery energy driven (from the segmenter's totals), its segments,
        and measured vs predicted energy over its complete segments (each prediction made before its update)."""
        out = []
        for i, t in enumerate(self.trips):
            end = self.trips[i + 1]["start"] if i + 1 < len(self.trips) else totals
            st: ErrorStats = t["stats"]
            ahead_j, ahead_var = self._ahead_of(t)
            d = {
                k: float(end.get(k, 0.0)) - float(t["start"].get(k, 0.0))
                for k in ("distance_m", "energy_out_j", "regen_j", "duration_s")
            }
            out.append(
                {
                    "log": t["name"],
                    **d,
                    "segments": t["segments"],
                    "segments_compared": st.n_all,
                    "segments_extrapolated": t["extrapolated"],
                    "measured_j": st.measured_j,
                    "predicted_j": st.predicted_j,
                    "trip_error": st.predicted_j / st.measured_j - 1.0 if st.measured_j else None,
                    "wape": st.wape,
                    "mean_abs_rel_error": st.mean_abs_rel_error,
                    "predicted_ahead_j": ahead_j,
                    "predicted_ahead_std_j": math.sqrt(ahead_var)
                    if ahead_var is not None and ahead_var >= 0
                    else None,
                    "predicted_ahead_structure_rel": math.sqrt(
                        float((t.get("ahead") or {}).get("structure_rel2", 0.0))
                    ),
                    "predicted_ahead_gross_j": None if ahead_j is None else _gross(t["ahead"], ahead_j),
                }
            )
        return out

    def _ahead_of(self, t: dict[str, Any]) -> tuple[float | None, float | None]:
        """A trip's ahead prediction (J) and its variance (J^2); None where it has none (no segment predicted)."""
        a = t.get("ahead")
        if not a or not a.get("segments"):
            return None, None
        if "regressors" in a:  # the trip in progress
            if self.ahead is None:
                return None, None
            mean, var = self._open_prediction(a)
            g = _gross(a, mean)
            return mean, var + float(a.get("structure_rel2", 0.0)) * g * g
        return float(a["predicted_j"]), float(a["var_j2"])

    def trip_ahead_report(self, trips: list[dict[str, Any]]) -> dict[str, Any]:
        """Trip-ahead figures over the trips after the first (each predicted before it started).

        ``energy_weighted_error`` = ``sum |P - M| / sum |M|`` over those trips (P the trip-ahead prediction, M
        the measured energy of the same complete segments), ``bias`` = ``sum (P - M) / sum |M|``, ``coverage_90`` the
        fraction of trips whose M lies within P +- 1.645 std, ``median_error_1kwh`` the median of ``|P / M - 1|``
        over the trips of at least :data:`MEDIAN_TRIP_MIN_J` (1 kWh) measured (``trips_1kwh`` of them; a trip of
        near-zero net energy -- downhill, or short -- has a relative error without meaning).
        """
        later = [t for t in trips[1:] if t["predicted_ahead_j"] is not None and t["segments_compared"]]
        if not later:
            return {"trips": 0}
        m = np.array([t["measured_j"] for t in later])
        p = np.array([t["predicted_ahead_j"] for t in later])
        sd = np.array([t["predicted_ahead_std_j"] or 0.0 for t in later])
        den = float(np.abs(m).sum())
        big = np.abs(m) >= MEDIAN_TRIP_MIN_J
        return {
            "trips": len(later),
            "energy_weighted_error": float(np.abs(p - m).sum()) / den if den else None,
            "bias": float((p - m).sum()) / den if den else None,
            "coverage_90": float(np.mean(np.abs(p - m) <= Z90 * sd)),
            "median_error_1kwh": float(np.median(np.abs(p[big] / m[big] - 1.0))) if big.any() else None,
            "trips_1kwh": int(big.sum()),
        }

    def process_many(self, segs: list[Segment]) -> list[dict[str, Any] | None]:
        """Predict every segment, update from the steady and the trace-integrated ones, return their CSV rows.

        Unsteady mean-speed segments are predicted only (``status = "unsteady"``).
        """
        online = self.online
        return [
            self._record(s, online.step(s, update=bool(s.steady) or p.traced, prepared=p))
            for s, p in zip(segs, online.prepare(segs))
        ]

    def process(self, seg: Segment) -> dict[str, Any] | None:
        """:meth:`process_many` for one segment."""
        return self.process_many([seg])[0]

    def _record(self, seg: Segment, up: SegmentUpdate) -> dict[str, Any] | None:
        self.n += 1
        hv = (
            self.hvac
        )  # measured over the whole segment / over part of it (the law for the rest) / the law only
        if seg.device_s > 0.0 and math.isfinite(seg.device_j):
            hv["segments_measured"] += 1
            hv["measured_j"] += float(seg.device_j)
            hv["measured_s"] += float(seg.device_s)
        elif seg.device_s > 0.0:
            hv["segments_partly_measured"] += 1
            hv["measured_s"] += float(seg.device_s)
        else:
            hv["segments_model_law"] += 1
        status, reason = ("unsteady", "unsteady") if up.status == "predicted" else (up.status, up.reason)
        pred, meas, var = up.predicted_j, up.measured_j, up.predicted_var_j2
        total_var = up.predictive_var_j2
        self.status[status] = self.status.get(status, 0) + 1
        if reason:
            self.reasons[reason] = self.reasons.get(reason, 0) + 1
        steady_update = status in ("updated", "rejected", "buffered") and bool(seg.steady)
        # an extrapolated segment the model may not learn from is still predicted: it counts in every total
        extrap = status == "skipped" and bool(up.extrapolated)
        used = status in ("updated", "rejected", "buffered") or extrap
        if used:
            self.total.add(pred, meas, steady_update)
            if self.total.n_all > self.warmup:
                self.after.add(pred, meas, steady_update)
        if reason == "out_of_range":
            for name in self.online.outside_ranges(seg):
                self.outside[name] = self.outside.get(name, 0) + 1
        if used and total_var > 0 and math.isfinite(total_var) and math.isfinite(meas - pred):
            c = self.consistency if len(self.trips) > 1 else self.consistency_first
            z2 = (meas - pred) ** 2 / total_var
            c["segments"] += 1
            c["nis_sum"] += z2
            c["inside_90"] += int(z2 <= Z90 * Z90)
            self._learn_correlation((meas - pred) / math.sqrt(total_var))
        if self.trips:
            trip = self.trips[-1]
            trip["segments"] += 1
            trip["extrapolated"] += int(extrap)
            if used:
                trip["stats"].add(pred, meas, steady_update)
                self._add_ahead(seg)
        if self.plot_records is not None and used:
            assert self.reference is not None  # set with plot_records
            try:
                prior = self.reference.predict(seg)[0]
            except GbeError:
                prior = math.nan
            self.plot_records.append(
                [
                    self.trips[-1]["name"] if self.trips else "",
                    float(seg.distance_m),
                    meas,
                    pred,
                    prior,
                    bool(seg.steady),
                ]
            )
        if not self.keep_rows:
            return None
        theta = self.online.theta(up.regime or "main")
        row = {
            "segment": self.n,
            "log": self.trips[-1]["name"] if self.trips else "",
            "t_start": seg.t_start,
            "duration_s": seg.duration_s,
            "distance_m": seg.distance_m,
            "speed_ms": seg.speed_ms,
            "temperature_c": seg.temperature_c,
            "mass_kg": seg.mass_kg,
            "grade_deg": seg.grade_deg,
            "wind_ms": seg.wind_ms,
            "steady": int(seg.steady),
            "status": status,
            "reason": reason or "",
            "regime": up.regime or "",
            "extrapolated": int(up.extrapolated),
            "measured_j": meas,
            "predicted_j": pred,
            "innovation_j": meas - pred,
            "predicted_std_j": math.sqrt(total_var) if total_var >= 0 else math.nan,
            "parameter_std_j": math.sqrt(var) if var >= 0 else math.nan,
            "sampling_std_j": math.sqrt(up.sampling_var_j2) if up.sampling_var_j2 >= 0 else math.nan,
            "regen_j": seg.regen_j,
            "known_j": seg.known_j,
            "device_j": seg.device_j,
        }
        row.update({f"theta_{n}": float(x) for n, x in zip(PARAM_NAMES, theta)})
        return row

    def consistency_report(self) -> dict[str, Any]:
        """How well the predictive distribution covers the measurements (segments after the first trip).

        ``coverage_90``: the fraction of segments whose measured energy lies inside the 90 % interval
        ``predicted_j +- 1.645 predicted_std_j`` (nominal 0.90); ``nis_mean``: the mean normalised
        innovation squared ``(measured - predicted)^2 / predicted_std_j^2`` (nominal 1); ``consistent``:
        coverage within [0.80, 0.97] (None below :data:`MIN_CONSISTENCY_SEGMENTS`).  With a single trip, over
        all its segments.
        """
        c = self.consistency if self.consistency["segments"] else self.consistency_first
        n = c["segments"]
        cov = c["inside_90"] / n if n else None
        return {
            "segments": n,
            "over": "trips after the first" if c is self.consistency else "all segments",
            "coverage_90": cov,
            "nis_mean": c["nis_sum"] / n if n else None,
            # innovations within trips, lags 1..3, over all segments: 0 for a white (consistent) filter
            "innovation_autocorrelation": self.segment_correlation(),
            # judged from MIN_CONSISTENCY_SEGMENTS on (one segment's "coverage" is 0 or 1)
            "consistent": None
            if cov is None or n < MIN_CONSISTENCY_SEGMENTS
            else bool(COVERAGE_OK[0] <= cov <= COVERAGE_OK[1]),
        }

    def errors(self) -> dict[str, float | int | None]:
        """The error figures of the run (see :class:`ErrorStats`)."""
        return {
            "mean_abs_rel_error": self.total.mean_abs_rel_error,
            "segments_with_error": self.total.n_rel,
            "mean_abs_rel_error_after_warmup": self.after.mean_abs_rel_error,
            "segments_after_warmup": self.after.n_rel,
            "wape": self.total.wape,
            "wape_after_warmup": self.after.wape,
            "segments_with_prediction": self.total.n_all,
        }

    def state_dict(self) -> dict:
        return {
            "online": self.online.state_dict(),
            "n": self.n,
            "total": self.total.to_dict(),
            "after": self.after.to_dict(),
            "warmup": self.warmup,
            "status": dict(self.status),
            "reasons": dict(self.reasons),
            "trips": [
                {**t, "stats": t["stats"].to_dict(), "ahead": _plain(t.get("ahead"))} for t in self.trips
            ],
            "ahead_state": None if self.ahead is None else self.ahead.state_dict(),
            "structure": dict(self.structure),
            "correlation": {k: list(v) for k, v in self.correlation.items()},
            "recent_z": list(self.recent_z),
            "plot_records": self.plot_records,
            "trip_corrections": self.trip_corrections,
            "hvac": dict(self.hvac),
            "hvac_complete": self.hvac_complete,
            "consistency": [dict(self.consistency), dict(self.consistency_first)],
            "outside": dict(self.outside),
        }

    def load_state_dict(self, d: dict) -> None:
        self.online = OnlineModel.from_state_dict(d["online"], estimator=self.online.estimator_spec)
        self.n = int(d["n"])
        self.total, self.after = ErrorStats(**d["total"]), ErrorStats(**d["after"])
        self.warmup = int(d["warmup"])
        self.status, self.reasons = dict(d["status"]), dict(d["reasons"])
        self.trips = [
            {
                "name": str(t["name"]),
                "segments": int(t["segments"]),
                "extrapolated": int(t.get("extrapolated", 0)),  # absent in checkpoints before it was counted
                "stats": ErrorStats(**t["stats"]),
                "start": {str(k): float(v) for k, v in t.get("start", {}).items()},
                "ahead": _ahead_from(t.get("ahead")),
            }
            for t in d["trips"]
        ]
        sd = d.get("structure", {"trips": 0, "sum_excess": 0.0, "sum_g2": 0.0})
        self.structure = {
            "trips": int(sd["trips"]),
            "sum_excess": float(sd["sum_excess"]),
            # sum_p2 in checkpoints written before the term scaled with the gross energy (see resume_structure)
            "sum_g2": float(sd["sum_g2"] if "sum_g2" in sd else sd["sum_p2"]),
        }
        # absent in checkpoints written before the correlation was learnt: counted from here on
        raw = d.get("correlation")
        corr = _empty_correlation() if raw is None else _correlation_from(raw)
        if corr is None:
            raise ValueError("correlation: sums and pairs must be 4 finite sums (the first >= 0) and counts")
        self.correlation = corr
        self.recent_z = _finite_list(d.get("recent_z", []), "recent_z")
        st = d.get("ahead_state")  # absent in checkpoints written before trip-ahead predictions
        self.ahead = (
            None if st is None else OnlineModel.from_state_dict(st, estimator=self.online.estimator_spec)
        )
        hv = d.get("hvac")  # absent in checkpoints written before the HVAC report: counted from here on
        self.hvac_complete = hv is not None and bool(d.get("hvac_complete", True))
        self.hvac = {k: 0 if isinstance(v, int) else 0.0 for k, v in self.hvac.items()}
        if hv is not None:
            self.hvac = {
                k: _count(hv.get(k, 0), k)
                if isinstance(v, int)
                else _amount(hv[k], f"hvac.{k}", k != "measured_j")
                for k, v in self.hvac.items()
            }
        self.outside = {str(k): _count(v, k) for k, v in (d.get("outside") or {}).items()}
        cons = d.get("consistency")  # absent in checkpoints written before it: counted from here on
        if cons is not None:
            self.consistency, self.consistency_first = (
                {
                    "segments": int(c["segments"]),
                    "nis_sum": float(c["nis_sum"]),
                    "inside_90": int(c["inside_90"]),
                }
                for c in cons
            )
        rec = d.get("plot_records")
        if rec is not None:
            self.reference = OnlineModel(self.online.model, estimator="none")
            self.plot_records = [
                [str(r[0]), float(r[1]), float(r[2]), float(r[3]), float(r[4]), bool(r[5])] for r in rec
            ]
            tc = d.get("trip_corrections")  # absent in checkpoints written before the panel
            self.trip_corrections = (
                []
                if tc is None
                else [{k: (str(v) if k == "trip" else float(v)) for k, v in c.items()} for c in tc]
            )


def _plain(a: Any) -> Any:
    """A trip's ahead accumulators as JSON (arrays to lists)."""
    if not isinstance(a, dict):
        return a
    return {
        k: ({r: np.asarray(x).tolist() for r, x in v.items()} if k == "regressors" else v)
        for k, v in a.items()
    }


def _ahead_from(a: Any) -> dict[str, Any]:
    """A trip's ahead accumulators from a checkpoint (an empty, closed one when absent)."""
    if not isinstance(a, dict):
        return {"predicted_j": 0.0, "var_j2": 0.0, "segments": 0}
    if "regressors" in a:
        return {
            "regressors": {str(r): np.asarray(x, dtype=float) for r, x in a["regressors"].items()},
            "offset_j": float(a["offset_j"]),
            "noise_var_j2": float(a["noise_var_j2"]),
            "segments": int(a["segments"]),
            "structure_rel2": float(a.get("structure_rel2", 0.0)),
            # absent in checkpoints written before the term scaled with it: unknown, the trip's |mean| is used
            "gross_j": None if a.get("gross_j") is None else _amount(a["gross_j"], "ahead.gross_j"),
            # absent in checkpoints written before the correlation: the segments' noises independent
            "noise_corr": _finite_list(a.get("noise_corr", []), "ahead.noise_corr", 0.0, 0.99),
            "noise_cov_j2": _amount(a.get("noise_cov_j2", 0.0), "ahead.noise_cov_j2"),
            "noise_sd_recent": _finite_list(a.get("noise_sd_recent", []), "ahead.noise_sd_recent", 0.0),
        }
    return {
        "predicted_j": float(a["predicted_j"]),
        "var_j2": float(a["var_j2"]),
        "segments": int(a["segments"]),
        "structure_rel2": float(a.get("structure_rel2", 0.0)),
        **({"gross_j": _amount(a["gross_j"], "ahead.gross_j")} if "gross_j" in a else {}),
    }


def _gross(a: dict[str, Any], mean: float) -> float:
    """A trip's gross energy (J) for the structure term: the sum of its segments' absolute ahead predictions.

    An error shared along a trip (payload, wind, tyres, a wet road) acts on the energy each stretch of road
    takes or gives back; an uphill and a downhill half do not cancel it, so a trip of near-zero net energy
    still carries it.  ``|mean|`` where the sum is unknown (``None`` or absent: a trip resumed or read from a
    checkpoint written before it was kept); never less than ``|mean|`` (the sum of the parts' magnitudes, equal up
    to rounding)."""
    g = a.get("gross_j")
    return abs(mean) if g is None else max(float(g), abs(mean))


def _empty_correlation() -> dict[str, list]:
    """No lag products yet (:meth:`OnlineTracker.segment_correlation` is 0)."""
    return {"sums": [0.0] * (SEGMENT_CORRELATION_LAGS + 1), "pairs": [0] * (SEGMENT_CORRELATION_LAGS + 1)}


def _correlation_from(d: Any) -> dict[str, list] | None:
    """Lag products from a checkpoint or a saved model, or None where they are not ``SEGMENT_CORRELATION_LAGS + 1``
    finite sums (the first >= 0) and counts >= 0 up to 2^53."""
    if not isinstance(d, dict):
        return None
    sums, pairs = d.get("sums"), d.get("pairs")
    n = SEGMENT_CORRELATION_LAGS + 1
    if not (isinstance(sums, list) and isinstance(pairs, list) and len(sums) == n and len(pairs) == n):
        return None
    if not all(type(x) in (int, float) and math.isfinite(x) for x in sums) or sums[0] < 0:
        return None
    if not all(type(k) is int and 0 <= k <= 2**53 for k in pairs):
        return None
    return {"sums": [float(x) for x in sums], "pairs": list(pairs)}


def _finite_list(x: Any, name: str, lo: float = -math.inf, hi: float = math.inf) -> list[float]:
    """A checkpoint's list of at most :data:`SEGMENT_CORRELATION_LAGS` finite numbers in [lo, hi] (ValueError else)."""
    if not isinstance(x, list) or len(x) > SEGMENT_CORRELATION_LAGS:
        raise ValueError(f"{name} must be a list of at most {SEGMENT_CORRELATION_LAGS} numbers")
    out = [_amount(v, name, nonnegative=False) for v in x]
    if not all(lo <= v <= hi for v in out):
        raise ValueError(f"{name} must hold numbers in [{lo:g}, {hi:g}]")
    return out


def _count(x: Any, name: str) -> int:
    if type(x) is not int or x < 0:
        raise ValueError(f"hvac.{name} must be a count >= 0")
    return x


def _amount(x: Any, name: str, nonnegative: bool = True) -> float:
    if type(x) not in (int, float) or not (math.isfinite(x) and (x >= 0 or not nonnegative)):
        raise ValueError(f"{name} must be a finite number" + (" >= 0" if nonnegative else ""))
    return float(x)


def format_rows(rows: list[dict[str, Any]], header: bool = False) -> str:
    """CSV text of rows (floats with repr precision)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    if header:
        w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()
