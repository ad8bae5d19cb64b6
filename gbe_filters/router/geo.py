"""Network coordinates <-> WGS84 longitude/latitude (SUMO's ``<location>``), with pyproj.

SUMO stores a projected network: ``x = X_proj + netOffset_x`` where ``X_proj``
is the projection given by ``projParameter`` (a PROJ string, UTM for OSM
imports).  A net whose ``projParameter`` is ``"!"`` has no geo reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from gbe_filters.errors import InputError


@dataclass(frozen=True)
class GeoRef:
    """The geo reference of a SUMO network.

    Attributes
    ----------
    proj : PROJ string of the projection (``projParameter``)
    offset_xy : SUMO's ``netOffset`` (added to projected coordinates to give network x, y)
    """

    proj: str
    offset_xy: tuple[float, float] = (0.0, 0.0)

    @cached_property
    def _transformer(self):
        try:
            from pyproj import CRS, Transformer
        except ImportError:  # pragma: no cover - pyproj is a dependency
            raise InputError("lon/lat needs pyproj (pip install pyproj)") from None
        try:
            return Transformer.from_crs(CRS.from_epsg(4326), CRS.from_proj4(self.proj), always_xy=True)
        except Exception as exc:  # pyproj.exceptions.CRSError
            raise InputError(f"the network's projection {self.proj!r} is not usable ({exc})") from None

    def to_xy(self, lon: np.ndarray | float, lat: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Network x, y (m) of longitudes / latitudes (degrees)."""
        px, py = self._transformer.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        return np.asarray(px) + self.offset_xy[0], np.asarray(py) + self.offset_xy[1]

    def to_lonlat(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Longitudes / latitudes (degrees) of network x, y (m)."""
        px = np.asarray(x, dtype=float) - self.offset_xy[0]
        py = np.asarray(y, dtype=float) - self.offset_xy[1]
        lon, lat = self._transformer.transform(px, py, direction="INVERSE")
        return np.asarray(lon), np.asarray(lat)


def georef_of(sumolib_net) -> GeoRef | None:
    """The :class:`GeoRef` of a sumolib net, or None when it has no projection."""
    loc = getattr(sumolib_net, "_location", None) or {}
    proj = str(loc.get("projParameter", "!")).strip()
    if not proj or proj == "!":
        return None
    ox, oy = sumolib_net.getLocationOffset()
    return GeoRef(proj, (float(ox), float(oy)))
