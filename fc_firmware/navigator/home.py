"""Home and the geographic frame: where the vehicle returns to, and geographic points in the
local NED frame about the origin (pure; the flat-earth projection of :mod:`simlink.geo`).

Home is the position where the vehicle was armed (PX4's home position): while disarmed it follows
the position estimate, at arming it is fixed for the flight. RTL flies to home or to the nearest
rally point (PX4's RTL_TYPE 0).
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple, Sequence

from simlink.geo import GeoPoint, to_global, to_local

NED = tuple[float, float, float]


class Home(NamedTuple):
    north_m: float
    east_m: float
    down_m: float
    yaw_rad: float

    @property
    def ned_m(self) -> NED:
        return (self.north_m, self.east_m, self.down_m)


NO_HOME = Home(0.0, 0.0, 0.0, 0.0)        # the origin, before the first sample


def home_amsl_m(origin: GeoPoint | None, home: Home | None) -> float | None:
    """Home's altitude above mean sea level (the origin's before home is set), or None without an origin."""
    if origin is None:
        return None
    return origin.alt_m - (home.down_m if home else 0.0)


def home_global(origin: GeoPoint | None, home: Home | None) -> GeoPoint | None:
    if origin is None or home is None:
        return None
    return to_global(origin, home.north_m, home.east_m, home.down_m)


def global_to_local(origin: GeoPoint | None, here_m: NED, lat_deg: float, lon_deg: float,
                    alt_amsl_m: float) -> NED | None:
    """NED of a geographic point; a NaN coordinate keeps ``here_m``'s. None without an origin."""
    if origin is None:
        return None
    north, east, down = to_local(origin, GeoPoint(lat_deg if math.isfinite(lat_deg) else origin.lat_deg,
                                                  lon_deg if math.isfinite(lon_deg) else origin.lon_deg,
                                                  alt_amsl_m if math.isfinite(alt_amsl_m) else 0.0))
    return (north if math.isfinite(lat_deg) else here_m[0], east if math.isfinite(lon_deg) else here_m[1],
            down if math.isfinite(alt_amsl_m) else here_m[2])


def north_east(origin: GeoPoint | None) -> Callable[[float, float], tuple[float, float]] | None:
    """The projection of (lat, lon) to local (north, east) metres, or None without an origin."""
    if origin is None:
        return None
    return lambda lat, lon: to_local(origin, GeoPoint(lat, lon, origin.alt_m))[:2]


def rtl_destination(home: Home, here_m: NED, rally_ne: Sequence[tuple[float, float]]) -> NED:
    """Home, or the nearest rally point when one is nearer (PX4's RTL_TYPE 0): north, east and home's
    down (the landing is on the ground there)."""
    best = home.ned_m
    for north, east in rally_ne:
        if math.hypot(north - here_m[0], east - here_m[1]) < math.hypot(best[0] - here_m[0], best[1] - here_m[1]):
            best = (north, east, home.down_m)
    return best
