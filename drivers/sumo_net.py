"""SUMO network files: the bundled "gbe town" network, its routes, and a safe pre-check.

The package ships a small pre-built network (``gbe_filters/data/gbe_town.net.xml.gz``,
made by ``scripts/make_bundled_net.py``) and its routes
(``gbe_town.routes.json``), so nothing needs netgenerate/netconvert at run time.

libsumo crashes the whole process (segmentation fault) on a truncated or
malformed XML network instead of raising, so :func:`check_net_file` parses the
file with expat before libsumo ever sees it.
"""

from __future__ import annotations

import gzip
import json
import logging
import os
import zlib
from importlib import resources
from pathlib import Path
from typing import Any
from xml.parsers import expat

from gbe_filters.errors import SumoNetError

logger = logging.getLogger(__name__)

BUNDLED_NET = "gbe_town.net.xml.gz"
BUNDLED_ROUTES = "gbe_town.routes.json"
DEFAULT_ROUTE = "default"


def bundled_net_path() -> Path:
    """Path of the bundled network (a real file inside the installed package)."""
    return Path(str(resources.files("gbe_filters.data").joinpath(BUNDLED_NET)))


def bundled_routes() -> dict:
    """The bundled routes file: ``{"default": {"edges": [...], ...}, "hill": ..., "od_pairs": ...}``."""
    return json.loads(resources.files("gbe_filters.data").joinpath(BUNDLED_ROUTES).read_text())


def bundled_route(name: str = DEFAULT_ROUTE) -> list[str]:
    """Edge ids of a bundled route (``"default"``: the 33 km flat loop; ``"hill"``)."""
    routes = bundled_routes()
    if name not in routes or "edges" not in routes[name]:
        names = [k for k, v in routes.items() if isinstance(v, dict) and "edges" in v]
        raise SumoNetError(f"no bundled route {name!r} (have: {', '.join(names)})")
    return list(routes[name]["edges"])


def parse_edge_list(text: str) -> list[str]:
    """Edge ids from a comma- or space-separated list (``"a0b0,b0c0"``)."""
    edges = [e for e in text.replace(",", " ").split() if e]
    if not edges:
        raise SumoNetError("empty route: give edge ids separated by commas or spaces")
    return edges


def check_net_file(path: str | os.PathLike) -> Path:
    """Check that ``path`` is a readable, well-formed SUMO network (plain or gzip XML).

    Parses the whole file with expat (fast, streaming) and checks that the root
    element is ``<net>`` and that it has at least one ``<edge>``.

    Raises
    ------
    SumoNetError
        One line naming the file and the problem.
    """
    p = Path(path)
    if not p.is_file():
        raise SumoNetError(f"no such SUMO network file: {p}")
    state: dict[str, Any] = {"root": None, "edges": 0}

    def start(name: str, _attrs: dict) -> None:
        if state["root"] is None:
            state["root"] = name
        elif name == "edge":
            state["edges"] += 1

    parser = expat.ParserCreate()
    parser.StartElementHandler = start
    try:
        with open(p, "rb") as raw:
            gz = raw.read(2) == b"\x1f\x8b"
        with gzip.open(p, "rb") if gz else open(p, "rb") as fh:
            parser.ParseFile(fh)
    except expat.ExpatError as exc:
        raise SumoNetError(
            f"{p}: not a well-formed SUMO network ({expat.ErrorString(exc.code)} at line {exc.lineno})"
        ) from None
    except (OSError, EOFError, zlib.error) as exc:
        raise SumoNetError(f"{p}: cannot read SUMO network ({exc})") from None
    if state["root"] != "net":
        raise SumoNetError(f"{p}: not a SUMO network (root element <{state['root']}>, expected <net>)")
    if state["edges"] == 0:
        raise SumoNetError(f"{p}: SUMO network has no edges")
    logger.debug("SUMO network %s looks complete", path)
    return p
