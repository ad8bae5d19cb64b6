"""The one validator of numbers given by a user: finite, within bounds, one-line error naming the value.

Every setting of the library (forgetting factors, saturation, variance bounds,
grade windows, ...) goes through :func:`number`, so each refusal reads the
same way::

    >>> number(1.5, "forgetting", lo=0.0, hi=1.0, lo_open=True)
    Traceback (most recent call last):
    ...
    gbe_filters.errors.InputError: forgetting must be in (0, 1], got 1.5

No numpy: the command line's argument types use it before anything heavy is imported.
"""

from __future__ import annotations

import math
from typing import Any

from gbe_filters.errors import InputError


def describe(
    lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False
) -> str:
    """What :func:`number` asks for, in words: ``a finite number``, ``a finite number > 0``, ``in (0, 1]`` ..."""
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"a finite number {'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"a finite number {'<' if hi_open else '<='} {hi:g}"
    return "a finite number"


def number(
    x: Any,
    name: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    must: str | None = None,
) -> float:
    """``x`` as a finite float within ``[lo, hi]`` (open ends as asked).

    Parameters
    ----------
    x : object
        The value: an int or float (numpy scalars too); strings and booleans are refused.
    name : str
        Its name in the error message.
    lo, hi : float, optional
        Bounds (None: unbounded on that side).
    lo_open, hi_open : bool
        Exclude the bound itself.
    must : str, optional
        The requirement in words, when :func:`describe` does not say it well
        (e.g. ``">= 1 (a multiple of the prior variance)"``).

    Raises
    ------
    InputError
        ``"{name} must be {requirement}, got {x!r}"``.
    """
    want = must or describe(lo, hi, lo_open=lo_open, hi_open=hi_open)
    try:
        v = math.nan if isinstance(x, bool | str | bytes) else float(x)  # "5" and True are not numbers here
    except (TypeError, ValueError, OverflowError):
        v = math.nan
    ok = (
        math.isfinite(v)
        and (lo is None or (v > lo if lo_open else v >= lo))
        and (hi is None or (v < hi if hi_open else v <= hi))
    )
    if not ok:
        raise InputError(f"{name} must be {want}, got {x!r}")
    return v


def optional_number(x: Any, name: str, **bounds: Any) -> float | None:
    """As :func:`number` (same keywords), and ``None`` is allowed and returned: a setting that can be off."""
    if x is None:
        return None
    must = bounds.pop("must", None) or describe(**bounds)
    return number(x, name, must=f"{must} or None", **bounds)


def count(x: Any, name: str) -> int:
    """A whole number >= 1 (an int, or a float with no fraction); :class:`InputError` otherwise (:func:`number`'s)."""
    v = number(x, name, lo=1.0, must="a whole number >= 1")
    if not v.is_integer():
        raise InputError(f"{name} must be a whole number >= 1, got {x!r}")
    return int(v)
