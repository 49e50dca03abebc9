"""Local NED metres <-> WGS-84 latitude, longitude, altitude: the flat-earth projection both
processes use (the plant to report its position, the firmware to read it back).

Equirectangular about an origin: north = R dlat, east = R cos(lat0) dlon, with the mean earth
radius R. Over the few kilometres a SITL flight covers the error against WGS-84 geodesics is
below 0.1 %, and both sides use the same formulas, so a position goes out and comes back
exactly (to the wire's 1e-7 deg and 1 mm quantisation).
"""
from __future__ import annotations

import math
from typing import NamedTuple

EARTH_RADIUS_M = 6_371_000.0


class GeoPoint(NamedTuple):
    lat_deg: float
    lon_deg: float
    alt_m: float                 # above mean sea level


#: PX4's default SITL home (Zurich): where the plant's NED origin lies
PX4_SITL_HOME = GeoPoint(47.397742, 8.545594, 488.0)


def to_global(origin: GeoPoint, north_m: float, east_m: float, down_m: float) -> GeoPoint:
    """The geographic point ``north_m``, ``east_m``, ``down_m`` from ``origin``."""
    lat = origin.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = origin.lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(origin.lat_deg))))
    return GeoPoint(lat, lon, origin.alt_m - down_m)


def to_local(origin: GeoPoint, point: GeoPoint) -> tuple[float, float, float]:
    """(north, east, down) [m] of ``point`` from ``origin`` (the inverse of :func:`to_global`)."""
    north = math.radians(point.lat_deg - origin.lat_deg) * EARTH_RADIUS_M
    east = math.radians(point.lon_deg - origin.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(origin.lat_deg))
    return north, east, origin.alt_m - point.alt_m
