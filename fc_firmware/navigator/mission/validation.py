"""Every uploaded item checked before it is stored, with the precise MAV_MISSION_RESULT (pure).

A refused item ends the upload with ``MISSION_ACK(result)`` and a STATUSTEXT saying why; the
stored plan is untouched. In the order they are checked:

=============================  =================================================================
MAV_MISSION_UNSUPPORTED        a command the mission type does not take (items.COMMANDS), or a
                               mission type the vehicle does not store
MAV_MISSION_UNSUPPORTED_FRAME  a positional item not in a global frame (GLOBAL, GLOBAL_INT and
                               their RELATIVE_ALT variants); any other item not in those or
                               MAV_FRAME_MISSION (local, terrain and body frames)
MAV_MISSION_INVALID_PARAM1..4  a parameter the command uses out of its range or not finite
                               (hold and loiter times 0..3600 s, acceptance radius 0..1000 m,
                               yaw finite or NaN, speed type 0..3, speed > 0 or -1 / -2, jump
                               target an existing other item, repeat count 0..10000, polygon
                               vertex count >= 3 and its vertices consecutive, circle radius
                               0..MAX_RADIUS_M: 0 is stored and encloses nothing, see
                               fc_firmware.navigator.geofence); NaN means "default" where
                               MAVLink says so
MAV_MISSION_INVALID_PARAM5_X   latitude outside +-90 deg or not finite, or the point farther
                               from home than MAX_DISTANCE_M (GF_MAX_HOR_DIST when set; not
                               checked for a fence circle of radius 0, which encloses nothing)
MAV_MISSION_INVALID_PARAM6_Y   longitude outside +-180 deg or not finite
MAV_MISSION_INVALID_PARAM7     altitude not finite, or a flown height outside
                               [MIN_HEIGHT_M, MAX_HEIGHT_M] above home (GF_MAX_VER_DIST when set)
MAV_MISSION_NO_SPACE           more items than the type holds (MAX_ITEMS)
=============================  =================================================================

Once every item is in, the mission as a whole must be feasible (:func:`check_feasible`, PX4's
mission feasibility check of the geofence): every point it flies to inside the stored fence's
inclusion zones and outside its exclusion zones, every flown height within GF_MAX_VER_DIST and
every point within GF_MAX_HOR_DIST of home; else ``MAV_MISSION_ERROR`` and the stored mission
is kept. A fence or limit that changes later is checked against the stored mission again (the
mission service); an infeasible mission is marked (:meth:`.storage.MissionStore.mark`) and not
flown.

Parameters a command does not use are not checked (PX4 ignores them too; MAVSDK sends NaN in
them). Latitude and longitude both 0 mean "where the vehicle is" for the take-off, land and
loiter items and are not range-checked.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.navigator import geofence
from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission.items import MissionItem
from simlink.geo import GeoPoint, to_local

M = mavlink2

MAX_ITEMS = {it.MISSION: 500, it.FENCE: 256, it.RALLY: 32}
MAX_HOLD_S = 3600.0
MAX_ACCEPTANCE_M = 1000.0
MAX_SPEED_M_S = 100.0
MAX_REPEAT = 10_000
MAX_RADIUS_M = 100_000.0
MIN_HEIGHT_M = 0.5            # a position item flies at least this high above home
MAX_HEIGHT_M = 500.0          # ... and at most this high (GF_MAX_VER_DIST lower when set)
MAX_DISTANCE_M = 10_000.0     # farthest point from home (GF_MAX_HOR_DIST lower when set)
HERE_COMMANDS = frozenset({it.TAKEOFF, it.LAND, it.LOITER_TIME, it.LOITER_UNLIM, it.WAYPOINT})
POLYGONS = frozenset({it.POLYGON_INCLUSION, it.POLYGON_EXCLUSION})
PLACED = frozenset({it.WAYPOINT, it.LOITER_UNLIM, it.LOITER_TIME, it.LAND})  # latitude, longitude flown
FLOWN = frozenset({it.WAYPOINT, it.LOITER_UNLIM, it.LOITER_TIME, it.TAKEOFF})     # the altitude is flown


class Rejection(NamedTuple):
    result: int                  # MAV_MISSION_RESULT
    text: str


class Limits(NamedTuple):
    """What an item is checked against."""

    home: GeoPoint | None        # home (before arming: the origin); None before the first sample
    max_height_m: float = MAX_HEIGHT_M
    max_distance_m: float = MAX_DISTANCE_M


def limits_from(home: GeoPoint | None, max_ver_m: float, max_hor_m: float) -> Limits:
    """The limits with the geofence's GF_MAX_VER_DIST / GF_MAX_HOR_DIST (0: not set)."""
    return Limits(home, min(MAX_HEIGHT_M, max_ver_m) if max_ver_m > 0 else MAX_HEIGHT_M,
                  min(MAX_DISTANCE_M, max_hor_m) if max_hor_m > 0 else MAX_DISTANCE_M)


def check_type(mission_type: int) -> Rejection | None:
    if mission_type not in it.COMMANDS:
        return Rejection(M.MAV_MISSION_UNSUPPORTED, f"mission type {mission_type} not supported "
                         f"(mission 0, fence 1, rally 2)")
    return None


def check_count(mission_type: int, count: int) -> Rejection | None:
    rejected = check_type(mission_type)
    if rejected:
        return rejected
    most = MAX_ITEMS[mission_type]
    if count > most:
        return Rejection(M.MAV_MISSION_NO_SPACE, f"{it.TYPE_NAMES[mission_type]}: {count} items, at most {most}")
    return None


def _finite_or_nan(v: float) -> bool:
    return math.isfinite(v) or math.isnan(v)


def _integer(v: float) -> bool:
    return math.isfinite(v) and v == int(v)


class _Check:
    """One item's checks; ``bad`` records the first failure."""

    def __init__(self, where: str) -> None:
        self.where = where
        self.bad: Rejection | None = None

    def need(self, ok: bool, result: int, text: str) -> None:
        if self.bad is None and not ok:
            self.bad = Rejection(result, f"{self.where}: {text}")


PARAM_RESULTS = (M.MAV_MISSION_INVALID_PARAM1, M.MAV_MISSION_INVALID_PARAM2, M.MAV_MISSION_INVALID_PARAM3,
                 M.MAV_MISSION_INVALID_PARAM4)


def check_item(item: MissionItem, seq: int, count: int, mission_type: int, limits: Limits,
               before: Sequence[MissionItem] = ()) -> Rejection | None:
    """None if ``item`` (number ``seq`` of ``count``) may be stored, else why not.

    ``before``: the items already received in this upload (for the fence polygons' vertex runs)."""
    name = it.COMMAND_NAMES.get(item.command, f"command {item.command}")
    c = _Check(f"{it.TYPE_NAMES.get(mission_type, 'mission')} item {seq} ({name})")
    rejected = check_type(mission_type)
    if rejected:
        return rejected
    supported = it.COMMANDS[mission_type]
    c.need(item.command in supported, M.MAV_MISSION_UNSUPPORTED,
           "not supported (supported: " + ", ".join(sorted(it.COMMAND_NAMES[k] for k in supported)) + ")")
    positional = item.command in it.POSITIONAL
    frames = it.GLOBAL_FRAMES if positional else it.PLAIN_FRAMES
    c.need(item.frame in frames, M.MAV_MISSION_UNSUPPORTED_FRAME,
           f"frame {item.frame} not supported (" + ("GLOBAL 0, GLOBAL_RELATIVE_ALT 3, GLOBAL_INT 5, "
                                                    "GLOBAL_RELATIVE_ALT_INT 6" if positional else
                                                    "MISSION 2 or a global frame") + ")")
    c.need(item.autocontinue in (0, 1), M.MAV_MISSION_INVALID, f"autocontinue {item.autocontinue} not 0 or 1")
    if c.bad:
        return c.bad
    _check_params(c, item, seq, count, before)
    if positional:
        _check_position(c, item, limits)
    return c.bad


def _param(c: _Check, item: MissionItem, k: int, ok: bool, what: str) -> None:
    c.need(ok, PARAM_RESULTS[k - 1], f"param{k} {what} = {item.params[k - 1]:g}")


def _check_params(c: _Check, item: MissionItem, seq: int, count: int, before: Sequence[MissionItem]) -> None:
    cmd, (p1, p2, _p3, p4) = item.command, item.params
    if cmd in (it.WAYPOINT, it.LOITER_TIME):
        _param(c, item, 1, math.isnan(p1) and cmd == it.WAYPOINT or 0.0 <= p1 <= MAX_HOLD_S,
               f"{'hold' if cmd == it.WAYPOINT else 'loiter'} time [s] outside [0, {MAX_HOLD_S:g}]")
    if cmd == it.WAYPOINT:
        _param(c, item, 2, math.isnan(p2) or 0.0 <= p2 <= MAX_ACCEPTANCE_M,
               f"acceptance radius [m] outside [0, {MAX_ACCEPTANCE_M:g}]")
    if cmd in (it.WAYPOINT, it.LOITER_UNLIM, it.TAKEOFF, it.LAND):
        _param(c, item, 4, _finite_or_nan(p4), "yaw [deg] not finite (NaN: keep the heading)")
    if cmd == it.LAND:
        _param(c, item, 2, math.isnan(p2) or p2 == 0.0, "precision landing mode (not supported: 0)")
    if cmd == it.DO_CHANGE_SPEED:
        _param(c, item, 1, math.isnan(p1) or p1 in (0.0, 1.0, 2.0, 3.0),
               "speed type (0 air, 1 ground, 2 climb, 3 descent)")
        _param(c, item, 2, p2 in (-1.0, -2.0) or 0.0 < p2 <= MAX_SPEED_M_S,
               f"speed [m/s] (> 0 and <= {MAX_SPEED_M_S:g}, -1 no change, -2 default)")
    if cmd == it.DO_JUMP:
        _param(c, item, 1, _integer(p1) and 0 <= p1 < count and p1 != seq,
               f"jump target (another item, 0..{count - 1})")
        _param(c, item, 2, _integer(p2) and 0 <= p2 <= MAX_REPEAT, f"repeat count (0..{MAX_REPEAT})")
    if cmd in POLYGONS:
        _param(c, item, 1, _integer(p1) and 3 <= p1 <= 255, "vertex count (3..255)")
        run = _open_polygon(before)
        if run is not None:         # inside a polygon: the same command and count until it closes
            first, done = run
            _param(c, item, 1, item.command == first.command and p1 == first.param1,
                   f"vertex count: polygon of {first.param1:g} vertices has only {done}")
    elif before:
        run = _open_polygon(before)
        if run is not None:
            first, done = run
            c.need(False, M.MAV_MISSION_INVALID_PARAM1,
                   f"the polygon before it has {done} of its {first.param1:g} vertices")
    if cmd in (it.CIRCLE_INCLUSION, it.CIRCLE_EXCLUSION):
        _param(c, item, 1, math.isfinite(p1) and 0.0 <= p1 <= MAX_RADIUS_M, f"radius [m] (0..{MAX_RADIUS_M:g})")


def _open_polygon(before: Sequence[MissionItem]) -> tuple[MissionItem, int] | None:
    """The first vertex of an unfinished polygon at the end of ``before`` and how many it has, or None."""
    k = 0
    while k < len(before):
        first = before[k]
        if first.command not in POLYGONS or not _integer(first.param1) or first.param1 < 3:
            k += 1
            continue
        n = int(first.param1)
        done = 1
        while done < n and k + done < len(before) and before[k + done].command == first.command \
                and before[k + done].param1 == first.param1:
            done += 1
        if k + done >= len(before):
            return (first, done) if done < n else None
        k += done
    return None


def check_plan(items: Sequence[MissionItem], mission_type: int) -> Rejection | None:
    """The whole plan once every item is in: a polygon must not end short."""
    run = _open_polygon(items)
    if mission_type == it.FENCE and run is not None:
        first, done = run
        return Rejection(M.MAV_MISSION_INVALID_PARAM1, f"fence item {len(items) - 1}: polygon of "
                         f"{first.param1:g} vertices ends after {done}")
    return None


def _check_position(c: _Check, item: MissionItem, limits: Limits) -> None:
    here = item.here and item.command in HERE_COMMANDS
    if not here:
        c.need(abs(item.x) <= 90 * it.DEG_E7, M.MAV_MISSION_INVALID_PARAM5_X,
               f"latitude {item.lat_deg:g} deg outside [-90, 90]")
        c.need(abs(item.y) <= 180 * it.DEG_E7, M.MAV_MISSION_INVALID_PARAM6_Y,
               f"longitude {item.lon_deg:g} deg outside [-180, 180]")
        home = limits.home
        if c.bad is None and home is not None and not _placeholder(item):
            north, east, _ = to_local(home, GeoPoint(item.lat_deg, item.lon_deg, home.alt_m))
            dist = math.hypot(north, east)
            c.need(dist <= limits.max_distance_m, M.MAV_MISSION_INVALID_PARAM5_X,
                   f"{dist:.0f} m from home, more than {limits.max_distance_m:g} m")
    if item.command in FLOWN or item.command == it.RALLY_POINT:
        c.need(math.isfinite(item.z), M.MAV_MISSION_INVALID_PARAM7, f"altitude {item.z:g} not finite")
        height = _height(item, limits.home)
        if c.bad is None and height is not None:
            low = MIN_HEIGHT_M if item.command in FLOWN else -limits.max_height_m
            what = (f"altitude {item.z:g} m above home" if item.relative else
                    f"altitude {item.z:g} m AMSL ({height:.1f} m above home)")
            c.need(low <= height <= limits.max_height_m, M.MAV_MISSION_INVALID_PARAM7,
                   f"{what} outside [{low:g}, {limits.max_height_m:g}] m")


def _placeholder(item: MissionItem) -> bool:
    """A fence circle of radius 0: it encloses nothing wherever it is (MAVSDK's geofence example puts
    its placeholder at latitude 0, longitude 0), so its distance from home is not checked."""
    return item.command in (it.CIRCLE_INCLUSION, it.CIRCLE_EXCLUSION) and item.param1 == 0.0


def _height(item: MissionItem, home: GeoPoint | None) -> float | None:
    if item.relative:
        return item.z
    return None if home is None else item.z - home.alt_m


def check_feasible(mission: Sequence[MissionItem], fence: Sequence[MissionItem], limits: Limits) -> Rejection | None:
    """None if the vehicle may fly ``mission`` with the (validated) ``fence`` plan and ``limits``,
    else why not (the first item that leaves the fence). Without home nothing can be placed: None.

    A take-off's latitude and longitude are not flown (it climbs where the vehicle is), nor those
    of an item at lat, lon 0; their height is still checked."""
    home = limits.home
    if home is None:
        return None

    def to_ne(lat_deg: float, lon_deg: float) -> geofence.NE:
        north, east, _ = to_local(home, GeoPoint(lat_deg, lon_deg, home.alt_m))
        return north, east

    zones = geofence.zones_of(fence, to_ne)
    for seq, item in enumerate(mission):
        if item.command not in PLACED and item.command not in FLOWN:
            continue
        height = _height(item, home) if item.command in FLOWN else 0.0
        placed = item.command in PLACED and not item.here
        north, east = to_ne(item.lat_deg, item.lon_deg) if placed else (0.0, 0.0)
        why = geofence.violation(zones if placed else (), (north, east, -(height or 0.0)), (0.0, 0.0, 0.0),
                                 limits.max_distance_m, limits.max_height_m)
        if why is not None:
            name = it.COMMAND_NAMES.get(item.command, f"command {item.command}")
            return Rejection(M.MAV_MISSION_ERROR, f"mission item {seq} ({name}) not feasible: {why}")
    return None
