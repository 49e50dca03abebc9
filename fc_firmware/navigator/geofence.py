"""Geofence: inclusion and exclusion zones and the distance limits from home, checked every
iteration, and what a breach does (pure, simulation time).

The zones come from the stored fence plan (``MAV_MISSION_TYPE_FENCE``: polygons of
NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION vertices, circles NAV_FENCE_CIRCLE_INCLUSION /
_EXCLUSION with their radius), in local north / east metres about the origin (the flat-earth
projection of :mod:`simlink.geo`, the same both processes use). As PX4's geofence, the vehicle
is inside when it is inside every inclusion zone and outside every exclusion zone, within
GF_MAX_HOR_DIST of home and GF_MAX_VER_DIST above it (each 0: no limit). Altitudes of fence
items are not used (the zones are vertical prisms).

A circle of radius 0 (MAVSDK's geofence example uploads one as a placeholder beside its polygon)
is stored but is no zone: as in PX4's geofence, where a point is inside a circle only when
strictly nearer than its radius, it encloses no point; PX4 drops such an inclusion circle when the
fence is loaded (it does not contain home: "Geofence invalid, doesn't contain Home position") and
such an exclusion circle excludes nothing. So the rest of the fence holds, and the drop is
reported once (WARNING) when the fence is taken.

A breach is the crossing from inside to outside while flying, checked on every sample, so its
action starts in the iteration of the first sample outside: GF_ACTION 0 nothing, 1 a warning,
2 HOLD, 3 RTL, 4 flight termination (the rotors stop: a forced disarm), 5 LAND; a CRITICAL
STATUSTEXT says which limit, and the failsafe is in effect until the operator picks a mode. The
next breach counts once the vehicle has been inside again.

MAV_CMD_DO_FENCE_ENABLE (param1 1 enable, 0 disable) switches the whole fence (zones and distance
limits: breaches, the arming check and the goto check) on and off at run time; the stored plan
is kept. PX4's commander has no handler for it (it answers UNSUPPORTED); this follows MAVLink's
definition, which MAVProxy's ``fence enable`` / ``fence disable`` use. It starts enabled.
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple, Sequence

from fc_firmware.commander.commander import MODE_HOLD, MODE_LAND, MODE_RTL, Verdict
from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission.items import MissionItem
from fc_firmware.navigator.mission.storage import MissionStore
from fc_firmware.parameters.params import Param, ParamGroup, ParamTable

PARAMS = ParamGroup("GF", [
    Param("GF_ACTION", 2, 0, 5, "", "geofence breach in the air: 0 none, 1 warning, 2 HOLD, 3 RTL, "
          "4 terminate (the rotors stop), 5 LAND", integer=True),
    Param("GF_MAX_HOR_DIST", 0.0, 0.0, 10_000.0, "m", "largest horizontal distance from home (0: no limit)"),
    Param("GF_MAX_VER_DIST", 0.0, 0.0, 10_000.0, "m", "largest height above home (0: no limit)"),
])

ACTION_NONE, ACTION_WARN, ACTION_TERMINATE = 0, 1, 4
ACTION_MODES = {2: MODE_HOLD, 3: MODE_RTL, 5: MODE_LAND}

NE = tuple[float, float]
Vec3 = tuple[float, float, float]


class Zone(NamedTuple):
    """One fence zone in local metres: a polygon (``vertices``) or a circle (``center``, ``radius_m``)."""

    inclusion: bool
    vertices: tuple[NE, ...] = ()
    center: NE = (math.nan, math.nan)
    radius_m: float = 0.0

    def covers(self, north: float, east: float) -> bool:
        """Is the point inside the zone's area (whatever its kind)?"""
        if not self.vertices:
            return math.hypot(north - self.center[0], east - self.center[1]) <= self.radius_m
        return inside_polygon(north, east, self.vertices)

    def name(self) -> str:
        kind = f"circle of {self.radius_m:g} m" if not self.vertices else f"polygon of {len(self.vertices)} vertices"
        return ("inclusion " if self.inclusion else "exclusion ") + kind


def inside_polygon(x: float, y: float, vertices: Sequence[NE]) -> bool:
    """Even-odd ray casting (Jordan curve theorem): is (x, y) inside the simple polygon?"""
    inside = False
    n = len(vertices)
    for i in range(n):
        x1, y1 = vertices[i]
        x2, y2 = vertices[(i + 1) % n]
        if (y1 > y) != (y2 > y):
            x_cross = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < x_cross:
                inside = not inside
    return inside


def zones_of(items: Sequence[MissionItem], to_ne: Callable[[float, float], NE]) -> tuple[Zone, ...]:
    """The zones of a (validated) fence plan; ``to_ne(lat_deg, lon_deg)`` projects a point."""
    zones, k = [], 0
    while k < len(items):
        item = items[k]
        if item.command in (it.CIRCLE_INCLUSION, it.CIRCLE_EXCLUSION):
            if item.param1 > 0.0:            # radius 0 encloses nothing: no zone (PX4)
                zones.append(Zone(item.command == it.CIRCLE_INCLUSION, center=to_ne(item.lat_deg, item.lon_deg),
                                  radius_m=item.param1))
            k += 1
            continue
        n = max(int(item.param1), 1)
        run = items[k:k + n]
        zones.append(Zone(item.command == it.POLYGON_INCLUSION, tuple(to_ne(v.lat_deg, v.lon_deg) for v in run)))
        k += n
    return tuple(zones)


def violation(zones: Sequence[Zone], position_m: Vec3, home_m: Vec3, max_hor_m: float = 0.0,
              max_ver_m: float = 0.0) -> str | None:
    """Why ``position_m`` (NED) is outside the fence made of ``zones`` and the distance limits from
    ``home_m`` (GF_MAX_HOR_DIST, GF_MAX_VER_DIST; 0: none), or None when it is inside."""
    north, east, down = position_m
    if max_hor_m > 0.0:
        dist = math.hypot(north - home_m[0], east - home_m[1])
        if dist > max_hor_m:
            return f"{dist:.1f} m from home, more than GF_MAX_HOR_DIST {max_hor_m:g} m"
    if max_ver_m > 0.0 and home_m[2] - down > max_ver_m:
        return f"{home_m[2] - down:.1f} m above home, more than GF_MAX_VER_DIST {max_ver_m:g} m"
    for zone in zones:
        if zone.covers(north, east) != zone.inclusion:
            return ("outside the " if zone.inclusion else "inside the ") + zone.name()
    return None


class Breach(NamedTuple):
    action: int                  # GF_ACTION
    mode: int | None             # the mode to fly (HOLD, RTL, LAND), None for none / warning / terminate
    text: str


class GeofenceMonitor:
    def __init__(self, params: ParamTable, store: MissionStore) -> None:
        self.params = params
        self.store = store
        self.zones: tuple[Zone, ...] = ()
        self.outside = False              # outside since the last breach (the next one counts once back in)
        self.breaches = 0
        self.enabled = True               # MAV_CMD_DO_FENCE_ENABLE (MAVProxy's ``fence enable`` / ``disable``)
        self._revision = -1                  # the store's fence not taken yet

    def stale(self) -> bool:
        """A new fence plan is stored and not yet taken."""
        return self.store.revision[it.FENCE] != self._revision

    def load(self, to_ne: Callable[[float, float], NE] | None) -> list[str]:
        """Take the stored fence (``to_ne`` None: no origin yet, wait for it); what to report."""
        if to_ne is None:
            return []
        self._revision = self.store.revision[it.FENCE]
        items = self.store.items(it.FENCE)
        self.zones = zones_of(items, to_ne)
        self.outside = False
        empty = [seq for seq, item in enumerate(items)
                 if item.command in (it.CIRCLE_INCLUSION, it.CIRCLE_EXCLUSION) and item.param1 <= 0.0]
        return [f"geofence: circle item(s) {', '.join(map(str, empty))} of radius 0 enclose nothing: ignored"] \
            if empty else []

    @property
    def active(self) -> bool:
        """Anything to check: enabled, with zones or a distance limit from home."""
        p = self.params.values
        return self.enabled and (bool(self.zones) or p["GF_MAX_HOR_DIST"] > 0.0 or p["GF_MAX_VER_DIST"] > 0.0)

    def violation(self, position_m: Vec3, home_m: Vec3) -> str | None:
        """Why ``position_m`` (NED) is outside the fence, or None when it is inside."""
        p = self.params.values
        return violation(self.zones, position_m, home_m, p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"])

    def arming_check(self, position_m: Vec3, home_m: Vec3) -> Verdict:
        """May the vehicle arm at ``position_m`` (NED)? Refused outside an inclusion zone, inside an
        exclusion zone or beyond a distance limit, unless GF_ACTION is 0 (PX4's arming check:
        "vehicle outside geofence"). ``home_m``: home as it will be at arming (usually here)."""
        if int(self.params["GF_ACTION"]) == ACTION_NONE:
            return Verdict(True)
        why = self.violation(position_m, home_m)
        return Verdict(True) if why is None else Verdict(False, f"arm: vehicle outside the geofence ({why})")

    def update(self, position_m: Vec3, home_m: Vec3,
               flying: bool) -> Breach | None:
        """The breach to act on now (the first sample outside while flying), else None."""
        if not flying or not self.active:
            return None
        why = self.violation(position_m, home_m)
        if why is None:
            self.outside = False
            return None
        if self.outside:
            return None
        self.outside = True
        self.breaches += 1
        action = int(self.params["GF_ACTION"])
        if action == ACTION_NONE:
            return None
        return Breach(action, ACTION_MODES.get(action), f"geofence breached: {why}")
