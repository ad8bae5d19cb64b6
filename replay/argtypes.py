"""Argument types of the ``gbe`` command line: every numeric option is checked here, in one place.

Each function is an argparse ``type=``: it returns the parsed value or raises
:class:`argparse.ArgumentTypeError`, which argparse turns into one line on
stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import math


def _number(text: str) -> float:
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


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        x = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if x < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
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
    from gbe_filters.filters.registry import check_saturation

    try:
        return check_saturation(_number(text))
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
