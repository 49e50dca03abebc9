"""Mission items as the vehicle stores and sends them, and the commands each mission type takes (pure).

A :class:`MissionItem` is the content of one ``MISSION_ITEM_INT`` (command, frame, param1..4,
x, y, z, autocontinue): what an upload delivers is what a download returns, bit for bit (the
floats are float32, as on the wire). In the global frames x and y are latitude and longitude in
degE7 and z the altitude (above mean sea level in ``GLOBAL``/``GLOBAL_INT``, above home in the
``*_RELATIVE_ALT`` frames); in ``MAV_FRAME_MISSION`` they are plain parameters.

The legacy ``MISSION_ITEM`` (float x, y: degrees in the global frames) is read into the same
item (degrees rounded to degE7, as PX4 stores them).
"""
from __future__ import annotations

import math
import struct
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2

MISSION, FENCE, RALLY = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}

WAYPOINT, LOITER_UNLIM, LOITER_TIME = M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LOITER_TIME
RETURN_TO_LAUNCH, LAND, TAKEOFF = M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_TAKEOFF
DO_JUMP, DO_CHANGE_SPEED = M.MAV_CMD_DO_JUMP, M.MAV_CMD_DO_CHANGE_SPEED
DO_LAND_START = M.MAV_CMD_DO_LAND_START          # marks where the landing sequence starts (no action)
POLYGON_INCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLYGON_EXCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_INCLUSION, CIRCLE_EXCLUSION = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RALLY_POINT = M.MAV_CMD_NAV_RALLY_POINT

#: the commands each mission type takes; anything else is refused at upload (MAV_MISSION_UNSUPPORTED)
COMMANDS: dict[int, frozenset[int]] = {
    MISSION: frozenset({WAYPOINT, LOITER_UNLIM, LOITER_TIME, RETURN_TO_LAUNCH, LAND, TAKEOFF, DO_JUMP,
                        DO_CHANGE_SPEED, DO_LAND_START}),
    FENCE: frozenset({POLYGON_INCLUSION, POLYGON_EXCLUSION, CIRCLE_INCLUSION, CIRCLE_EXCLUSION}),
    RALLY: frozenset({RALLY_POINT}),
}
COMMAND_NAMES = {WAYPOINT: "NAV_WAYPOINT", LOITER_UNLIM: "NAV_LOITER_UNLIM", LOITER_TIME: "NAV_LOITER_TIME",
                 RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH", LAND: "NAV_LAND", TAKEOFF: "NAV_TAKEOFF",
                 DO_JUMP: "DO_JUMP", DO_CHANGE_SPEED: "DO_CHANGE_SPEED", DO_LAND_START: "DO_LAND_START",
                 POLYGON_INCLUSION: "NAV_FENCE_POLYGON_VERTEX_INCLUSION",
                 POLYGON_EXCLUSION: "NAV_FENCE_POLYGON_VERTEX_EXCLUSION",
                 CIRCLE_INCLUSION: "NAV_FENCE_CIRCLE_INCLUSION", CIRCLE_EXCLUSION: "NAV_FENCE_CIRCLE_EXCLUSION",
                 RALLY_POINT: "NAV_RALLY_POINT"}
#: commands whose x, y, z are a position (a global frame is required)
POSITIONAL = frozenset({WAYPOINT, LOITER_UNLIM, LOITER_TIME, LAND, TAKEOFF, POLYGON_INCLUSION, POLYGON_EXCLUSION,
                        CIRCLE_INCLUSION, CIRCLE_EXCLUSION, RALLY_POINT})
#: the position items a mission flies to
NAV_POSITION = frozenset({WAYPOINT, LOITER_UNLIM, LOITER_TIME, LAND, TAKEOFF})

AMSL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
GLOBAL_FRAMES = AMSL_FRAMES | RELATIVE_FRAMES
#: frames a non-positional item may use (its x, y, z are plain parameters there)
PLAIN_FRAMES = GLOBAL_FRAMES | {M.MAV_FRAME_MISSION}

DEG_E7 = 1e7


def f32(x: float) -> float:
    """``x`` as the wire carries it (IEEE float32); NaN stays NaN."""
    return struct.unpack("<f", struct.pack("<f", x))[0] if math.isfinite(x) else x


class MissionItem(NamedTuple):
    """One stored item (its sequence number is its index in the plan)."""

    command: int
    frame: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0                   # latitude [degE7] in the global frames, else param5
    y: int = 0                   # longitude [degE7] in the global frames, else param6
    z: float = 0.0               # altitude [m] (AMSL or above home, by frame), else param7
    autocontinue: int = 1

    @property
    def lat_deg(self) -> float:
        return self.x / DEG_E7

    @property
    def lon_deg(self) -> float:
        return self.y / DEG_E7

    @property
    def relative(self) -> bool:
        """Altitude above home (the *_RELATIVE_ALT frames), else above mean sea level."""
        return self.frame in RELATIVE_FRAMES

    @property
    def here(self) -> bool:
        """Latitude and longitude both 0: "the current position" (MAVLink's convention for land,
        loiter and take-off items)."""
        return self.x == 0 and self.y == 0

    @property
    def params(self) -> tuple[float, float, float, float]:
        return self.param1, self.param2, self.param3, self.param4


def make(command: int, frame: int, p1: float = 0.0, p2: float = 0.0, p3: float = 0.0, p4: float = 0.0,
         x: int = 0, y: int = 0, z: float = 0.0, autocontinue: int = 1) -> MissionItem:
    """An item with its floats rounded as the wire would carry them (so a download returns it unchanged)."""
    return MissionItem(int(command), int(frame), f32(p1), f32(p2), f32(p3), f32(p4), int(x), int(y), f32(z),
                       int(autocontinue))


def from_item_int(m: Any) -> MissionItem:
    """The item of a received MISSION_ITEM_INT."""
    return MissionItem(m.command, m.frame, m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z, m.autocontinue)


def legacy_xy(m: Any) -> tuple[int, int] | None:
    """x, y of a legacy MISSION_ITEM as stored: degrees to degE7 in the global frames, the
    parameter rounded otherwise (0 when not finite: the item does not use it). None when a global
    item's latitude or longitude is not finite (the validator refuses it)."""
    if m.frame in GLOBAL_FRAMES:
        if not (math.isfinite(m.x) and math.isfinite(m.y)):
            return None
        return _clamp_i32(round(m.x * DEG_E7)), _clamp_i32(round(m.y * DEG_E7))
    return (_clamp_i32(round(m.x)) if math.isfinite(m.x) else 0, _clamp_i32(round(m.y)) if math.isfinite(m.y) else 0)


def _clamp_i32(v: int) -> int:
    return min(max(v, -2**31), 2**31 - 1)


def from_item_legacy(m: Any, xy: tuple[int, int]) -> MissionItem:
    return MissionItem(m.command, m.frame, m.param1, m.param2, m.param3, m.param4, xy[0], xy[1], m.z,
                       m.autocontinue)


def to_message(item: MissionItem, seq: int, mission_type: int, current: bool, target_system: int,
               target_component: int) -> Any:
    """MISSION_ITEM_INT for a download (or a log record)."""
    return M.MAVLink_mission_item_int_message(target_system, target_component, seq, item.frame, item.command,
                                              int(current), item.autocontinue, item.param1, item.param2,
                                              item.param3, item.param4, item.x, item.y, item.z, mission_type)


def describe(item: MissionItem) -> str:
    """``NAV_WAYPOINT 47.3980400, 8.5455725, 25 m above home`` (for texts and the CLI)."""
    name = COMMAND_NAMES.get(item.command, f"command {item.command}")
    if item.command in POSITIONAL and item.frame in GLOBAL_FRAMES:
        where = f" {item.lat_deg:.7f}, {item.lon_deg:.7f}, {item.z:g} m {'above home' if item.relative else 'AMSL'}"
        return name + where
    return name + " " + ", ".join(f"{p:g}" for p in item.params)
