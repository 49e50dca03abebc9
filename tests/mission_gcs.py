"""A pymavlink ground station talking to the firmware's protocol object directly (no sockets):
the mission transfer as a GCS drives it, on synthetic simulation time."""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as M

from fc_firmware.vehicle.autopilot import Autopilot
from fc_firmware.vehicle.inner_loop import Sample
from fc_firmware.mavlink.protocol import GroundStationProtocol
from fc_firmware.navigator.mission import items as it
from fc_firmware.parameters.param_table import make_param_table
from simlink.geo import PX4_SITL_HOME, to_global

HOME = PX4_SITL_HOME
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def vehicle(**params) -> GroundStationProtocol:
    """A protocol with an autopilot that has seen one level sample at PX4's SITL home (origin, home)."""
    p = make_param_table()
    p.update(params)
    ap = Autopilot(p)
    ap.origin = HOME
    ap.plant_ok = True
    ap.step(Sample(0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0))
    return GroundStationProtocol(ap)


def waypoint(north_m: float, east_m: float, height_m: float, hold_s: float = 0.0, command: int = it.WAYPOINT,
             **fields) -> it.MissionItem:
    p = to_global(HOME, north_m, east_m, 0.0)
    item = it.make(command, REL, hold_s, x=round(p.lat_deg * 1e7), y=round(p.lon_deg * 1e7), z=height_m)
    return item._replace(**fields)


def item_message(item: it.MissionItem, seq: int, mission_type: int = it.MISSION, current: int = 0):
    return M.MAVLink_mission_item_int_message(1, 1, seq, item.frame, item.command, current, item.autocontinue,
                                              item.param1, item.param2, item.param3, item.param4, item.x, item.y,
                                              item.z, mission_type)


def texts(msgs):
    """The STATUSTEXTs among ``msgs``, chunks (same id) joined."""
    out: list[str] = []
    last_id = None
    for m in msgs:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id and m.id == last_id:
            out[-1] += m.text
        else:
            out.append(m.text)
        last_id = m.id
    return out


def same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


class Gcs:
    """One ground station (system, component) on the vehicle's protocol ``g``."""

    def __init__(self, g: GroundStationProtocol, system: int = 255, component: int = 190) -> None:
        self.g = g
        self.mav = M.MAVLink(None, srcSystem=system, srcComponent=component)
        self.rx = M.MAVLink(None)
        self.now_us = 0

    def send(self, msg) -> list:
        """``msg`` packed and decoded as the firmware receives it; the replies (decoded too)."""
        m = self.rx.decode(bytearray(msg.pack(self.mav)))
        return [self.rx.decode(bytearray(r.msg.pack(self.mav))) for r in self.g.handle(m, self.now_us)]

    def upload(self, items, mission_type: int = it.MISSION, current: int | None = None) -> tuple[int, list]:
        """A complete upload as MAVSDK / QGC do it; (the MISSION_ACK result, every reply seen)."""
        seen = self.send(M.MAVLink_mission_count_message(1, 1, len(items), mission_type))
        replies = list(seen)
        while True:
            ack = [r for r in replies if r.get_type() == "MISSION_ACK"]
            if ack:
                return ack[0].type, seen
            req = [r for r in replies if r.get_type() == "MISSION_REQUEST_INT"]
            assert req, f"no request and no ack: {replies}"
            seq = req[0].seq
            replies = self.send(item_message(items[seq], seq, mission_type, int(seq == (current or 0))))
            seen += replies

    def download(self, mission_type: int = it.MISSION, legacy: bool = False) -> list:
        """A complete download: the MISSION_ITEM_INTs (then the GCS's MISSION_ACK)."""
        count = [r for r in self.send(M.MAVLink_mission_request_list_message(1, 1, mission_type))
                 if r.get_type() == "MISSION_COUNT"][0].count
        out = []
        for seq in range(count):
            req = (M.MAVLink_mission_request_message if legacy else M.MAVLink_mission_request_int_message)
            items = [r for r in self.send(req(1, 1, seq, mission_type)) if r.get_type() == "MISSION_ITEM_INT"]
            assert len(items) == 1 and items[0].seq == seq
            out.append(items[0])
        self.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, mission_type))
        return out

    def stored(self, mission_type: int = it.MISSION) -> list[tuple]:
        """The downloaded plan as comparable tuples (NaN as a string)."""
        return [tuple("nan" if isinstance(v, float) and math.isnan(v) else v
                      for v in (m.command, m.frame, m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z,
                                m.autocontinue)) for m in self.download(mission_type)]


def as_tuples(items) -> list[tuple]:
    return [tuple("nan" if isinstance(v, float) and math.isnan(v) else v
                  for v in (i.command, i.frame, i.param1, i.param2, i.param3, i.param4, i.x, i.y, i.z,
                            i.autocontinue)) for i in items]
