"""``quadsitl mission upload | download | clear | start``: the mission microservice from the command line.

``upload FILE`` sends a QGroundControl ``.plan`` (JSON: its mission, geofence and rally points,
each type uploaded, an empty one clearing the vehicle's) or a ``QGC WPL 110`` waypoint file
(MAVProxy's ``wp save`` format: the mission only) to a running vehicle over MAVLink, as a ground
station does: ``MISSION_COUNT``, then each item the vehicle requests as ``MISSION_ITEM_INT``, until
its ``MISSION_ACK``. A refusal is printed with the vehicle's reason (its STATUSTEXT) and the
``MAV_MISSION_RESULT``, and exits 1; the vehicle keeps its previous plan. ``download [-o
FILE.plan]`` lists (and saves) the vehicle's plan, ``clear`` clears every type, ``start [ITEM]``
sends ``MAV_CMD_MISSION_START`` (arming on the ground, AUTO.MISSION).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from gcs_tools.client import DEFAULT_URL, NoVehicle, command, connect, result_name, say
from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission import plan as plan_mod
from fc_firmware.navigator.mission.items import MissionItem
from pymavlink.dialects.v20 import common as M
from simlink import textfile
from simlink.tables import TableError

TIMEOUT_S = 1.5                  # the mission protocol's default timeout before a message is resent
RETRIES = 5
TYPES = (it.MISSION, it.FENCE, it.RALLY)


class FileError(TableError):
    """A mission file that cannot be read (the message names the file and the line or item)."""


def result_text(result: int) -> str:
    enum = M.enums["MAV_MISSION_RESULT"]
    return enum[result].name if result in enum else str(result)


# -- files ---------------------------------------------------------------------------------------
def read_file(path: str) -> dict[int, list[MissionItem]]:
    """The plans in ``path``: a ``.plan`` (every type) or a ``QGC WPL 110`` file (the mission)."""
    text = textfile.read_text(path, "mission file", FileError, textfile.MAX_PLAN_BYTES)
    if text.startswith("QGC WPL"):
        return {it.MISSION: parse_wpl(text, path)}
    try:
        plan = plan_mod.parse_plan(textfile.parse_json(text, path, FileError, "a QGroundControl plan (JSON)"), path)
    except plan_mod.PlanError as exc:
        raise FileError(str(exc)) from None
    return {t: [s.item for s in specs] for t, specs in plan.by_type().items()}


def parse_wpl(text: str, path: str) -> list[MissionItem]:
    """A ``QGC WPL 110`` file ``path`` (its ``text``): ``seq current frame command p1 p2 p3 p4 x y z
    autocontinue`` per line (x, y in degrees in the global frames), the items in file order."""
    lines = text.splitlines()
    if not lines or not lines[0].startswith("QGC WPL 110"):
        raise FileError(f"{path}: not a QGC WPL 110 waypoint file")
    out: list[MissionItem] = []
    for n, line in enumerate(lines[1:], start=2):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 12:
            raise FileError(f"{path}: line {n}: {len(fields)} fields, a waypoint line has 12")
        try:
            seq, _current, frame, cmd = (int(f) for f in fields[:4])
            p = [float(f) for f in fields[4:11]]
            auto = int(fields[11])
        except ValueError as exc:
            raise FileError(f"{path}: line {n}: {exc}") from None
        if seq != len(out):
            raise FileError(f"{path}: line {n}: item {seq} out of order (expected {len(out)})")
        if frame in it.GLOBAL_FRAMES:
            if not (math.isfinite(p[4]) and math.isfinite(p[5])):
                raise FileError(f"{path}: line {n}: latitude and longitude must be finite")
            x, y = round(p[4] * it.DEG_E7), round(p[5] * it.DEG_E7)
        else:
            x, y = (round(v) if math.isfinite(v) else 0 for v in p[4:6])
        out.append(it.make(cmd, frame, p[0], p[1], p[2], p[3], x, y, p[6], auto))
    return out


def _null(v: float) -> float | None:
    return None if math.isnan(v) else v


def plan_json(plans: dict[int, list[MissionItem]]) -> dict[str, Any]:
    """A QGroundControl plan of the vehicle's plans (DO_JUMP targets as QGC's doJumpId: index + 1)."""
    items = []
    for k, i in enumerate(plans.get(it.MISSION, [])):
        params = [i.param1, i.param2, i.param3, i.param4, i.x, i.y, i.z]
        if i.frame in it.GLOBAL_FRAMES:
            params[4], params[5] = i.lat_deg, i.lon_deg
        if i.command == it.DO_JUMP:
            params[0] = i.param1 + 1
        items.append({"type": "SimpleItem", "command": i.command, "frame": i.frame, "doJumpId": k + 1,
                      "autoContinue": bool(i.autocontinue), "params": [_null(float(v)) for v in params]})
    circles, polygons, fence = [], [], plans.get(it.FENCE, [])
    k = 0
    while k < len(fence):
        i = fence[k]
        if i.command in (it.CIRCLE_INCLUSION, it.CIRCLE_EXCLUSION):
            circles.append({"circle": {"center": [i.lat_deg, i.lon_deg], "radius": i.param1},
                            "inclusion": i.command == it.CIRCLE_INCLUSION, "version": 1})
            k += 1
            continue
        n = int(i.param1)
        polygons.append({"polygon": [[v.lat_deg, v.lon_deg] for v in fence[k:k + n]],
                         "inclusion": i.command == it.POLYGON_INCLUSION, "version": 1})
        k += n
    rally = [[i.lat_deg, i.lon_deg, i.z] for i in plans.get(it.RALLY, [])]
    return {"fileType": "Plan", "version": 1, "groundStation": "quadsitl",
            "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "items": items},
            "geoFence": {"version": 2, "circles": circles, "polygons": polygons},
            "rallyPoints": {"version": 2, "points": rally}}


# -- the protocol, the ground station's side -------------------------------------------------------
class Texts:
    """The vehicle's STATUSTEXTs, MAVLink 2 chunks (one id) joined."""

    def __init__(self) -> None:
        self.parts: dict[int, str] = {}
        self.last = ""

    def add(self, m: Any) -> None:
        if not m.id:
            self.last = m.text
            return
        self.parts[m.id] = self.parts.get(m.id, "") + m.text
        if len(m.text) < 50:
            self.last = self.parts.pop(m.id)


def upload(conn, mission_type: int, items: list[MissionItem]) -> tuple[int, str]:
    """One type's upload; (the MAV_MISSION_RESULT, the vehicle's last STATUSTEXT)."""
    texts = Texts()
    sys_id, comp = conn.target_system, conn.target_component

    def send_count() -> None:
        conn.mav.mission_count_send(sys_id, comp, len(items), mission_type)

    resend, tries, last = send_count, 0, time.monotonic()
    resend()
    while True:
        m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "STATUSTEXT"],
                            blocking=True, timeout=0.2)
        if m is None:
            if time.monotonic() - last > TIMEOUT_S:
                tries += 1
                if tries > RETRIES:
                    raise NoVehicle(f"{it.TYPE_NAMES[mission_type]} upload: no answer after {RETRIES} retries")
                resend()
                last = time.monotonic()
            continue
        if m.get_type() == "STATUSTEXT":
            texts.add(m)
            continue
        if m.mission_type != mission_type or m.target_system != conn.mav.srcSystem:
            continue
        if m.get_type() == "MISSION_ACK":
            time.sleep(0.05)                  # the reason's STATUSTEXT follows the ACK
            while (t := conn.recv_match(type="STATUSTEXT", blocking=False)) is not None:
                texts.add(t)
            return m.type, texts.last
        seq = m.seq
        if not 0 <= seq < len(items):
            continue
        i = items[seq]

        def send_item(i: MissionItem = i, seq: int = seq) -> None:
            conn.mav.send(it.to_message(i, seq, mission_type, seq == 0 and mission_type == it.MISSION, sys_id, comp))

        resend, tries, last = send_item, 0, time.monotonic()
        resend()


def download(conn, mission_type: int) -> list[MissionItem]:
    sys_id, comp = conn.target_system, conn.target_component
    for _ in range(RETRIES):
        conn.mav.mission_request_list_send(sys_id, comp, mission_type)
        m = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=TIMEOUT_S)
        if m is not None and m.mission_type == mission_type:
            break
    else:
        raise NoVehicle(f"{it.TYPE_NAMES[mission_type]} download: no MISSION_COUNT")
    out: list[MissionItem] = []
    while len(out) < m.count:
        for _ in range(RETRIES):
            conn.mav.mission_request_int_send(sys_id, comp, len(out), mission_type)
            r = conn.recv_match(type=["MISSION_ITEM_INT", "MISSION_ACK"], blocking=True, timeout=TIMEOUT_S)
            if r is not None and r.get_type() == "MISSION_ACK" and r.mission_type == mission_type:
                raise NoVehicle(f"{it.TYPE_NAMES[mission_type]} download refused: {result_text(r.type)}")
            if r is not None and r.mission_type == mission_type and r.seq == len(out):
                out.append(it.from_item_int(r))
                break
        else:
            raise NoVehicle(f"{it.TYPE_NAMES[mission_type]} download: no item {len(out)}")
    conn.mav.mission_ack_send(sys_id, comp, M.MAV_MISSION_ACCEPTED, mission_type)
    return out


# -- subcommands -----------------------------------------------------------------------------------
def cmd_upload(a) -> int:
    try:
        plans = read_file(a.file)
    except FileError as exc:
        print(f"quadsitl mission upload: {exc}", file=sys.stderr, flush=True)
        return 2
    conn = connect(a.url, a.timeout, a.signing_key)
    failed = 0
    for mission_type in TYPES:
        if mission_type not in plans:
            continue
        items = plans[mission_type]
        result, reason = upload(conn, mission_type, items)
        name = it.TYPE_NAMES[mission_type]
        if result == M.MAV_MISSION_ACCEPTED:
            say(f"{name}: {len(items)} items uploaded" if items else f"{name}: cleared (none in the file)")
        else:
            failed += 1
            say(f"{name}: refused, {result_text(result)}" + (f": {reason}" if reason else ""))
    return 1 if failed else 0


def cmd_download(a) -> int:
    conn = connect(a.url, a.timeout, a.signing_key)
    plans = {t: download(conn, t) for t in TYPES}
    for t in TYPES:
        say(f"{it.TYPE_NAMES[t]}: {len(plans[t])} items")
        for k, i in enumerate(plans[t]):
            say(f"  {k:3d} {it.describe(i)}")
    if a.output:
        Path(a.output).write_text(json.dumps(plan_json(plans), indent=4) + "\n")
        say(f"saved {a.output}")
    return 0


def cmd_clear(a) -> int:
    conn = connect(a.url, a.timeout, a.signing_key)
    for _ in range(RETRIES):
        conn.mav.mission_clear_all_send(conn.target_system, conn.target_component, M.MAV_MISSION_TYPE_ALL)
        m = conn.recv_match(type="MISSION_ACK", blocking=True, timeout=TIMEOUT_S)
        if m is not None:
            say(f"clear: {result_text(m.type)}")
            return 0 if m.type == M.MAV_MISSION_ACCEPTED else 1
    raise NoVehicle("clear: no MISSION_ACK")


def cmd_start(a) -> int:
    conn = connect(a.url, a.timeout, a.signing_key)
    r = command(conn, M.MAV_CMD_MISSION_START, float(a.item), 0.0)
    say(f"mission start: {result_name(r)}")
    return 0 if r == M.MAV_RESULT_ACCEPTED else 1


def run(a) -> int:
    try:
        return a.mission_func(a)
    except NoVehicle as exc:
        print(f"quadsitl mission {a.action}: {exc}", file=sys.stderr, flush=True)
        return 1
    except KeyboardInterrupt:
        return 130


def add_subcommands(sub) -> None:
    p = sub.add_parser("mission", help="upload, download, clear or start the vehicle's mission (.plan, QGC WPL)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = p.add_subparsers(dest="action", required=True)

    def common(q):
        q.add_argument("--url", default=DEFAULT_URL, help=f"MAVLink connection string (default {DEFAULT_URL})")
        q.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the vehicle")
        q.add_argument("--signing-key", metavar="FILE", help="sign what is sent (MAVLink 2 signing key file)")

    q = actions.add_parser("upload", help="send a .plan (mission, geofence, rally points) or QGC WPL file")
    q.add_argument("file", help="FILE.plan (QGroundControl) or a QGC WPL 110 waypoint file")
    common(q)
    q.set_defaults(mission_func=cmd_upload)
    q = actions.add_parser("download", help="list the vehicle's mission, geofence and rally points")
    q.add_argument("-o", "--output", help="also save them as a QGroundControl .plan")
    common(q)
    q.set_defaults(mission_func=cmd_download)
    q = actions.add_parser("clear", help="clear the mission, geofence and rally points")
    common(q)
    q.set_defaults(mission_func=cmd_clear)
    q = actions.add_parser("start", help="MAV_CMD_MISSION_START: arm on the ground and fly AUTO.MISSION")
    q.add_argument("item", nargs="?", type=int, default=-1, help="the first item (default: the current one)")
    common(q)
    q.set_defaults(mission_func=cmd_start)
    p.set_defaults(func=run)
