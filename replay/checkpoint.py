"""Crash-safe checkpoints of a replay or stream: estimator state + position, written atomically.

File layout (JSON)::

    {"format": "gbe-filters/checkpoint", "version": 1, "sha256": "<hex of payload>", "payload": {...}}

Writing: the new file goes to a temp file in the same directory, is fsync'ed,
the current checkpoint (if any) is hard-linked to ``FILE.prev``, then the temp
file is renamed over ``FILE`` and the directory fsync'ed.  A crash at any point
leaves ``FILE`` either the old or the new complete checkpoint, and ``FILE.prev``
the previous good one.  Reading checks the format, the version and the
SHA-256 of the payload, so a truncated or corrupted file is a clear
:class:`CheckpointError` (naming ``FILE.prev`` when it exists) -- it is never
overwritten by a failed resume.

Floats are written with ``repr`` precision (``json``), so a resumed run
continues bit-identically.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path

from gbe_filters.errors import CheckpointError

logger = logging.getLogger(__name__)

FORMAT = "gbe-filters/checkpoint"
VERSION = 1



def _digest(payload_text: str) -> str:
    return hashlib.sha256(payload_text.encode("utf-8")).hexdigest()


def prev_path(path: str | os.PathLike) -> Path:
    """Where the previous good checkpoint is kept."""
    p = Path(path)
    return p.with_name(p.name + ".prev")


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def save_checkpoint(path: str | os.PathLike, payload: dict) -> None:
    """Write ``payload`` atomically (temp + fsync + rename), keeping the previous file as ``.prev``."""
    from gbe_filters.atomic import AtomicWriter

    path = Path(path)
    body = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    text = f'{{"format":{json.dumps(FORMAT)},"version":{VERSION},"sha256":"{_digest(body)}","payload":{body}}}\n'
    if _is_good(path):  # keep the current good checkpoint as FILE.prev (never a corrupt one), atomically
        keep = prev_path(path)
        link_tmp = Path(str(keep) + ".tmp")
        try:
            link_tmp.unlink(missing_ok=True)
            os.link(path, link_tmp)
            os.replace(link_tmp, keep)
        except OSError:  # no hard links on this file system: copy instead
            keep.write_bytes(path.read_bytes())
    with AtomicWriter(path, compress=False) as w:
        w.write(text)
    logger.debug("checkpoint saved to %s (%d bytes)", path, len(text))
    _fsync_dir(path.parent if str(path.parent) else Path("."))


def _is_good(path: Path) -> bool:
    try:
        load_checkpoint(path)
    except CheckpointError:
        return False
    return True


def load_checkpoint(path: str | os.PathLike) -> dict:
    """Read and verify a checkpoint; raises :class:`CheckpointError` (one line) if unusable."""
    path = Path(path)
    prev = prev_path(path)
    hint = f"; the previous good checkpoint is {prev} (resume with --checkpoint {prev})" if prev.exists() else ""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(f"no checkpoint {path} to resume from{hint}") from None
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc.strerror or exc}{hint}") from None

    def bad(why: str) -> CheckpointError:
        return CheckpointError(f"checkpoint {path} is corrupt or truncated ({why}){hint}")

    try:
        d = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise bad("not UTF-8") from None
    except json.JSONDecodeError as exc:
        raise bad(f"JSON error at line {exc.lineno} column {exc.colno}") from None
    except RecursionError:
        raise bad("nested too deeply") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise bad("not a gbe-filters checkpoint")
    if d.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path}: unknown version {d.get('version')!r} (this version reads {VERSION})")
    payload = d.get("payload")
    if not isinstance(payload, dict):
        raise bad("no payload")
    body = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    if _digest(body) != d.get("sha256"):
        raise bad("checksum mismatch")
    return payload
