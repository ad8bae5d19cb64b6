"""Command-line options and construction of the CAN pipeline, shared by ``gbe replay`` and ``gbe stream``."""

from __future__ import annotations

import argparse
import math
import os
from typing import Any


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return x


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        x = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if x < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return x


def saturation_arg(text: str) -> float | None:
    """argparse type: a fraction > 0, or ``off``."""
    if text.lower() in ("off", "none"):
        return None
    return positive_float(text)


def add_pipeline_args(p: argparse.ArgumentParser) -> None:
    """Options of the decode -> segment -> estimate chain."""
    p.add_argument("--profile", required=True, help="signal profile: bundled name (gbe-sim, leaf-ze1) or .toml path")
    p.add_argument("--dbc", action="append", default=None, metavar="FILE",
                   help="DBC file (repeat for several buses); default: the profile's DBCs")  # fmt: skip
    p.add_argument("--model", default=None, help="model file (default: the bundled trained model)")
    p.add_argument("--estimator", choices=("rls", "kf", "kf-rw"), default="rls", help="online estimator (default rls)")
    p.add_argument("--forgetting", type=positive_float, default=None, help="forgetting factor lambda (default 0.9999)")
    p.add_argument("--saturation", type=saturation_arg, default=0.1,
                   help="+-fraction of the prior each sub-parameter may move, or 'off' (default 0.1)")  # fmt: skip
    p.add_argument("--segment-m", type=positive_float, default=500.0, help="segment length in m (default 500)")
    p.add_argument("--max-speed-range", type=positive_float, default=0.6,
                   help="segments with (v_max - v_min) / v_mean above this are unsteady (default 0.6)")  # fmt: skip
    p.add_argument("--unsteady", choices=("flag", "drop"), default="flag",
                   help="flag unsteady segments (predicted, not used to update) or drop them")  # fmt: skip
    p.add_argument("--no-ke-correction", action="store_true", help="do not correct segment energy for kinetic-energy change")
    p.add_argument("--checkpoint", default=None, metavar="FILE", help="save estimator state and position here (atomically)")
    p.add_argument("--checkpoint-every", type=positive_int, default=10, metavar="N",
                   help="checkpoint after every N completed segments (and at exit; default 10)")  # fmt: skip
    p.add_argument("--resume", action="store_true", help="continue from --checkpoint FILE")
    p.add_argument("--json", action="store_true", help="print one JSON summary object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress output on stderr")


def settings_of(args: argparse.Namespace) -> dict[str, Any]:
    """The options a checkpoint must agree with to be resumed."""
    return {
        "profile": args.profile,
        "dbc": [os.path.abspath(x) for x in (args.dbc or [])],
        "model": None if args.model is None else os.path.abspath(args.model),
        "estimator": args.estimator,
        "forgetting": args.forgetting,
        "saturation": args.saturation,
        "segment_m": args.segment_m,
        "max_speed_range": args.max_speed_range,
        "unsteady": args.unsteady,
        "ke_correction": not args.no_ke_correction,
        "csv_out": getattr(args, "out", None) is not None,  # resuming must not silently start a CSV half-way
    }


def load_model_arg(path: str | None):
    """The model of ``--model`` or the bundled default."""
    from gbe_filters.greybox import GreyBoxModel

    return GreyBoxModel.load(path) if path else GreyBoxModel.default()


def build_pipeline(args: argparse.Namespace):
    """A fresh :class:`gbe_filters.replay.pipeline.CanPipeline` from parsed options."""
    from gbe_filters.drivers.can_decode import CanDecoder
    from gbe_filters.drivers.can_profile import load_dbcs, load_profile, resolve_dbc_paths
    from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig

    from gbe_filters.online import OnlineModel

    from .pipeline import CanPipeline, OnlineTracker

    if args.resume and not args.checkpoint:
        from gbe_filters.errors import CommandError

        raise CommandError("--resume needs --checkpoint FILE")
    profile = load_profile(args.profile)
    dbcs = load_dbcs(resolve_dbc_paths(profile, args.dbc))
    decoder = CanDecoder(profile, dbcs)
    seg = Segmenter(SegmenterConfig(segment_m=args.segment_m, max_speed_range=args.max_speed_range,
                                    unsteady=args.unsteady, ke_correction=not args.no_ke_correction))  # fmt: skip
    model = load_model_arg(args.model)
    kw: dict[str, Any] = {"saturation": args.saturation}
    if args.forgetting is not None:
        kw["forgetting"] = args.forgetting
    online = OnlineModel(model, estimator=args.estimator, **kw)
    return CanPipeline(decoder, seg, OnlineTracker(online))


def text_summary(s: dict[str, Any]) -> str:
    """Human-readable summary lines."""
    bad = s["bad_lines"]
    err = s.get("mean_abs_rel_error")
    erw = s.get("mean_abs_rel_error_after_warmup")
    lines = [
        f"frames {s['frames']} (decoded {s['frames_decoded']}, unknown id {s['frames_unknown']}), "
        f"bad lines {bad['total']}" + (f" {({k: v['count'] for k, v in bad['kinds'].items()})}" if bad["total"] else ""),
        f"distance {s['distance_m'] / 1000:.3f} km, net battery energy {s['energy_out_j'] / 3.6e6:.4f} kWh "
        f"(regen {s['regen_j'] / 3.6e6:.4f} kWh)",
        f"segments {s['segments']} (updated {s['segments_updated']}, rejected {s['segments_rejected']})",
        "mean |rel error| " + ("n/a" if err is None else f"{100 * err:.2f}%")
        + ", after warm-up " + ("n/a" if erw is None else f"{100 * erw:.2f}%"),
    ]  # fmt: skip
    return "\n".join(lines)
