"""A scenario's ``[mission]`` and QGroundControl ``.plan`` files, read into mission items.

The same items an upload stores (:mod:`.items`), checked by the same validator
(:mod:`.validation`) before anything flies, so ``quadsitl run`` refuses a bad mission at once with
the file and the item. Items placed in local metres (``target_m``, NED from the start point) get
their latitude and longitude at the first plant sample, when the origin is known
(:meth:`ScenarioPlan.place`); until then they are checked about PX4's SITL home, where the plant
puts the vehicle.

Scenario tables (all optional; ``plan`` excludes the others)::

    [mission]
    plan = "square.plan"             # a QGroundControl plan file, relative to the scenario file

    [[mission.items]]                # in flight order
    command = "waypoint"             # takeoff, waypoint, loiter_time, loiter_unlim, land, rtl,
                                     # change_speed, jump
    target_m = [20.0, 0.0, -5.0]     # NED from the start point (-down: height above home) ...
    # lat_deg = 47.3979, lon_deg = 8.5457, altitude_m = 5.0   # ... or geographic, altitude above home
    acceptance_m = 1.0               # waypoint: acceptance radius (default NAV_ACC_RAD)
    hold_s = 2.0                     # waypoint: hold time; loiter_time: time_s
    yaw_deg = 90.0                   # waypoint, loiter_unlim, takeoff, land: heading (default: kept)

    [[mission.fence]]                # circle_inclusion, circle_exclusion, polygon_inclusion, polygon_exclusion
    type = "circle_inclusion"
    center_m = [0.0, 0.0]            # or center_deg = [lat, lon]
    radius_m = 60.0
    # vertices_m = [[n, e], ...] or vertices_deg = [[lat, lon], ...] for the polygons

    [[mission.rally]]
    target_m = [30.0, 0.0, -10.0]    # or lat_deg, lon_deg, altitude_m
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.parameters.config import ConfigError
from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission import validation
from fc_firmware.navigator.mission.items import MissionItem
from fc_firmware.parameters.params import ParamTable
from simlink import tables, textfile
from simlink.geo import PX4_SITL_HOME, GeoPoint, to_global

M = mavlink2
REL_INT = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
NAN = math.nan

ITEM_COMMANDS = {"takeoff": it.TAKEOFF, "waypoint": it.WAYPOINT, "loiter_time": it.LOITER_TIME,
                 "loiter_unlim": it.LOITER_UNLIM, "land": it.LAND, "rtl": it.RETURN_TO_LAUNCH,
                 "change_speed": it.DO_CHANGE_SPEED, "jump": it.DO_JUMP}
POSITION_KEYS = ("target_m", "lat_deg", "lon_deg", "altitude_m")
#: the keys each item command takes besides ``command`` (and ``autocontinue``); the required ones
ITEM_KEYS = {"takeoff": (("altitude_m", "yaw_deg"), ("altitude_m",)),
             "waypoint": (POSITION_KEYS + ("acceptance_m", "hold_s", "yaw_deg"), ()),
             "loiter_time": (POSITION_KEYS + ("time_s",), ("time_s",)),
             "loiter_unlim": (POSITION_KEYS + ("yaw_deg",), ()),
             "land": (("target_m", "lat_deg", "lon_deg", "yaw_deg"), ()),
             "rtl": ((), ()),
             "change_speed": (("speed_m_s", "kind"), ("speed_m_s",)),
             "jump": (("to_item", "repeat"), ("to_item", "repeat"))}
SPEED_KINDS = {"ground": 1.0, "climb": 2.0, "descent": 3.0}
FENCE_TYPES = {"circle_inclusion": it.CIRCLE_INCLUSION, "circle_exclusion": it.CIRCLE_EXCLUSION,
               "polygon_inclusion": it.POLYGON_INCLUSION, "polygon_exclusion": it.POLYGON_EXCLUSION}
MISSION_KEYS = ("plan", "items", "fence", "rally")
LIMIT_M = 100_000.0


class PlanError(ConfigError):
    """A ``[mission]`` table or ``.plan`` file that cannot be flown; the message names file and item."""


class Spec(NamedTuple):
    """An item as read: the wire item, and its local north / east when it is placed at the first sample."""

    item: MissionItem
    local_ne: tuple[float, float] | None = None


class ScenarioPlan(NamedTuple):
    """The mission, fence and rally points of a scenario (from its tables or its ``.plan`` file)."""

    source: str
    mission: tuple[Spec, ...] = ()
    fence: tuple[Spec, ...] = ()
    rally: tuple[Spec, ...] = ()

    def by_type(self) -> dict[int, tuple[Spec, ...]]:
        return {it.MISSION: self.mission, it.FENCE: self.fence, it.RALLY: self.rally}

    def place(self, origin: GeoPoint) -> dict[int, list[MissionItem]]:
        """The items of each type with the local ones placed about ``origin`` (the first sample)."""
        return {t: [_placed(s, origin) for s in specs] for t, specs in self.by_type().items()}


def _placed(spec: Spec, origin: GeoPoint) -> MissionItem:
    if spec.local_ne is None:
        return spec.item
    p = to_global(origin, spec.local_ne[0], spec.local_ne[1], 0.0)
    return spec.item._replace(x=round(p.lat_deg * it.DEG_E7), y=round(p.lon_deg * it.DEG_E7))


# -- checking --------------------------------------------------------------------------------
def check(plan: ScenarioPlan, table: ParamTable) -> None:
    """Every item through the upload's validator (about PX4's SITL home); PlanError if one fails."""
    p = table.values
    limits = validation.limits_from(PX4_SITL_HOME, p["GF_MAX_VER_DIST"], p["GF_MAX_HOR_DIST"])
    for mtype, specs in plan.by_type().items():
        items = list(plan.place(PX4_SITL_HOME)[mtype])
        name = it.TYPE_NAMES[mtype]
        rejected = validation.check_count(mtype, len(items)) if items else None
        for seq, item in enumerate(items):
            rejected = rejected or validation.check_item(item, seq, len(items), mtype, limits, items[:seq])
        rejected = rejected or (validation.check_plan(items, mtype) if items else None)
        if rejected:
            result = M.enums["MAV_MISSION_RESULT"][rejected.result].name
            raise PlanError(f"{plan.source}: {rejected.text} (an upload of this {name} would get {result})")


def load(path: str, data: dict[str, Any], table: ParamTable) -> ScenarioPlan | None:
    """The plan of the scenario file ``path`` (its parsed TOML ``data``), checked; None without ``[mission]``."""
    table_ = data.get("mission")
    if table_ is None:
        return None
    where = f"{path}: [mission]"
    tables.table(where, table_, MISSION_KEYS, PlanError)
    if "plan" in table_:
        others = [k for k in ("items", "fence", "rally") if k in table_]
        if others:
            raise PlanError(f"{where} plan = ... excludes {', '.join(others)} (the plan file has them)")
        source = table_["plan"]
        if not isinstance(source, str) or not source:
            raise PlanError(f"{where} plan = {source!r}: expected a file name (relative to the scenario file)")
        plan = read_plan_file(str(Path(path).parent / source))
    else:
        plan = ScenarioPlan(where, _items(where, table_.get("items", [])), _fence(where, table_.get("fence", [])),
                            _rally(where, table_.get("rally", [])))
    check(plan, table)
    return plan


def load_file(path: str, table: ParamTable) -> ScenarioPlan | None:
    """:func:`load` of a scenario file read from disk (read as safely as the config reader reads it)."""
    return load(path, textfile.read_toml(path, "scenario file", PlanError), table)


# -- scenario tables -------------------------------------------------------------------------
def _number(where: str, key: str, v: Any, lo: float = -LIMIT_M, hi: float = LIMIT_M) -> float:
    return float(tables.number(where, key, v, lo, hi, error=PlanError))


def _vector(where: str, key: str, v: Any, n: int) -> tuple[float, ...]:
    return tables.vector(where, key, v, n, -LIMIT_M, LIMIT_M, error=PlanError)


def _array(where: str, key: str, v: Any) -> list:
    if not isinstance(v, list):
        raise PlanError(f"{where} {key} must be an array of tables ([[mission.{key}]])")
    return v


def _position(where: str, e: dict[str, Any], need_altitude: bool) -> tuple[Spec, float]:
    """(a placeholder item's x, y in a Spec, the height above home) from target_m or lat/lon/alt."""
    local = "target_m" in e
    geo = [k for k in ("lat_deg", "lon_deg") if k in e]
    if local and (geo or "altitude_m" in e):
        raise PlanError(f"{where} give target_m or lat_deg, lon_deg, altitude_m, not both")
    if local:
        n, east, d = _vector(where, "target_m", e["target_m"], 3)
        return Spec(it.make(0, REL_INT), (n, east)), -d
    if geo:
        if len(geo) != 2:
            raise PlanError(f"{where} needs both lat_deg and lon_deg")
        lat = _number(where, "lat_deg", e["lat_deg"], -90.0, 90.0)
        lon = _number(where, "lon_deg", e["lon_deg"], -180.0, 180.0)
        if need_altitude and "altitude_m" not in e:
            raise PlanError(f"{where} needs altitude_m (above home) with lat_deg, lon_deg")
        alt = _number(where, "altitude_m", e["altitude_m"]) if "altitude_m" in e else NAN
        return Spec(it.make(0, REL_INT, x=round(lat * it.DEG_E7), y=round(lon * it.DEG_E7))), alt
    if need_altitude:
        raise PlanError(f"{where} needs a position: target_m = [north, east, down] or lat_deg, lon_deg, altitude_m")
    return Spec(it.make(0, REL_INT)), NAN          # lat, lon 0: where the vehicle is


def _items(where0: str, entries: Any) -> tuple[Spec, ...]:
    out = []
    for k, e in enumerate(_array(where0, "items", entries)):
        where = f"{where0.rstrip(']')}.items #{k + 1}]"
        if not isinstance(e, dict):
            raise PlanError(f"{where} must be a table")
        name = e.get("command")
        if name not in ITEM_COMMANDS:
            raise PlanError(f"{where} command = {name!r}: expected one of {', '.join(ITEM_COMMANDS)}")
        allowed, required = ITEM_KEYS[name]
        tables.table(where, e, ("command", "autocontinue") + allowed, PlanError)
        for key in required:
            if key not in e:
                raise PlanError(f"{where} command {name!r} needs {key}")
        out.append(_item(where, name, e))
    return tuple(out)


def _item(where: str, name: str, e: dict[str, Any]) -> Spec:
    cmd = ITEM_COMMANDS[name]
    auto = e.get("autocontinue", True)
    if not isinstance(auto, bool):
        raise PlanError(f"{where} autocontinue = {auto!r}: expected true or false")
    yaw = _number(where, "yaw_deg", e["yaw_deg"], -360.0, 360.0) if "yaw_deg" in e else NAN
    if name == "takeoff":
        return Spec(it.make(cmd, REL_INT, p4=yaw, z=_number(where, "altitude_m", e["altitude_m"]), autocontinue=auto))
    if name in ("waypoint", "loiter_time", "loiter_unlim", "land"):
        spec, height = _position(where, e, need_altitude=name != "land")
        p1 = (_number(where, "hold_s", e.get("hold_s", 0.0), 0.0, validation.MAX_HOLD_S) if name == "waypoint" else
              _number(where, "time_s", e["time_s"], 0.0, validation.MAX_HOLD_S) if name == "loiter_time" else 0.0)
        p2 = _number(where, "acceptance_m", e.get("acceptance_m", 0.0), 0.0) if name == "waypoint" else 0.0
        item = spec.item._replace(command=cmd, param1=it.f32(p1), param2=it.f32(p2), param4=it.f32(yaw),
                                  z=it.f32(height if name != "land" else 0.0), autocontinue=int(auto))
        return spec._replace(item=item)
    if name == "rtl":
        return Spec(it.make(cmd, M.MAV_FRAME_MISSION, autocontinue=auto))
    if name == "change_speed":
        kind = e.get("kind", "ground")
        if kind not in SPEED_KINDS:
            raise PlanError(f"{where} kind = {kind!r}: expected one of {', '.join(SPEED_KINDS)}")
        speed = _number(where, "speed_m_s", e["speed_m_s"], 0.0, validation.MAX_SPEED_M_S)
        return Spec(it.make(cmd, M.MAV_FRAME_MISSION, SPEED_KINDS[kind], speed, -1.0, 0.0, autocontinue=auto))
    to, repeat = e["to_item"], e["repeat"]
    for key, v in (("to_item", to), ("repeat", repeat)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise PlanError(f"{where} {key} = {v!r}: expected an integer >= 0 (to_item: the item's index from 0)")
    return Spec(it.make(cmd, M.MAV_FRAME_MISSION, float(to), float(repeat), autocontinue=auto))


def _fence(where0: str, entries: Any) -> tuple[Spec, ...]:
    out: list[Spec] = []
    for k, e in enumerate(_array(where0, "fence", entries)):
        where = f"{where0.rstrip(']')}.fence #{k + 1}]"
        kind = e.get("type") if isinstance(e, dict) else None
        if kind not in FENCE_TYPES:
            raise PlanError(f"{where} type = {kind!r}: expected one of {', '.join(FENCE_TYPES)}")
        cmd = FENCE_TYPES[kind]
        if kind.startswith("circle"):
            tables.table(where, e, ("type", "center_m", "center_deg", "radius_m"), PlanError)
            radius = _number(where, "radius_m", e.get("radius_m"), 0.0)
            if ("center_m" in e) == ("center_deg" in e):
                raise PlanError(f"{where} needs center_m = [north, east] or center_deg = [lat, lon]")
            key = "center_m" if "center_m" in e else "center_deg"
            out.append(_ne_point(where, key, e[key], it.make(cmd, REL_INT, radius)))
            continue
        tables.table(where, e, ("type", "vertices_m", "vertices_deg"), PlanError)
        if ("vertices_m" in e) == ("vertices_deg" in e):
            raise PlanError(f"{where} needs vertices_m = [[north, east], ...] or vertices_deg = [[lat, lon], ...]")
        key = "vertices_m" if "vertices_m" in e else "vertices_deg"
        vertices = e[key]
        if not isinstance(vertices, list) or len(vertices) < 3:
            raise PlanError(f"{where} {key}: expected a list of at least 3 points")
        for i, v in enumerate(vertices):
            out.append(_ne_point(where, f"{key}[{i}]", v, it.make(cmd, REL_INT, float(len(vertices)))))
    return tuple(out)


def _ne_point(where: str, key: str, v: Any, item: MissionItem) -> Spec:
    """``item`` at ``v``: [north, east] metres (``key`` ..._m, placed later) or [lat, lon] degrees."""
    a, b = _vector(where, key, v, 2)
    if "_m" in key:
        return Spec(item, (a, b))
    return Spec(item._replace(x=round(_lat(where, a) * it.DEG_E7), y=round(_lon(where, b) * it.DEG_E7)))


def _lat(where: str, v: float) -> float:
    return _number(where, "latitude", v, -90.0, 90.0)


def _lon(where: str, v: float) -> float:
    return _number(where, "longitude", v, -180.0, 180.0)


def _rally(where0: str, entries: Any) -> tuple[Spec, ...]:
    out = []
    for k, e in enumerate(_array(where0, "rally", entries)):
        where = f"{where0.rstrip(']')}.rally #{k + 1}]"
        tables.table(where, e, POSITION_KEYS, PlanError)
        spec, height = _position(where, e, need_altitude=True)
        out.append(spec._replace(item=spec.item._replace(command=it.RALLY_POINT, z=it.f32(height))))
    return tuple(out)


# -- QGroundControl .plan ----------------------------------------------------------------------
def read_plan_file(path: str) -> ScenarioPlan:
    """A QGroundControl plan (JSON: ``mission.items`` of SimpleItem, ``geoFence`` circles and
    polygons, ``rallyPoints``) as items; DO_JUMP's target is the item's ``doJumpId`` there (QGC's
    convention), the item's index here. Complex items (surveys, corridor scans) are refused."""
    text = textfile.read_text(path, "plan file", PlanError, textfile.MAX_PLAN_BYTES)
    return parse_plan(textfile.parse_json(text, path, PlanError, "a QGroundControl plan (JSON)"), path)


def parse_plan(data: Any, path: str) -> ScenarioPlan:
    """The plan of a parsed QGroundControl plan file ``path`` (see :func:`read_plan_file`)."""
    if not isinstance(data, dict) or data.get("fileType") != "Plan":
        raise PlanError(f'{path}: not a QGroundControl plan (fileType "Plan" expected)')
    mission = data.get("mission", {})
    if not isinstance(mission, dict) or not isinstance(mission.get("items", []), list):
        raise PlanError(f"{path}: mission.items must be a list")
    raw = mission.get("items", [])
    ids = {}
    for k, e in enumerate(raw):
        if not isinstance(e, dict) or e.get("type") != "SimpleItem":
            kind = e.get("complexItemType", e.get("type")) if isinstance(e, dict) else type(e).__name__
            raise PlanError(f"{path}: mission item {k + 1}: {kind!r} not supported (only SimpleItem: waypoints, "
                            "take-off, land, RTL, loiter, speed, jump)")
        if "doJumpId" in e:
            ids[e["doJumpId"]] = k
    items = tuple(Spec(_plan_item(path, k, e, ids)) for k, e in enumerate(raw))
    return ScenarioPlan(path, items, _plan_fence(path, data.get("geoFence", {})),
                        _plan_rally(path, data.get("rallyPoints", {})))


def _plan_params(where: str, e: dict[str, Any]) -> list[float]:
    params = e.get("params")
    if not isinstance(params, list) or len(params) != 7:
        raise PlanError(f"{where}: params must be a list of 7 values (null: NaN)")
    out = []
    for i, v in enumerate(params):
        if v is None:
            out.append(NAN)
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            raise PlanError(f"{where}: param{i + 1} = {v!r} is not a number")
        else:
            out.append(float(v))
    return out


def _plan_item(path: str, k: int, e: dict[str, Any], ids: dict[Any, int]) -> MissionItem:
    where = f"{path}: mission item {k + 1}"
    for key in ("command", "frame"):
        v = e.get(key)
        if isinstance(v, bool) or not isinstance(v, int):
            raise PlanError(f"{where}: {key} = {v!r}: expected an integer")
    command, frame = int(e["command"]), int(e["frame"])
    p = _plan_params(where, e)
    if command == it.DO_JUMP:
        target = int(p[0]) if math.isfinite(p[0]) else p[0]
        if target not in ids:
            raise PlanError(f"{where}: DO_JUMP to doJumpId {p[0]:g}, which no item has")
        p[0] = float(ids[target])
    if frame in it.GLOBAL_FRAMES:
        x, y = _degE7(where, p[4], -90.0, 90.0, "latitude"), _degE7(where, p[5], -180.0, 180.0, "longitude")
    else:
        x, y = (round(v) if math.isfinite(v) else 0 for v in (p[4], p[5]))
    auto = e.get("autoContinue", True)
    return it.make(command, frame, p[0], p[1], p[2], p[3], x, y, p[6], int(bool(auto)))


def _degE7(where: str, v: float, lo: float, hi: float, what: str) -> int:
    if not math.isfinite(v) or not lo <= v <= hi:
        raise PlanError(f"{where}: {what} {v!r} outside [{lo:g}, {hi:g}]")
    return round(v * it.DEG_E7)


def _plan_fence(path: str, fence: Any) -> tuple[Spec, ...]:
    if not isinstance(fence, dict):
        raise PlanError(f"{path}: geoFence must be an object")
    out: list[Spec] = []
    for k, c in enumerate(fence.get("circles", [])):
        where = f"{path}: geoFence circle {k + 1}"
        circle = c.get("circle", {}) if isinstance(c, dict) else {}
        center, radius = circle.get("center"), circle.get("radius")
        if not (isinstance(center, list) and len(center) == 2) or isinstance(radius, bool) \
                or not isinstance(radius, (int, float)):
            raise PlanError(f"{where}: needs circle.center [lat, lon] and circle.radius")
        cmd = it.CIRCLE_INCLUSION if c.get("inclusion", True) else it.CIRCLE_EXCLUSION
        out.append(Spec(it.make(cmd, REL_INT, float(radius), x=_degE7(where, center[0], -90, 90, "latitude"),
                                y=_degE7(where, center[1], -180, 180, "longitude"))))
    for k, poly in enumerate(fence.get("polygons", [])):
        where = f"{path}: geoFence polygon {k + 1}"
        vertices = poly.get("polygon") if isinstance(poly, dict) else None
        if not isinstance(vertices, list) or not all(isinstance(v, list) and len(v) == 2 for v in vertices):
            raise PlanError(f"{where}: polygon must be a list of [lat, lon]")
        cmd = it.POLYGON_INCLUSION if poly.get("inclusion", True) else it.POLYGON_EXCLUSION
        for v in vertices:
            out.append(Spec(it.make(cmd, REL_INT, float(len(vertices)), x=_degE7(where, v[0], -90, 90, "latitude"),
                                    y=_degE7(where, v[1], -180, 180, "longitude"))))
    return tuple(out)


def _plan_rally(path: str, rally: Any) -> tuple[Spec, ...]:
    if not isinstance(rally, dict) or not isinstance(rally.get("points", []), list):
        raise PlanError(f"{path}: rallyPoints.points must be a list of [lat, lon, alt]")
    out = []
    for k, v in enumerate(rally.get("points", [])):
        where = f"{path}: rally point {k + 1}"
        if not (isinstance(v, list) and len(v) == 3):
            raise PlanError(f"{where}: expected [lat, lon, altitude above home]")
        out.append(Spec(it.make(it.RALLY_POINT, REL_INT, x=_degE7(where, v[0], -90, 90, "latitude"),
                                y=_degE7(where, v[1], -180, 180, "longitude"), z=_number(where, "altitude", v[2]))))
    return tuple(out)
