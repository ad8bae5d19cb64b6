"""Compiled networks: a SUMO net read once, then loaded from the cache in milliseconds.

Reading a SUMO network with sumolib and deriving the routing arrays takes
seconds (13-17 s for Braunschweig); the arrays themselves load in a few
milliseconds.  :func:`load_network` keeps the derived :class:`~.network.Network`
as an ``.npz`` file in the user's cache (:mod:`gbe_filters.files.cache`),
keyed by the SHA-256 of the net file's content, the options (vClass, grade
limit, ``flat``), sumolib's version and the source of the modules that derive
it -- so an edited net, another option, another sumolib or a new version of
the code rebuilds the entry (a net rewritten while it is read is not cached).

The entry holds plain arrays and one JSON text (``allow_pickle=False``: a
cache file can never run code).  Loading it gives a network equal, array
for array, to :meth:`Network.from_sumo <gbe_filters.router.network.Network.from_sumo>`
(``tests/test_route_batch.py``).
"""

from __future__ import annotations

import io
import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from gbe_filters.errors import NetworkError
from gbe_filters.files.atomic import write_atomic
from gbe_filters.files.cache import cache_dir, cache_key
from gbe_filters.files.fileio import sha256_file
from gbe_filters.router.elevation import DEFAULT_MAX_GRADE, ElevationReport
from gbe_filters.router.geo import GeoRef
from gbe_filters.router.network import PASSENGER, ArcGeometry, Network, NetworkReport
from gbe_filters.router.signals import SignalProgram

logger = logging.getLogger(__name__)

FORMAT = "gbe-net-1"
#: the modules whose code decides the arrays (a change to any of them rebuilds every entry)
MODULES = (
    "gbe_filters.router.network",
    "gbe_filters.router.elevation",
    "gbe_filters.router.signals",
    "gbe_filters.router.geo",
    "gbe_filters.router.netcache",
)
_NET_ARRAYS = (
    "tail",
    "head",
    "length_m",
    "speed_limit_ms",
    "direction",
    "midpoint_xy",
    "node_xy",
    "node_z",
    "grade_deg",
    "succ_indptr",
    "succ_indices",
)
_ARC_ARRAYS = (
    "length_m",
    "speed_limit_ms",
    "direction",
    "midpoint_xy",
    "signal_wait_s",
    "signal",
    "signal_link",
    "link_state",
)


def load_network(
    path: str | os.PathLike,
    *,
    vclass: str = PASSENGER,
    max_grade: float = DEFAULT_MAX_GRADE,
    flat: bool = False,
    use_cache: bool = True,
) -> Network:
    """:meth:`Network.from_sumo` through the cache (``use_cache=False``: read the net, touch no cache).

    Parameters
    ----------
    path
        SUMO ``.net.xml`` or ``.net.xml.gz``.
    vclass, max_grade, flat
        As :meth:`Network.from_sumo`.
    use_cache
        Read and write the compiled entry (default); off also with ``GBE_CACHE_DIR=off``.
    """
    d = cache_dir("nets") if use_cache else None
    if d is None:
        return Network.from_sumo(path, vclass=vclass, max_grade=max_grade, flat=flat)
    if not os.path.isfile(path):
        raise NetworkError(f"no such network file: {os.fspath(path)}")
    size, digest = sha256_file(path, "network", NetworkError)
    key = cache_key(
        FORMAT, digest, str(size), vclass, repr(float(max_grade)), str(bool(flat)), modules=MODULES
    )
    entry = d / f"{key}.npz"
    if entry.is_file():
        t0 = time.perf_counter()
        try:
            net = _read(entry, path)
        except Exception as exc:  # a damaged or foreign entry: rebuild it
            logger.debug("cache entry %s not usable (%s: %s): rebuilding", entry, type(exc).__name__, exc)
        else:
            logger.debug("network %s from the cache (%.3f s)", path, time.perf_counter() - t0)
            return net
    net = Network.from_sumo(path, vclass=vclass, max_grade=max_grade, flat=flat)
    if sha256_file(path, "network", NetworkError) != (size, digest):  # rewritten while we read it
        logger.debug("%s changed while it was read: not cached", path)
        return net
    try:
        write_atomic(entry, _encode(net))
    except Exception as exc:  # a full disk must not fail the command: the net was read
        logger.debug("could not write cache entry %s (%s)", entry, exc)
    return net


def _sumolib_version() -> str:
    """sumolib's version (its parser decides the arrays: internal lanes, connections)."""
    from importlib.metadata import PackageNotFoundError, version

    for dist in ("sumolib", "eclipse-sumo"):
        try:
            return f"{dist} {version(dist)}"
        except PackageNotFoundError:
            continue
    return "sumolib unknown"


def _encode(net: Network) -> bytes:
    arrays = {f"net_{k}": getattr(net, k) for k in _NET_ARRAYS}
    arrays |= {f"arc_{k}": getattr(net.arcs, k) for k in _ARC_ARRAYS}
    lens = np.array([len(s) for s in net.shapes], dtype=np.int64)
    arrays["shape_len"] = lens
    arrays["shape_xy"] = np.concatenate(net.shapes).reshape(-1, 2) if net.shapes else np.zeros((0, 2))
    rep = net.report.to_dict()
    meta = {
        "format": FORMAT,
        "edge_ids": list(net.edge_ids),
        "via": [list(v) for v in net.arcs.via],
        "report": rep,
        "geo": None if net.geo is None else {"proj": net.geo.proj, "offset_xy": list(net.geo.offset_xy)},
        "excluded": net.excluded,
        "signals": [s.to_dict() for s in net.signals],
    }
    arrays["meta"] = np.array(json.dumps(meta, allow_nan=True))
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    return buf.getvalue()


def _read(entry: Path, path: str | os.PathLike) -> Network:
    with np.load(entry, allow_pickle=False) as z:
        a = {k: z[k] for k in z.files}
    meta = json.loads(str(a["meta"]))
    if meta.get("format") != FORMAT:
        raise ValueError(f"format {meta.get('format')!r}")
    rep = dict(meta["report"])
    elev = rep.pop("elevation", None)
    rep["source"] = str(path)
    report = NetworkReport(**rep, elevation=None if elev is None else ElevationReport(**elev))
    lens = a["shape_len"]
    xy = a["shape_xy"]
    shapes = tuple(np.split(xy, np.cumsum(lens)[:-1])) if len(lens) else ()
    g = meta["geo"]
    return Network(
        edge_ids=tuple(meta["edge_ids"]),
        **{k: a[f"net_{k}"] for k in _NET_ARRAYS},
        arcs=ArcGeometry(via=tuple(tuple(v) for v in meta["via"]), **{k: a[f"arc_{k}"] for k in _ARC_ARRAYS}),
        shapes=shapes,
        report=report,
        name=os.path.basename(os.fspath(path)),
        geo=None if g is None else GeoRef(g["proj"], (float(g["offset_xy"][0]), float(g["offset_xy"][1]))),
        excluded=dict(meta["excluded"]),
        signals=tuple(
            SignalProgram(
                s["tls_id"],
                tuple(s["states"]),
                tuple(float(x) for x in s["durations_s"]),
                tuple(float(x) for x in s["max_durations_s"]),
                float(s["offset_s"]),
                bool(s["actuated"]),
                float(s["max_gap_s"]),
                float(s["detector_gap_s"]),
            )
            for s in meta["signals"]
        ),
    )
