"""Argument types of the ``gbe`` command line: every option value is checked here, in one place.

Each function is an argparse ``type=``: it returns the parsed value or raises
:class:`argparse.ArgumentTypeError`, which argparse turns into one line on
stderr and exit code 2.

Values that start with ``-`` (SUMO edge ids): SUMO names the opposite
direction of an OSM way by a leading minus (``-7990940#3``, 44 % of
Braunschweig's car edges).  argparse takes such a token for an option, so
``--from -7990940#3`` failed with "expected one argument".  Options whose
``type`` is one of the types marked ``accepts_dash`` take such values in the
space form as well as in the ``=`` form: :func:`accept_dash_values` makes a
parser rewrite ``--from -X`` into ``--from=-X`` before parsing, for exactly
those options, unless ``-X`` is itself one of the parser's options.  One
mechanism for every command.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence


def _number(text: str) -> float:
    if len(text) > 100:
        raise argparse.ArgumentTypeError(f"not a number: {text[:30]!r}...")
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return x


def finite_float(text: str) -> float:
    """A finite number."""
    return _number(text)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    x = _number(text)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return x


def nonneg_float(text: str) -> float:
    """A finite number >= 0."""
    x = _number(text)
    if x < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return x


MAX_COUNT = 10**9
"""Upper bound of every count option (segments, points, frames, steps ...): beyond it a run cannot finish."""


def _integer(text: str, lo: int, hi: int) -> int:
    t = text.strip()
    if len(t) > 20:  # int() of a 100,000-digit string is slow and pointless
        raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi}], got {text[:30]!r}...")
    try:
        x = int(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not lo <= x <= hi:
        raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi}], got {text!r}")
    return x


def positive_int(text: str) -> int:
    """An integer in [1, :data:`MAX_COUNT`]."""
    return _integer(text, 1, MAX_COUNT)


def nonneg_int(text: str) -> int:
    """An integer in [0, :data:`MAX_COUNT`]."""
    return _integer(text, 0, MAX_COUNT)


def count_between(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type for an integer in [lo, hi]."""

    def parse(text: str) -> int:
        return _integer(text, lo, hi)

    parse.__name__ = f"integer_{lo}_{hi}"
    return parse


def seed(text: str) -> int:
    """A random seed: an integer 0 <= s < 2**32 (what numpy and SUMO accept)."""
    return _integer(text, 0, 2**32 - 1)


def workers(text: str) -> int:
    """A worker-process count: 1 .. 4 x the machine's CPUs (more only queue and exhaust memory)."""
    import os

    cap = 4 * (os.cpu_count() or 1)
    return _integer(text, 1, cap)


def float_between(lo: float, hi: float, what: str = "") -> Callable[[str], float]:
    """An argparse type for a finite number in [lo, hi] (``what``: the unit, for the message)."""

    def parse(text: str) -> float:
        x = _number(text)
        if not lo <= x <= hi:
            unit = f" {what}" if what else ""
            raise argparse.ArgumentTypeError(f"must be in [{lo:g}, {hi:g}]{unit}, got {text!r}")
        return x

    parse.__name__ = f"number_{lo:g}_{hi:g}"
    return parse


def fraction(text: str) -> float:
    """A fraction in [0, 1]."""
    x = _number(text)
    if not 0.0 <= x <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text!r}")
    return x


def duration(text: str) -> float:
    """A duration in seconds: finite, > 0, at most a year."""
    x = _number(text)
    if not 0.0 < x <= 366 * 86400.0:
        raise argparse.ArgumentTypeError(f"must be a duration in (0, 3.2e7] s, got {text!r}")
    return x


def segment_length(text: str) -> float:
    """``--segment-m``: a length in :data:`gbe_filters.drivers.segmenter.SEGMENT_M_RANGE` (1 m .. 100 km)."""
    from gbe_filters.drivers.segmenter import SEGMENT_M_RANGE

    return float_between(*SEGMENT_M_RANGE, "m")(text)


SPEED_RANGE = (1e-3, 1e4)
"""Playback speed factors accepted besides 0 (unpaced)."""


temperature_c = float_between(-80.0, 100.0, "degC")
"""An ambient temperature in degC (-80 .. 100)."""
mass_kg = float_between(50.0, 100_000.0, "kg")
"""A vehicle mass in kg (50 .. 100,000)."""
wind_speed = float_between(0.0, 100.0, "m/s")
"""An (unsigned) wind speed in m/s (0 .. 100)."""
distance_m = float_between(0.0, 1e7, "m")
"""A distance or radius in m (0 .. 10,000 km)."""
time_budget = float_between(1e-3, 1e7, "s")
"""A time budget in s."""
power_w = float_between(0.0, 1e9, "W")
"""A power limit in W (0 .. 1 GW)."""
speed_ms = float_between(0.0, 150.0, "m/s")
"""A vehicle speed in m/s (0 .. 150)."""
noise_fraction = float_between(0.0, 10.0)
"""A relative noise level (0 .. 10)."""
step_s = float_between(1e-3, 60.0, "s")
"""A simulation step length in s."""
gap_s = float_between(1e-3, 3600.0, "s")
"""A time-gap limit in s (the segmenter's ``max_gap_s`` range)."""

depart_s = float_between(0.0, 7 * 86400.0, "s")
"""A departure on a net's simulation clock (at most a week)."""


def playback_speed(text: str) -> float:
    """A playback speed factor: 0 (as fast as possible) or in [1e-3, 1e4]."""
    x = _number(text)
    if x != 0 and not SPEED_RANGE[0] <= x <= SPEED_RANGE[1]:
        raise argparse.ArgumentTypeError(
            f"must be 0 (unpaced) or in [{SPEED_RANGE[0]:g}, {SPEED_RANGE[1]:g}], got {text!r}"
        )
    return x


def fraction_open(text: str) -> float:
    """A forgetting factor: a number in (0, 1]."""
    x = _number(text)
    if not 0.0 < x <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text!r}")
    return x


def saturation(text: str) -> float | None:
    """A saturation fraction >= 0, or ``off``/``none`` (no saturation); checked like the library does."""
    if text.strip().lower() in ("off", "none"):
        return None
    from gbe_filters.errors import InputError
    from gbe_filters.filters.settings import check_saturation

    try:
        return check_saturation(_number(text))
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def link_groups(text: str) -> tuple[str, ...]:
    """``kinetic,regen,base,warmup,taper`` (any subset, comma-separated) or ``none``: the ``imm`` estimator's link groups."""
    from gbe_filters.filters.imm import LINK_TERMS

    t = text.strip().lower()
    if t == "none":
        return ()
    names = tuple(x.strip() for x in t.split(",") if x.strip())
    bad = [x for x in names if x not in LINK_TERMS]
    if not names or bad or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(
            f"give link groups among {', '.join(LINK_TERMS)} (comma-separated, each once) "
            f"or none, got {text[:60]!r}"
        )
    return names


def _accepts_dash(fn: Callable) -> Callable:
    fn.accepts_dash = True  # type: ignore[attr-defined]
    return fn


@_accepts_dash
def edge_id(text: str) -> str:
    """argparse type: one SUMO edge id (may start with ``-``)."""
    text = text.strip()
    if not text:
        raise argparse.ArgumentTypeError("empty edge id")
    return text


@_accepts_dash
def edge_list(text: str) -> str:
    """argparse type: edge ids separated by commas or spaces (the first may start with ``-``)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("empty route: give edge ids separated by commas or spaces")
    return text


@_accepts_dash
def coordinate_pair(text: str) -> tuple[float, float]:
    """argparse type: two finite numbers ``A,B`` (x,y in m or lon,lat in degrees; may be negative)."""
    parts = [p for p in text.replace(";", ",").split(",")]
    try:
        a, b = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers A,B, got {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise argparse.ArgumentTypeError(f"coordinates must be finite, got {text!r}")
    return a, b


def _dash_options(parser: argparse.ArgumentParser) -> set[str]:
    return {
        flag
        for action in parser._actions
        if getattr(action.type, "accepts_dash", False) and action.nargs in (None, "?")
        for flag in action.option_strings
    }


def join_dash_values(argv: Sequence[str], options: set[str], known: set[str]) -> list[str]:
    """``[..., OPT, -VALUE, ...]`` -> ``[..., OPT=-VALUE, ...]`` for OPT in ``options`` (not for known flags)."""
    out: list[str] = []
    it = iter(range(len(argv)))
    for i in it:
        tok = argv[i]
        if tok == "--":
            out.extend(argv[i:])
            break
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if tok in options and nxt is not None and nxt.startswith("-") and nxt not in known:
            out.append(f"{tok}={nxt}")
            next(it, None)
        else:
            out.append(tok)
    return out


def accept_dash_values(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Let ``parser``'s dash-accepting options (see the module docstring) take ``-VALUE`` after a space."""
    original = parser.parse_known_args

    def parse_known_args(args=None, namespace=None):
        import sys

        argv = list(sys.argv[1:] if args is None else args)
        argv = join_dash_values(argv, _dash_options(parser), set(parser._option_string_actions))
        return original(argv, namespace)

    parser.parse_known_args = parse_known_args  # type: ignore[method-assign]
    return parser
