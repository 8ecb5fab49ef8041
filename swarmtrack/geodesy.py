"""The world frame on the earth: ENU metres about a WGS84 origin <-> latitude, longitude, height.

The world frame is local east-north-up (x east, y north, z up, metres) at a geodetic origin
(``--origin LAT,LON[,ALT]`` or the rig's ``origin``). Conversions are pymap3d's exact ones
(ENU -> ECEF -> geodetic on the WGS84 ellipsoid, the ``[geo]`` extra), not a flat tangent plane:
at 1 km from the origin a flat plane is ~8 cm off in height, at 10 km ~8 m.

Heights are ellipsoidal (WGS84), metres. Angles are degrees.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from geometry.errors import InputError

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


@dataclass(frozen=True)
class GeodeticOrigin:
    """The WGS84 point (degrees, ellipsoidal metres) at the world frame's origin; world x is east,
    y north, z up there."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "alt_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InputError(f"origin {name}: must be a finite number, got {value!r}")
        if not -89.0 <= self.lat_deg <= 89.0:
            raise InputError(
                f"origin lat_deg: must be in [-89, 89] (no tangent plane at the poles), got {self.lat_deg}"
            )
        if not -180.0 <= self.lon_deg <= 180.0:
            raise InputError(f"origin lon_deg: must be in [-180, 180], got {self.lon_deg}")
        if not -11_000.0 <= self.alt_m <= 100_000.0:
            raise InputError(f"origin alt_m: must be in [-11000, 100000] m (on or near the earth), got {self.alt_m}")


def parse_origin(text: str) -> GeodeticOrigin:
    """``"LAT,LON[,ALT]"`` (degrees, degrees, metres) -> ``GeodeticOrigin``; ``InputError`` otherwise."""
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) not in (2, 3):
        raise InputError(f"--origin: expected LAT,LON[,ALT] (degrees, degrees, metres), got {text!r}")
    try:
        return GeodeticOrigin(*values)
    except InputError as err:
        raise InputError(f"--origin {text!r}: {err}") from None


def _pymap3d() -> Any:
    try:
        import pymap3d  # type: ignore[import-untyped]
    except ImportError:
        raise InputError("geodetic output needs pymap3d: pip install 'swarmtrack[geo]'") from None
    return pymap3d


def require() -> None:
    """``InputError`` (one line) now, rather than at the first frame, when pymap3d is missing."""
    _pymap3d()


#: the last conversions (origin, the points' bits, result), newest first, for ``enu_to_geodetic``'s repeats
_RECENT: list[tuple[GeodeticOrigin, np.ndarray, np.ndarray]] = []
_RECENT_SIZE = 4
_RECENT_LOCK = threading.Lock()


def enu_to_geodetic(points_m: np.ndarray, origin: GeodeticOrigin) -> np.ndarray:
    """World points (N, 3) (east, north, up, m) -> (N, 3) ``[lat_deg, lon_deg, alt_m]`` (WGS84).

    The last few conversions are remembered: with several outputs on, each frame's sinks ask
    for the same points (two SAPIENT sinks' predicted positions, tracks.csv's rows), and one
    pymap3d conversion costs about a millisecond. A repeat (same origin, the same points bit for
    bit, in the same order) gets a copy of the same result."""
    p = np.asarray(points_m, dtype=float).reshape(-1, 3)
    with _RECENT_LOCK:
        for seen_origin, seen_points, seen_result in _RECENT:
            if (
                seen_origin == origin
                and seen_points.shape == p.shape
                and np.array_equal(seen_points, p.view(np.uint64))
            ):
                return seen_result.copy()
    lat, lon, alt = _pymap3d().enu2geodetic(p[:, 0], p[:, 1], p[:, 2], origin.lat_deg, origin.lon_deg, origin.alt_m)
    out = np.stack([np.asarray(lat, float), np.asarray(lon, float), np.asarray(alt, float)], axis=1).reshape(-1, 3)
    with _RECENT_LOCK:
        _RECENT.insert(0, (origin, p.view(np.uint64).copy(), out.copy()))  # bits: -0.0 is not 0.0 here
        del _RECENT[_RECENT_SIZE:]
    return out


def geodetic_to_enu(geodetic: np.ndarray, origin: GeodeticOrigin) -> np.ndarray:
    """(N, 3) ``[lat_deg, lon_deg, alt_m]`` (WGS84) -> world points (N, 3) (east, north, up, m)."""
    g = np.asarray(geodetic, dtype=float).reshape(-1, 3)
    e, n, u = _pymap3d().geodetic2enu(g[:, 0], g[:, 1], g[:, 2], origin.lat_deg, origin.lon_deg, origin.alt_m)
    return np.stack([np.asarray(e, float), np.asarray(n, float), np.asarray(u, float)], axis=1).reshape(-1, 3)


def metres_per_degree(origin: GeodeticOrigin) -> tuple[float, float]:
    """(metres per degree of latitude, metres per degree of longitude) at the origin: the meridian
    and prime-vertical radii of curvature (plus the origin's height) per radian, for turning
    metre errors into degree errors."""
    phi = math.radians(origin.lat_deg)
    w = 1.0 - WGS84_E2 * math.sin(phi) ** 2
    meridian = WGS84_A_M * (1.0 - WGS84_E2) / w**1.5
    prime = WGS84_A_M / math.sqrt(w)
    rad = math.pi / 180.0
    return (meridian + origin.alt_m) * rad, (prime + origin.alt_m) * math.cos(phi) * rad
