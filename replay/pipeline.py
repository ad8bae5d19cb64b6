"""frames or time series -> telemetry -> segments -> online estimator: the one pipeline of replay, stream, fleet.

:func:`build_pipeline` turns a :class:`~gbe_filters.replay.config.ReplayConfig`
into a :class:`CanPipeline` -- a :class:`~gbe_filters.drivers.can_decode.CanDecoder`
(CAN profiles; a CSV profile's reader delivers telemetry directly),
:class:`~gbe_filters.drivers.segmenter.Segmenter` and an
:class:`~gbe_filters.replay.tracker.OnlineTracker`.  Every stage is stateful
and chunk-invariant, and :meth:`CanPipeline.state_dict` captures all of it, so
a checkpointed run resumes bit-identically.  :func:`summarize` is the one
summary (``--json``) of every command that estimates: replay, stream, fleet,
sumo, demo.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any, cast

from gbe_filters.drivers.can_decode import CanDecoder
from gbe_filters.drivers.frames import CanFrames, LineStats
from gbe_filters.drivers.segmenter import Segmenter
from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import CheckpointError, EstimatorStateError, GbeError, InputError, ModelFileError
from gbe_filters.filters.online import EstimatorSpec, OnlineModel
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.trace import TraceModel

from .config import ReplayConfig
from .tracker import OnlineTracker

logger = logging.getLogger(__name__)


class CanPipeline:
    """(Decoder ->) segmenter -> tracker, fed chunk by chunk.

    ``decoder`` is None for CSV profiles: their reader (:attr:`csv_profile`)
    already yields :class:`~gbe_filters.drivers.telemetry.Telemetry`.
    """

    def __init__(
        self,
        decoder: CanDecoder | None,
        segmenter: Segmenter,
        tracker: OnlineTracker,
        csv_profile: Any = None,
    ) -> None:
        self.decoder = decoder
        self.segmenter = segmenter
        self.tracker = tracker
        self.csv_profile = csv_profile
        self.continued = False  # the online state of a model saved by a replay is continued (build_pipeline)
        self.idle_link_groups: str | None = None  # link groups asked for by name that are not learnt (why)

    @property
    def kind(self) -> str:
        """``"can"`` (frames through the decoder) or ``"csv"`` (telemetry from a CSV reader)."""
        return "can" if self.decoder is not None else "csv"

    @property
    def online(self) -> OnlineModel:
        return self.tracker.online

    def feed(self, chunk: CanFrames | Telemetry) -> list[dict[str, Any] | None]:
        """Process a chunk of frames (or of telemetry); return the CSV rows of the segments it completed.

        With ``tracker.keep_rows = False`` the rows are not built (``None`` each).
        """
        # frames come only to a pipeline with a decoder (a CSV one is fed telemetry)
        tel = chunk if isinstance(chunk, Telemetry) else cast(CanDecoder, self.decoder).decode(chunk)
        return self.tracker.process_many(self.segmenter.push(tel))

    def current_model(self) -> GreyBoxModel:
        """The model as learnt so far, with its predictive terms (:meth:`OnlineTracker.current_model`)."""
        return self.tracker.current_model()

    def start_trip(self, name: str) -> None:
        """The following segments form the trip ``name`` (e.g. the next log file) in the summary."""
        self.tracker.start_trip(name, self.segmenter.totals)
        self.segmenter.rebase()  # the log's segments as a fresh segmenter computes them
        if self.decoder is not None:
            self.decoder.new_log()  # from its own frames only

    def state_dict(self) -> dict:
        return {
            "decoder": None if self.decoder is None else self.decoder.state_dict(),
            "segmenter": self.segmenter.state_dict(),
            "tracker": self.tracker.state_dict(),
        }

    def load_state_dict(self, d: dict) -> None:
        try:
            if self.decoder is not None:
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
    from gbe_filters.drivers.csv_profile import load_csv_profile, profile_kind

    model, state = config.load_model_and_state()
    if estimator is not None:  # estimator objects given: a saved state is not theirs
        state = None
    try:
        online = OnlineModel.from_state_dict(state) if state is not None else None
    except EstimatorStateError as exc:
        raise ModelFileError(f"{config.model}: its online_state cannot be continued ({exc})") from None
    learnt = model  # the saved model (its predictive metadata: the trip structure term's sums)
    continued = online is not None and online.config == config.online
    if online is not None and continued:  # a model saved by a replay: continue its online state exactly
        model = online.model  # the prior it started from (the segmenter's too)
    else:  # a fresh online model; a saved state with other estimator settings starts from the learnt model
        online = OnlineModel(model, config.online, estimator=estimator)
        if state is not None:
            logger.info(
                "%s: its online state has other estimator settings; starting from its learnt model",
                config.model,
            )
    idle = idle_link_groups(config, online)  # said by the command line (cmd_replay), kept on the pipeline
    seg_cfg = config.segmenter
    decoder, csv_profile = None, None
    # the mass of rows without one: the log's column > --mass > the model's own vehicle (never the profile's)
    mass = config.mass_kg if config.mass_kg is not None else model.vehicle.driving_mass_kg
    if profile_kind(config.decoder.profile) == "csv":
        if config.decoder.dbc:
            raise InputError(f"profile {config.decoder.profile} is for CSV logs: it takes no DBC")
        csv_profile = load_csv_profile(config.decoder.profile).with_defaults(mass_kg=mass)
        seg_cfg = replace(seg_cfg, max_gap_s=csv_profile.max_gap_s)
    else:
        decoder = config.decoder.build(mass_kg=mass)
    if config.max_gap_s is not None:
        seg_cfg = replace(seg_cfg, max_gap_s=config.max_gap_s)
    segmenter = Segmenter(seg_cfg, TraceModel.from_model(model))
    tracker = OnlineTracker(online)
    # the structure term's sums were learnt from this online model's own trips predicted ahead: continued, go on
    if continued:
        tracker.resume_structure(learnt)
    pipe = CanPipeline(decoder, segmenter, tracker, csv_profile)
    pipe.continued = continued
    pipe.idle_link_groups = idle
    return pipe


def idle_link_groups(config: ReplayConfig, online: OnlineModel) -> str | None:
    """Why link groups asked for by name (``--link-groups``) are not learnt, or None: the ``warmup`` and ``taper``
    groups are in the state only for a vehicle with a cabin warm-up or a SOC taper."""
    from gbe_filters.filters.imm import DEFAULT_LINK_GROUPS

    imm = config.online.imm
    asked = list(imm.get("link_groups", ())) if isinstance(imm, dict) else []
    have = getattr(online.estimators.get("main"), "link_terms", None)
    if (
        not asked or set(asked) == set(DEFAULT_LINK_GROUPS) or have is None
    ):  # the default: each where it applies
        return None
    idle = [g for g in asked if g not in have]
    if not idle:
        return None
    why = {"warmup": "no cabin warm-up", "taper": "no regeneration taper with the state of charge"}
    return f"link group(s) {', '.join(idle)} not learnt: the vehicle has " + " and ".join(
        why.get(g, "nothing for it") for g in idle
    )


def _group_text(name: str, g: dict[str, Any]) -> str:
    """One learnt correction group for the text summary: a scale, an added power or an added fraction."""
    if "scale" in g:
        return f"{name} x{g['scale']:.3f}"
    if "added_fraction" in g:
        return f"{name} {g['added_fraction']:+.3f}"
    return f"{name} {g['added_w']:+.0f} W"


def summarize(
    segmenter: Segmenter,
    tracker: OnlineTracker,
    decoder: CanDecoder | None = None,
    line_stats: LineStats | None = None,
) -> dict[str, Any]:
    """The summary of an estimating run: segmentation, estimation (and decoding, when frames were decoded).

    The first keys are the ones every command reports (``distance_m``,
    ``energy_out_j``, ``segments``, ``segments_updated``, ``theta`` ...), then
    the error figures, the counts by reason, and the decoder's counts.
    """
    sc, tot, online = segmenter.counts, segmenter.totals, tracker.online
    traced = segmenter.trace is not None
    # a trace-integrated segment updates whether steady or not: the segmenter's reasons are labels then;
    # with --unsteady drop they are segments dropped before the estimator (no row, no prediction)
    dropping = segmenter.config.unsteady == "drop"
    dropped = {k: v for k, v in sc.rejected.items() if v} if dropping else {}
    labels = {k: v for k, v in sc.rejected.items() if k != "nonfinite"} if traced and not dropping else {}
    rejected_by = {
        **{k: v for k, v in sc.rejected.items() if k not in labels and k not in dropped},
        **{f"estimator_{k}": v for k, v in online.skipped.items()},
    }
    rejected_by["estimator_rejected"] = tracker.status.get("rejected", 0)
    model = online.current_model()
    out: dict[str, Any] = {}
    if decoder is not None:
        ds = decoder.stats
        out.update(
            {
                "frames": ds.frames,
                "frames_decoded": ds.frames_decoded,
                "bad_lines": (line_stats or LineStats()).to_dict(),
            }
        )
    out.update(
        {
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
        }
    )
    out.update(tracker.errors())
    out["consistency"] = tracker.consistency_report()
    out["outside_ranges"] = {
        "segments": tracker.reasons.get("out_of_range", 0),
        "by_field": {
            k: {"segments": v, "range": list(online.ranges[k])} for k, v in sorted(tracker.outside.items())
        },
    }
    out.update(
        {
            "segments_rejected_by": rejected_by,
            "segments_flagged": labels,
            "segments_dropped": dropped,
            "segments_broken_by_gaps": sc.broken,
            "samples_nonfinite": sc.samples_nonfinite,
            "samples_out_of_range": sc.samples_out_of_range,
            "time_gaps": {"count": sc.gaps, "total_s": sc.gap_s},
            "partial_segment": segmenter.partial(),
            "estimator": online.estimator,
            "saturation": online.config.saturation,
            "prior_rel_std": online.config.prior_rel_std,
            "segment_m": segmenter.config.segment_m,
            "regressor": segmenter.config.regressor if traced else "mean-speed",
            "vehicle": online.model.vehicle.name,
        }
    )
    hv = tracker.hvac  # measured HVAC/aux power is a known input; where it is not, the model's law is used
    n_meas, n_part, n_law = hv["segments_measured"], hv["segments_partly_measured"], hv["segments_model_law"]
    source = (
        "measured" if n_meas and not (n_part or n_law) else "model law" if not (n_meas or n_part) else "mixed"
    )
    # complete: False when resumed from a checkpoint older than this report (counted since the resume)
    out["hvac"] = {"source": source, **hv, "complete": tracker.hvac_complete}
    if tracker.trips:
        out["trips"] = tracker.trip_summaries(tot)
        out["trip_ahead"] = tracker.trip_ahead_report(out["trips"])
    st = online.stats()  # the learnt noise; the imm's group scales and the groups the data cannot inform
    out.update(
        {
            "noise": st["noise"],
            "unobservable_groups": st["unobservable_groups"],
            "correction_groups": st["estimators"]["main"].get("groups"),
        }
    )
    if decoder is not None:
        ds = decoder.stats
        out.update(
            {
                "frames_unknown": ds.frames_unknown,
                "frames_unused": ds.frames_unused,
                "samples": ds.samples,
                "samples_waiting": ds.samples_waiting,
                "samples_stale": ds.samples_stale,
                "signals": ds.to_dict()["signals"],
                "profile": decoder.profile.name,
            }
        )
    return out


def text_summary(s: dict[str, Any]) -> str:
    """Human-readable lines of a :func:`summarize` dict."""
    err, erw = s.get("mean_abs_rel_error"), s.get("mean_abs_rel_error_after_warmup")
    lines = []
    if "frames" in s:
        bad = s["bad_lines"]
        lines.append(
            f"frames {s['frames']} (decoded {s['frames_decoded']}, unknown id {s['frames_unknown']}), "
            f"bad lines {bad['total']}"
            + (
                " (" + ", ".join(f"{k} {v['count']}" for k, v in bad["kinds"].items()) + ")"
                if bad["total"]
                else ""
            )
        )
    if s.get("profile_auto"):
        lines.append(f"profile {s.get('profile')} (chosen from the logs' header: --profile auto)")
    lines += [
        f"distance {s['distance_m'] / 1000:.3f} km, net battery energy {s['energy_out_j'] / 3.6e6:.4f} kWh "
        f"(regen {s['regen_j'] / 3.6e6:.4f} kWh)",
        (
            f"segments {s['segments']} (predicted by the frozen prior (--estimator none), none updated"
            if s.get("estimator") == "none"
            else f"segments {s['segments']} (updated {s['segments_updated']}, rejected {s['segments_rejected']}"
        )
        + (f", extrapolated {s['segments_extrapolated']}" if s.get("segments_extrapolated") else "")
        + "".join(f", {v} {k} (a label)" for k, v in (s.get("segments_flagged") or {}).items() if v)
        + "".join(f", {v} {k} dropped" for k, v in (s.get("segments_dropped") or {}).items() if v)
        + ")",
        "mean |rel error| "
        + ("n/a" if err is None else f"{100 * err:.2f}%")
        + ", after warm-up "
        + ("n/a" if erw is None else f"{100 * erw:.2f}%")
        + (
            "" if s.get("wape") is None else f"; WAPE {100 * s['wape']:.2f}% (sum |pred - meas| / sum |meas|)"
        ),
    ]
    trips = s.get("trips") or []
    if len(trips) > 1:
        later = [t for t in trips[1:] if t["segments_compared"]]
        m = sum(t["measured_j"] for t in later)
        p = sum(t["predicted_j"] for t in later)
        errs = [abs(t["trip_error"]) for t in later if t["trip_error"] is not None]
        if errs and m:
            lines.append(
                f"trips {len(trips)}: after the first, mean |trip error| {100 * sum(errs) / len(errs):.2f}%, "
                f"energy-weighted {100 * sum(abs(t['predicted_j'] - t['measured_j']) for t in later) / sum(abs(t['measured_j']) for t in later):.2f}%, "
                f"total bias {100 * (p / m - 1):+.2f}%"
            )
    groups = s.get("correction_groups")
    if groups:
        lines.append(
            "correction "
            + ", ".join(_group_text(g, v) for g, v in groups.items())
            + (
                f"; not observable here (the data told less than the prior; they move only with the others): "
                f"{', '.join(s['unobservable_groups'])}"
                if s.get("unobservable_groups")
                else ""
            )
        )
    if s.get("noise"):
        lines.append(f"segment noise {100 * s['noise']['rel']:.2f}% ({s['noise']['model']})")
    ta = s.get("trip_ahead")
    if ta and ta.get("trips") and ta.get("energy_weighted_error") is not None:
        lines.append(
            f"trips predicted ahead (before they start, nothing learnt inside), {ta['trips']} after the first: "
            f"energy-weighted error {100 * ta['energy_weighted_error']:.1f}%, bias {100 * ta['bias']:+.1f}%, "
            f"90% interval covers {100 * ta['coverage_90']:.0f}%"
            + (
                f", median error {100 * ta['median_error_1kwh']:.1f}% over the {ta['trips_1kwh']} trips >= 1 kWh"
                if ta.get("median_error_1kwh") is not None
                else ""
            )
        )
    c = s.get("consistency")
    if c and c.get("segments"):
        lines.append(
            f"predictive std (parameters + segment noise), {c['over']}: the 90% interval covers "
            f"{100 * c['coverage_90']:.1f}% of {c['segments']} segments, mean NIS {c['nis_mean']:.2f} (nominal 1)"
            + (
                ", innovations' autocorrelation at lags 1-3 "
                + ", ".join(f"{r:.2f}" for r in c["innovation_autocorrelation"])
                + " (nominal 0; in the trips' variance)"
                if any(c.get("innovation_autocorrelation") or ())
                else ""
            )
            + ("  -- WARNING: inconsistent (coverage outside 80-97%)" if c["consistent"] is False else "")
        )
    hv = s.get("hvac")
    if hv and hv["segments_measured"] + hv["segments_partly_measured"] + hv["segments_model_law"]:
        part = hv["segments_partly_measured"]
        lines.append(
            f"HVAC and auxiliaries: measured (a known input) in {hv['segments_measured']} segments "
            f"({hv['measured_j'] / 3.6e6:.3f} kWh)"
            + (f", in part of {part}" if part else "")
            + f", the model's law in {hv['segments_model_law']}"
            + ("" if hv.get("complete", True) else " (since the resume)")
        )
    fixed: dict[str, int] = {}
    for lg in s.get("logs") or []:
        for k, v in ((lg.get("sample_flags") or {}).get("kinds") or {}).items():
            fixed[k] = fixed.get(k, 0) + int(v["count"])
    if fixed:
        lines.append(
            "rows kept with a corrected speed: "
            + ", ".join(f"{k} {v}" for k, v in fixed.items())
            + " (gbe_filters.drivers.plausibility)"
        )
    o = s.get("outside_ranges") or {}
    if o.get("segments"):
        lines.append(
            f"outside the model's ranges: {o['segments']} segments ("
            + ", ".join(
                f"{k} {v['range'][0]:g}..{v['range'][1]:g}: {v['segments']}" for k, v in o["by_field"].items()
            )
            + "), predicted, not learnt from"
        )
    if trips:
        lines += trip_table(trips)
    for key, what in (("saved_model", "updated model"), ("plot", "plot")):
        if s.get(key):
            lines.append(f"{what} written to {s[key]}")
    return "\n".join(lines)


def trip_table(trips: list[dict[str, Any]]) -> list[str]:
    """Per trip: km, kWh and Wh/km driven, the energy predicted before the trip and its error (text lines).

    ``measured`` and ``ahead`` are over the trip's complete segments (``measured_j``, ``predicted_ahead_j``);
    km and kWh over everything driven (``distance_m``, ``energy_out_j``).
    """
    w = max(len("trip"), *(len(str(t["log"])) for t in trips))
    out = [
        f"{'trip':<{w}}  {'km':>7}  {'kWh':>7}  {'Wh/km':>6}  {'measured':>8}  {'ahead':>7}  {'error':>7}  (kWh)"
    ]
    for t in trips:
        km, kwh = t["distance_m"] / 1000.0, t["energy_out_j"] / 3.6e6
        m, p = t.get("measured_j"), t.get("predicted_ahead_j")
        err = f"{100 * (p / m - 1):+.1f}%" if p is not None and m else "-"
        out.append(
            f"{str(t['log']):<{w}}  {km:7.2f}  {kwh:7.3f}  "
            + (f"{1000 * kwh / km:6.0f}" if km > 0.05 else f"{'-':>6}")
            + f"  {(m or 0.0) / 3.6e6:8.3f}  "
            + (f"{p / 3.6e6:7.3f}" if p is not None else f"{'-':>7}")
            + f"  {err:>7}"
        )
    return out
