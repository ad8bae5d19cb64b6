"""A per-user cache of derived files: compiled road networks, fitted vehicle models.

What is cached is always something the toolbox can rebuild from its inputs,
so a cache entry is only a shortcut: its key is the SHA-256 of everything the
result depends on -- the input file's *content* (not its name or time), the
options, and the source code of the modules that compute it (:func:`code_hash`)
-- so an edited input, another option or a new version of the code never
reads an old entry.  Entries are written atomically; one that cannot be read
(truncated, another format) is rebuilt and replaced, with a debug message.

Where: ``$GBE_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/gbe-filters``, else
``~/.cache/gbe-filters``.  ``GBE_CACHE_DIR=off`` (or ``0``, ``none``, the
empty string) turns the cache off; the commands' ``--no-cache`` does the same
for one run.  Deleting the directory is always safe.
"""

from __future__ import annotations

import hashlib
import importlib.util
import logging
import os
from collections.abc import Iterable
from functools import cache
from pathlib import Path

logger = logging.getLogger(__name__)

ENV_VAR = "GBE_CACHE_DIR"
_OFF = {"", "0", "off", "none", "no", "false"}


def cache_dir(kind: str) -> Path | None:
    """The directory for cache entries of ``kind`` (created), or None when the cache is off or unusable."""
    env = os.environ.get(ENV_VAR)
    if env is not None:
        if env.strip().lower() in _OFF:
            return None
        root = Path(env).expanduser()
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        root = (Path(xdg) if xdg else Path.home() / ".cache") / "gbe-filters"
    d = root / kind
    try:
        d.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError as exc:
        logger.debug("cache off: cannot create %s (%s)", d, exc)
        return None
    return d if os.access(d, os.W_OK | os.X_OK) else None


@cache
def code_hash(modules: tuple[str, ...]) -> str:
    """SHA-256 over the source files of ``modules`` (a package counts with all its ``.py`` files)."""
    h = hashlib.sha256()
    for name in modules:
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None:
            h.update(f"{name}:missing".encode())
            continue
        origin = Path(spec.origin)
        files = sorted(origin.parent.rglob("*.py")) if origin.name == "__init__.py" else [origin]
        for f in files:
            h.update(str(f.relative_to(origin.parent)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def cache_key(*parts: str | bytes, modules: Iterable[str] = ()) -> str:
    """SHA-256 hex of the parts (each length-prefixed) and of the code of ``modules``."""
    h = hashlib.sha256()
    for p in (*parts, code_hash(tuple(modules))):
        b = p.encode() if isinstance(p, str) else p
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()
