"""Exception types raised at the library boundary.

Every error a user can cause derives from :class:`GbeError`, which is a
:class:`ValueError`, so callers may catch either. The CLI turns any of them into
a one-line message and exit code 2.
"""

from __future__ import annotations


class GbeError(ValueError):
    """Base class for all user-facing errors of gbe-filters."""


class InputError(GbeError):
    """Invalid numerical input: bad shape, NaN/inf, speed <= 0, out of range."""


class ModelFileError(GbeError):
    """A model file that is missing, malformed or of an unknown schema version."""
