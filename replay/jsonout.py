"""JSON on stdout that every JSON parser reads: non-finite numbers (NaN, +-inf) are written as ``null``.

Python's :func:`json.dumps` writes ``NaN`` and ``Infinity``, which are not JSON (RFC 8259); a summary
that holds one (a segment without a finite error, a validation point left out) would break the
reader of ``--json``.
"""

from __future__ import annotations

import json
import math
from typing import Any


def finite(obj: Any) -> Any:
    """``obj`` with every non-finite float (also numpy's) replaced by None, containers walked."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    if hasattr(obj, "dtype") and hasattr(obj, "tolist"):  # numpy scalars and arrays
        return finite(obj.tolist())
    return obj


def dumps(obj: Any, **kw: Any) -> str:
    """:func:`json.dumps` of :func:`finite` ``obj``; strict (raises on anything left non-finite)."""
    return json.dumps(finite(obj), allow_nan=False, **kw)
