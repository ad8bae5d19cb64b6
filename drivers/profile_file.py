"""Finding and reading profile files (TOML), shared by the CAN and the CSV signal profiles.

A profile is addressed by a bundled name (``gbe-sim``, ``leafspy``: the file
``gbe_filters/data/NAME.toml``) or by a path; a path that exists wins over a
bundled name.  Every failure is a one-line :class:`~gbe_filters.errors.ProfileError`.
"""

from __future__ import annotations

import logging
import os
import tomllib
from importlib import resources
from pathlib import Path

from gbe_filters.errors import ProfileError

logger = logging.getLogger(__name__)


def bundled_profile_path(name: str) -> Path:
    """Path of a bundled profile (``gbe-sim`` -> ``gbe_filters/data/gbe-sim.toml``)."""
    return Path(str(resources.files("gbe_filters.data").joinpath(f"{name}.toml")))


def find_profile(name_or_path: str | os.PathLike, bundled: tuple[str, ...]) -> Path:
    """The file of a profile given by path or by one of the ``bundled`` names."""
    s = os.fspath(name_or_path)
    path = Path(s)
    if not path.exists() and s in bundled:
        path = bundled_profile_path(s)
    if not path.exists():
        raise ProfileError(
            f"no such profile: {s} (bundled profiles: {', '.join(bundled)}; or give a .toml path)"
        )
    logger.debug("profile %s: %s", s, path)
    return path


def read_profile_text(path: Path, src: str) -> str:
    """The profile file's text (UTF-8); only a regular file of at most
    :data:`gbe_filters.files.fileio.MAX_SMALL_FILE_BYTES` is read."""
    from gbe_filters.files.fileio import read_limited

    raw = read_limited(path, "profile", ProfileError)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProfileError(f"{src}: profile is not UTF-8 text (byte {exc.start})") from None


def parse_toml(text: str, src: str) -> dict:
    """TOML text -> dict; invalid TOML is a :class:`~gbe_filters.errors.ProfileError` naming ``src``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{src}: not valid TOML ({str(exc).splitlines()[0]})") from None
    except RecursionError:
        raise ProfileError(f"{src}: not valid TOML (nested too deeply)") from None


def field_table(
    d: dict, src: str, top_keys: set[str], table: str, fields: tuple[str, ...], required: tuple[str, ...]
) -> dict:
    """Check a parsed profile's top-level keys and its field table (``[signals]``, ``[columns]``); return the table."""
    unknown = set(d) - top_keys
    if unknown:
        raise ProfileError(
            f"{src}: unknown key(s) {', '.join(sorted(unknown))} (expected {', '.join(sorted(top_keys))})"
        )
    t = d.get(table)
    if not isinstance(t, dict):
        raise ProfileError(f"{src}: a [{table}] table is required")
    bad = set(t) - set(fields)
    if bad:
        raise ProfileError(
            f"{src}: unknown field(s) {', '.join(sorted(bad))} in [{table}] (fields: {', '.join(fields)})"
        )
    missing = [f for f in required if f not in t]
    if missing:
        raise ProfileError(f"{src}: [{table}] lacks required field(s) {', '.join(missing)}")
    return t
