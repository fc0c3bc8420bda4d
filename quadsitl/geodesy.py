"""WGS-84 geodesy: local NED coordinates around a home point ↔ latitude, longitude, altitude.

Exact conversion through ECEF, so positions stay right kilometres away from home. Altitudes are metres above mean sea
level (we treat the ellipsoid as MSL; the geoid separation is a constant offset here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadsitl.errors import UserError

WGS84_A = 6378137.0  # semi-major axis, m
WGS84_F = 1 / 298.257223563
WGS84_E2 = WGS84_F * (2 - WGS84_F)


@dataclass(frozen=True)
class GeoPoint:
    """A WGS-84 position: latitude and longitude in degrees, altitude in metres above MSL."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    @classmethod
    def parse(cls, text: str) -> "GeoPoint":
        """Parse 'LAT,LON,ALT' (degrees, degrees, metres); raise UserError naming the problem."""
        parts = text.split(",")
        if len(parts) != 3:
            raise UserError(f"home {text!r}: expected LAT,LON,ALT (degrees, degrees, metres), e.g. 47.397742,8.545594,488")
        try:
            lat, lon, alt = (float(p) for p in parts)
        except ValueError:
            raise UserError(f"home {text!r}: LAT, LON and ALT must be numbers") from None
        if not all(math.isfinite(v) for v in (lat, lon, alt)):
            raise UserError(f"home {text!r}: values must be finite")
        if not -90 <= lat <= 90:
            raise UserError(f"home {text!r}: latitude {lat} outside [-90, 90]")
        if not -180 <= lon <= 180:
            raise UserError(f"home {text!r}: longitude {lon} outside [-180, 180]")
        if not -500 <= alt <= 10000:
            raise UserError(f"home {text!r}: altitude {alt} m outside [-500, 10000]")
        return cls(lat, lon, alt)

    def __str__(self) -> str:
        return f"{self.lat_deg:.7f},{self.lon_deg:.7f},{self.alt_m:.2f}"


# PX4 SITL's default home (Zürich, Irchel park), so tools show the familiar place.
DEFAULT_HOME = GeoPoint(47.397742, 8.545594, 488.0)


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    sl, cl = math.sin(lat), math.cos(lat)
    n = WGS84_A / math.sqrt(1 - WGS84_E2 * sl * sl)
    return np.array(
        [(n + alt_m) * cl * math.cos(lon), (n + alt_m) * cl * math.sin(lon), (n * (1 - WGS84_E2) + alt_m) * sl]
    )


def ecef_to_geodetic(xyz: np.ndarray) -> tuple[float, float, float]:
    """ECEF → (lat°, lon°, alt m), Bowring's iteration (converges to < 1 mm in 3 steps)."""
    x, y, z = xyz
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1 - WGS84_E2))
    alt = 0.0
    for _ in range(5):
        sl = math.sin(lat)
        n = WGS84_A / math.sqrt(1 - WGS84_E2 * sl * sl)
        alt = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1 - WGS84_E2 * n / (n + alt)))
    return math.degrees(lat), math.degrees(lon), alt


class LocalFrame:
    """The NED frame tangent to the ellipsoid at a home point."""

    def __init__(self, home: GeoPoint):
        self.home = home
        lat, lon = math.radians(home.lat_deg), math.radians(home.lon_deg)
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        # rows: north, east, down expressed in ECEF
        self._r_ned_ecef = np.array([[-sl * co, -sl * so, cl], [-so, co, 0.0], [-cl * co, -cl * so, -sl]])
        self._origin = geodetic_to_ecef(home.lat_deg, home.lon_deg, home.alt_m)
        self._columns = self._r_ned_ecef.T.tolist()  # ECEF x, y, z in terms of north, east, down
        self._origin_xyz = self._origin.tolist()

    def to_geodetic(self, ned) -> tuple[float, float, float]:
        """NED metres → (lat°, lon°, alt m MSL). On Python floats: the GPS converts ten times a second, and numpy's
        small-array calls cost more than the sums."""
        north, east, down = map(float, ned)
        ecef = [o + r[0] * north + r[1] * east + r[2] * down for o, r in zip(self._origin_xyz, self._columns)]
        return ecef_to_geodetic(ecef)

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(lat°, lon°, alt m MSL) → NED metres (Python floats: numpy scalars would slow every consumer down)."""
        north, east, down = (self._r_ned_ecef @ (geodetic_to_ecef(lat_deg, lon_deg, alt_m) - self._origin)).tolist()
        return north, east, down
