"""Command-line options of the estimating pipeline, and the typed configuration built from them.

Shared by ``gbe replay``, ``gbe stream`` and ``gbe fleet`` (``gbe sumo`` uses
:func:`add_estimator_args` and :func:`online_config_from_args`).  The library
never sees argparse: :func:`replay_config_from_args` is where the options
become a :class:`~gbe_filters.replay.config.ReplayConfig`.
"""

from __future__ import annotations

import argparse
from typing import Any

from gbe_filters.model.parameters import UNIT_DISTANCE_M

from .argtypes import (
    fraction_open,
    gap_s,
    link_groups,
    mass_kg,
    positive_float,
    positive_int,
    saturation,
    segment_length,
)

LINK_DEFAULT = (
    "kinetic,regen,base,warmup,taper; warmup and taper only for a vehicle with a cabin warm-up or a SOC taper"
)


def add_estimator_args(
    p: argparse.ArgumentParser | Any, saturation_default: Any = 0.1, link_default: str = LINK_DEFAULT
) -> None:
    """``--model``, ``--estimator``, ``--forgetting``, ``--saturation``, ``--link-groups``."""
    from gbe_filters.filters.registry import describe_kinds
    from gbe_filters.filters.settings import DEFAULT_KIND

    kinds = describe_kinds()
    p.add_argument("--model", default=None, help="model file (default: the bundled trained model)")
    p.add_argument(
        "--estimator",
        choices=tuple(kinds),
        default=DEFAULT_KIND,
        help=f"online estimator (default {DEFAULT_KIND}): "
        + "; ".join(f"{k}: {v}" for k, v in kinds.items()),
    )
    p.add_argument(
        "--forgetting",
        type=fraction_open,
        default=None,
        help="forgetting factor lambda in (0, 1] (default 0.9999)",
    )
    p.add_argument(
        "--saturation",
        type=saturation,
        default=saturation_default,
        help="+-fraction of the prior each sub-parameter may move, or 'off' (default 0.1)",
    )
    p.add_argument(
        "--link-groups",
        type=link_groups,
        default=None,
        metavar="LIST|none",
        help="imm: link groups learnt from trace-integrated segments, any of kinetic,regen,base,warmup,taper or none "
        f"(default {link_default})",
    )


def add_segmenter_args(p: argparse.ArgumentParser | Any) -> None:
    """``--segment-m``, ``--max-speed-range``, ``--unsteady``."""
    p.add_argument(
        "--segment-m",
        type=segment_length,
        default=UNIT_DISTANCE_M,
        help=f"segment length in m, 1 .. 100000 (default {UNIT_DISTANCE_M:g}, the model's unit distance)",
    )
    p.add_argument(
        "--max-speed-range",
        type=positive_float,
        default=0.6,
        help="segments with (v_max - v_min) / v_mean above this are unsteady (default 0.6)",
    )
    p.add_argument(
        "--unsteady",
        choices=("flag", "drop"),
        default="flag",
        help="flag unsteady segments (a label for trace segments; mean-speed ones are then predicted, "
        "not used to update) or drop them",
    )
    p.add_argument(
        "--regressor",
        choices=("trace", "mean-speed"),
        default="trace",
        help="segment regressor: the model's power integrated along the speed trace (default) or the "
        "paper's mean-speed steady state",
    )


def add_pipeline_args(
    p: argparse.ArgumentParser, link_default: str = LINK_DEFAULT, *, live: bool = False
) -> None:
    """Options of the decode -> segment -> estimate chain, checkpoints and output (``live``: a bus's, whose
    frames need a CAN profile: no CSV profile, no choosing from a log's header)."""
    if live:
        p.add_argument(
            "--profile",
            default="gbe-sim",
            help="CAN signal profile: bundled gbe-sim (default) or leaf-ze1, or a .toml path",
        )
    else:
        p.add_argument(
            "--profile",
            default="auto",
            help="signal profile: a CAN profile (bundled gbe-sim, leaf-ze1) or a CSV profile for time-series "
            "logs (bundled leafspy, tum-i3), or a .toml path; auto (default): the CSV profile the logs' header "
            "(or header-less LeafSpy rows) matches -- CAN logs need theirs named",
        )
    p.add_argument(
        "--dbc",
        action="append",
        default=None,
        metavar="FILE",
        help="DBC file (repeat for several buses); default: the profile's DBCs",
    )
    add_estimator_args(p, link_default=link_default)
    p.add_argument(
        "--vehicle",
        default=None,
        metavar="NAME|FILE.toml|fastsim:NAME",
        help="the vehicle (gbe vehicles lists presets); without --model its model is fitted first with "
        "gbe fit's defaults (a few s; a FASTSim vehicle about a minute) and cached",
    )
    p.add_argument(
        "--mass",
        type=mass_kg,
        default=None,
        metavar="KG",
        help="vehicle mass where the log has none (default: the model's vehicle, kerb + a 75 kg driver)",
    )
    add_segmenter_args(p)
    p.add_argument(
        "--max-gap",
        type=gap_s,
        default=None,
        metavar="S",
        help="time gaps longer than this end a segment (default: the CSV profile's, else 5 s)",
    )
    p.add_argument(
        "--no-ke-correction",
        action="store_true",
        help="do not correct segment energy for kinetic-energy change (--regressor mean-speed; a "
        "trace-integrated segment carries each interval's kinetic energy in its regressor)",
    )
    p.add_argument(
        "--checkpoint",
        default=None,
        metavar="FILE",
        help="save estimator state and position here (atomically)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=positive_int,
        default=10,
        metavar="N",
        help="checkpoint after every N completed segments (and at exit; default 10)",
    )
    p.add_argument("--resume", action="store_true", help="continue from --checkpoint FILE")
    p.add_argument("--json", action="store_true", help="print one JSON summary object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress output on stderr")


def online_config_from_args(args: argparse.Namespace, **defaults: Any):
    """The :class:`~gbe_filters.filters.online.OnlineConfig` of the estimator options (``defaults`` fill unset ones)."""
    from gbe_filters.filters.online import OnlineConfig

    kw: dict[str, Any] = {"estimator": args.estimator, **defaults}
    if hasattr(args, "saturation"):
        kw["saturation"] = args.saturation
    if args.forgetting is not None:
        kw["forgetting"] = args.forgetting
    links = getattr(args, "link_groups", None)
    if links is not None:
        if args.estimator != "imm":
            from gbe_filters.errors import CommandError

            raise CommandError(f"--link-groups applies to --estimator imm, not {args.estimator}")
        kw["imm"] = {**(kw.get("imm") or {}), "link_groups": list(links)}
    return OnlineConfig(**kw)


def segmenter_config_from_args(args: argparse.Namespace, **extra: Any):
    """The :class:`~gbe_filters.drivers.segmenter.SegmenterConfig` of the segmenter options."""
    from gbe_filters.drivers.segmenter import SegmenterConfig

    return SegmenterConfig(
        segment_m=args.segment_m,
        max_speed_range=args.max_speed_range,
        unsteady=args.unsteady,
        regressor=args.regressor,
        **extra,
    )


def resolve_profile(profile: str, logs: list[str] | None) -> str:
    """``--profile auto``: the bundled CSV profile every log matches (:mod:`gbe_filters.drivers.csv_detect`);
    any other value as given.  CommandError for a CAN log, logs of two profiles or no logs to look at."""
    import os

    from gbe_filters.drivers.csv_detect import detect_csv_profile, looks_like_can_log
    from gbe_filters.errors import CommandError, ProfileError

    if profile != "auto":
        return profile
    files = [f for f in logs or () if os.path.isfile(f)]
    if not files or len(files) != len(logs or ()):
        raise CommandError("--profile auto needs log files to look at: name the profile (--profile NAME)")
    found: dict[str, str] = {}
    for f in files:
        try:
            found[f] = detect_csv_profile(f)
        except ProfileError:
            if looks_like_can_log(f):
                raise CommandError(
                    f"--profile auto: {f} is a CAN log: name its signal profile (bundled gbe-sim, leaf-ze1, "
                    "or a .toml with its DBC)"
                ) from None
            raise
    names = sorted(set(found.values()))
    if len(names) > 1:
        a, b = (next(f for f, n in found.items() if n == x) for x in names[:2])
        raise CommandError(
            f"--profile auto: the logs are of different profiles ({a}: {found[a]}, {b}: {found[b]}); "
            "replay them apart or name one"
        )
    return names[0]


def replay_config_from_args(args: argparse.Namespace):
    """The :class:`~gbe_filters.replay.config.ReplayConfig` of parsed pipeline options."""
    from gbe_filters.drivers.can_decode import DecoderConfig

    from .config import ReplayConfig

    args.profile = resolve_profile(args.profile, getattr(args, "logs", None))
    if args.no_ke_correction and args.regressor != "mean-speed":
        from gbe_filters.errors import CommandError

        raise CommandError(
            "--no-ke-correction applies to --regressor mean-speed: a trace-integrated segment (the default) "
            "carries each interval's kinetic energy in its regressor, there is no correction to leave out"
        )
    return ReplayConfig(
        decoder=DecoderConfig(profile=args.profile, dbc=tuple(args.dbc or ())),
        segmenter=segmenter_config_from_args(args, ke_correction=not args.no_ke_correction),
        online=online_config_from_args(args),
        model=args.model,
        vehicle=getattr(args, "vehicle", None),
        mass_kg=getattr(args, "mass", None),
        max_gap_s=getattr(args, "max_gap", None),
        chunk_bytes=getattr(args, "chunk_bytes", None) or (1 << 20),
    )


def checkpoint_settings(config: Any, args: argparse.Namespace) -> dict[str, Any]:
    """What a checkpoint must agree with: the configuration's settings, whether a CSV is written and whether
    a plot is drawn (its per-segment records are in the checkpoint only when it was made with ``--plot``)."""
    return {
        **config.settings(),
        "csv_out": getattr(args, "out", None) is not None,
        "plot": getattr(args, "plot", None) is not None,
    }


def check_resume(args: argparse.Namespace) -> None:
    """``--resume`` needs ``--checkpoint``."""
    if args.resume and not args.checkpoint:
        from gbe_filters.errors import CommandError

        raise CommandError("--resume needs --checkpoint FILE")
