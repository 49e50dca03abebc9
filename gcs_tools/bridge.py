"""``quadsitl bridge``: vehicles' MAVLink telemetry -> JSON on zenoh keys (and, optionally, back).

Keys (``<sysid>`` the vehicle's MAVLink system id); every sample carries ``time_s``, the vehicle's
simulation time (from ``time_boot_ms``/``time_usec``), and ``sysid``:

  quadsitl/<sysid>/inertia    {"jx": Ĵx, "jy": Ĵy, "mode": "fixed|MIAC|MRAC", "converged": bool}   (5 Hz)
  quadsitl/<sysid>/attitude   {"roll_deg", "pitch_deg", "yaw_deg", "p_deg_s", "q_deg_s", "r_deg_s"}  (10 Hz)
  quadsitl/<sysid>/motors     {"omega_rad_s": [w1, w2, w3, w4]}                                         (5 Hz)
  quadsitl/<sysid>/status     {"link": "up|lost", "armed", "mode", "system_status", "errors"}          (1 Hz + changes)
  quadsitl/bridge/status      {"vehicles": [...], "setpoints_forwarded", "setpoints_rejected", "last_rejection",
                               "limits": {"<sysid>": {"SP_TILT_MAX", "SP_YAWR_MAX", "SP_CLIMB_MAX", "from_vehicle"}}}

Reverse path (``--setpoints``, off by default): JSON on ``quadsitl/<sysid>/setpoint``
``{"roll_deg": .., "pitch_deg": .., "yaw_rate_deg_s": .., "thrust": ..}`` is validated by the same
function the firmware applies to SET_ATTITUDE_TARGET (fc_firmware.setpoints.attitude_targets), with that vehicle's
limits (LIMIT_PARAMS: read with PARAM_REQUEST_READ when the vehicle is first seen and again after
its link came back, re-requested with each of its heartbeats until all have arrived, updated from
every PARAM_VALUE for them; the firmware's defaults until then), and forwarded as one; malformed or
invalid JSON is rejected and counted.

Zenoh: by default an embedded peer listening on tcp/127.0.0.1:7447 with multicast scouting off;
``--zenoh-listen``/``--zenoh-connect`` set endpoints, ``--zenoh-mode router`` makes the bridge a
router that subscribers on other machines connect to (docs/zenoh.md).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import queue
import selectors
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from simlink.process import logger  # noqa: E402
from fc_firmware.commander.commander import MODE_NAMES_PX4, mode_of_custom  # noqa: E402
from fc_firmware.parameters.param_table import make_param_table  # noqa: E402
from fc_firmware.mavlink.param_service import decode_param  # noqa: E402
from simlink.rotation import euler_to_quat  # noqa: E402
from fc_firmware.setpoints.attitude_targets import from_attitude_target
from fc_firmware.setpoints.types import SetpointRejected, TiltSetpoint  # noqa: E402

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
LAW_NAMES = {0: "fixed", 1: "MIAC", 2: "MRAC"}
LINK_LOST_S = 3.0
SETPOINT_KEYS = {"roll_deg", "pitch_deg", "yaw_rate_deg_s", "thrust"}
LIMIT_PARAMS = ("SP_TILT_MAX", "SP_YAWR_MAX", "SP_CLIMB_MAX")    # what from_attitude_target reads
_DEFAULTS = make_param_table()
DEFAULT_LIMITS = {n: _DEFAULTS[n] for n in LIMIT_PARAMS}
FIRMWARE_DEFAULTS = {p.name: _DEFAULTS[p.name] for p in _DEFAULTS}


say = logger("quadsitl bridge")          # one write per line (children share this stderr)


def zenoh_config(mode: str = "peer", listen: list[str] | None = None, connect: list[str] | None = None):
    """A zenoh Config: loopback peer by default, multicast scouting off (no traffic off this machine)."""
    import zenoh
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def parse_setpoint(payload: str, limits: dict | None = None):
    """SET_ATTITUDE_TARGET for a JSON setpoint, validated as the firmware validates with ``limits``
    (LIMIT_PARAMS -> value; default: the firmware's defaults); raises ValueError."""
    try:
        d = json.loads(payload)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"not JSON: {exc}") from None
    if not isinstance(d, dict):
        raise ValueError("expected a JSON object")
    unknown = set(d) - SETPOINT_KEYS
    if unknown:
        raise ValueError(f"unknown keys {sorted(unknown)}; allowed {sorted(SETPOINT_KEYS)}")
    values = {"roll_deg": 0.0, "pitch_deg": 0.0, "yaw_rate_deg_s": 0.0, "thrust": 0.5}
    for k, v in d.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{k}: expected a number, got {v!r}")
        values[k] = float(v)
    if not all(math.isfinite(v) for v in values.values()):
        raise ValueError("values must be finite")
    q = euler_to_quat(math.radians(values["roll_deg"]), math.radians(values["pitch_deg"]), 0.0)
    msg = M.MAVLink_set_attitude_target_message(
        0, 0, 1, M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
        list(q), 0.0, 0.0, math.radians(values["yaw_rate_deg_s"]), values["thrust"])
    try:
        # the vehicle's limits over the firmware's defaults (what from_attitude_target reads beyond them)
        from_attitude_target(msg, TiltSetpoint(), {**FIRMWARE_DEFAULTS, **(limits or DEFAULT_LIMITS)})
    except SetpointRejected as exc:
        raise ValueError(str(exc)) from None
    return msg


@dataclass
class VehicleState:
    sysid: int
    conn: Any
    time_s: float = 0.0
    last_seen: float = 0.0
    link: str = "up"
    inertia: dict = field(default_factory=dict)
    status: dict = field(default_factory=dict)
    limits: dict = field(default_factory=lambda: dict(DEFAULT_LIMITS))   # the setpoint limits in force
    limits_read: set = field(default_factory=set)                        # the ones the vehicle has sent


class Bridge:
    def __init__(self, urls: list[str], session, setpoints: bool, stamp_wall: bool = False) -> None:
        self.session = session
        self.stamp_wall = stamp_wall
        self.conns = []
        for url in urls:
            self.conns.append(mavutil.mavlink_connection(url, source_system=255, source_component=191,
                                                         dialect="common"))
        self.vehicles: dict[int, VehicleState] = {}
        self._pubs: dict[str, Any] = {}
        self.forwarded = 0
        self.rejected = 0
        self.last_rejection = ""
        self._inbox: "queue.Queue[tuple[int, str]]" = queue.Queue()
        self._sub = session.declare_subscriber("quadsitl/*/setpoint", self._on_setpoint) if setpoints else None
        self._last_status = 0.0

    def put(self, key: str, value: dict) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(key)
        if self.stamp_wall:          # benchmark only: publish wall time, for latency
            value = {**value, "pub_wall_ns": time.time_ns()}
        pub.put(json.dumps(value))

    # -- MAVLink -> zenoh --------------------------------------------------------------------
    def on_mavlink(self, conn, m) -> None:
        sysid = m.get_srcSystem()
        if m.get_srcComponent() != 1 or sysid == 255:
            return
        v = self.vehicles.get(sysid)
        new = v is None
        if v is None:
            v = self.vehicles[sysid] = VehicleState(sysid, conn)
            say(f"vehicle {sysid} seen")
        v.conn, v.last_seen = conn, time.monotonic()
        if v.link == "lost":
            v.link = "up"
            v.limits_read.clear()            # it may have restarted with other parameters: read again
            say(f"vehicle {sysid} back")
            self._publish_status(v)
        kind = m.get_type()
        if kind == "PARAM_VALUE" and m.param_id in LIMIT_PARAMS:
            self._on_limit(v, m)
        if new or (v.limits_read != set(LIMIT_PARAMS) and v.link == "up" and kind == "HEARTBEAT"):
            self.request_limits(v)           # on first sight, then with each heartbeat until all arrived
        base = f"quadsitl/{sysid}"
        if hasattr(m, "time_boot_ms"):
            v.time_s = m.time_boot_ms / 1000.0
        if kind == "NAMED_VALUE_FLOAT":
            v.inertia[m.name] = m.value
            if m.name == "EST_MODE" and {"EST_JX", "EST_JY", "EST_CONV"} <= v.inertia.keys():
                i = v.inertia
                self.put(f"{base}/inertia", {"sysid": sysid, "time_s": v.time_s, "jx": i["EST_JX"], "jy": i["EST_JY"],
                                             "mode": LAW_NAMES.get(int(i["EST_MODE"]), "?"),
                                             "converged": bool(i["EST_CONV"])})
                v.inertia = {}
        elif kind == "ATTITUDE":
            self.put(f"{base}/attitude", {"sysid": sysid, "time_s": v.time_s, "roll_deg": math.degrees(m.roll),
                                          "pitch_deg": math.degrees(m.pitch), "yaw_deg": math.degrees(m.yaw),
                                          "p_deg_s": math.degrees(m.rollspeed), "q_deg_s": math.degrees(m.pitchspeed),
                                          "r_deg_s": math.degrees(m.yawspeed)})
        elif kind == "ACTUATOR_OUTPUT_STATUS":
            v.time_s = m.time_usec / 1e6
            self.put(f"{base}/motors", {"sysid": sysid, "time_s": v.time_s, "omega_rad_s": list(m.actuator[:4])})
        elif kind == "HEARTBEAT":
            v.status.update(armed=bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED),
                            mode=MODE_NAMES_PX4.get(mode_of_custom(m.custom_mode), str(m.custom_mode)),
                            system_status=M.enums["MAV_STATE"][m.system_status].name
                            if m.system_status in M.enums["MAV_STATE"] else m.system_status)
            self._publish_status(v)
        elif kind == "SYS_STATUS":
            v.status["errors"] = m.errors_comm

    def request_limits(self, v: VehicleState) -> None:
        for name in LIMIT_PARAMS:
            if name not in v.limits_read:
                v.conn.mav.param_request_read_send(v.sysid, 1, name.encode(), -1)

    def _on_limit(self, v: VehicleState, m) -> None:
        value = decode_param(m.param_value, m.param_type)
        if not math.isfinite(value):
            return
        if m.param_id not in v.limits_read or v.limits[m.param_id] != value:
            say(f"vehicle {v.sysid}: setpoint limit {m.param_id} = {value:g}")
        v.limits[m.param_id] = value
        v.limits_read.add(m.param_id)

    def _publish_status(self, v: VehicleState) -> None:
        self.put(f"quadsitl/{v.sysid}/status", {"sysid": v.sysid, "time_s": v.time_s, "link": v.link, **v.status})

    def housekeeping(self) -> None:
        now = time.monotonic()
        for v in self.vehicles.values():
            if v.link == "up" and now - v.last_seen > LINK_LOST_S:
                v.link = "lost"
                say(f"vehicle {v.sysid} lost (no MAVLink for {LINK_LOST_S:g} s)")
                self._publish_status(v)
        if now - self._last_status >= 1.0:
            self._last_status = now
            for c in self.conns:      # a GCS heartbeat, so vehicles count us as a ground station
                c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.put("quadsitl/bridge/status", {"vehicles": sorted(self.vehicles), "setpoints_forwarded": self.forwarded,
                                                "setpoints_rejected": self.rejected,
                                                "last_rejection": self.last_rejection,
                                                "limits": {str(v.sysid): {**v.limits,
                                                                          "from_vehicle": v.limits_read == set(LIMIT_PARAMS)}
                                                           for v in self.vehicles.values()}})

    # -- zenoh -> MAVLink (optional) ---------------------------------------------------------
    def _on_setpoint(self, sample) -> None:   # zenoh's thread: only queue
        try:
            sysid = int(str(sample.key_expr).split("/")[1])
            payload = sample.payload.to_string()
        except (ValueError, IndexError, UnicodeDecodeError):
            sysid, payload = -1, ""
        self._inbox.put((sysid, payload))

    def forward_setpoints(self) -> None:
        while True:
            try:
                sysid, payload = self._inbox.get_nowait()
            except queue.Empty:
                return
            v = self.vehicles.get(sysid)
            try:
                if v is None:
                    raise ValueError(f"no vehicle with system id {sysid}")
                msg = parse_setpoint(payload, v.limits)
            except ValueError as exc:
                self.rejected += 1
                self.last_rejection = f"quadsitl/{sysid}/setpoint: {exc}"
                say(f"setpoint rejected ({self.rejected}): {self.last_rejection}")
                continue
            msg.target_system = sysid
            msg.time_boot_ms = int(v.time_s * 1000) & 0xFFFFFFFF
            v.conn.mav.send(msg)
            self.forwarded += 1

    def run(self, duration: float) -> None:
        sel = selectors.DefaultSelector()
        for c in self.conns:
            sel.register(c.port.fileno(), selectors.EVENT_READ, c)
        end = time.monotonic() + duration if duration else math.inf
        while time.monotonic() < end:
            for key, _ in sel.select(0.05):
                c = key.data
                while True:
                    m = c.recv_msg()
                    if m is None:
                        break
                    if m.get_type() != "BAD_DATA":
                        self.on_mavlink(c, m)
            self.forward_setpoints()
            self.housekeeping()


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--url", action="append", default=[], help="MAVLink stream to bridge (repeatable; "
                    "default udpin:127.0.0.1:14550+i for each of --instances)")
    ap.add_argument("--instances", type=int, default=1, help="with no --url: vehicles at udpin 14550 .. 14550+N-1")
    ap.add_argument("--zenoh-mode", choices=["peer", "router", "client"], default="peer")
    ap.add_argument("--zenoh-listen", action="append", default=None,
                    help=f"zenoh endpoint to listen on (repeatable; default {DEFAULT_LISTEN})")
    ap.add_argument("--zenoh-connect", action="append", default=[], help="zenoh endpoint to connect to (repeatable)")
    ap.add_argument("--setpoints", action="store_true", help="forward quadsitl/<sysid>/setpoint to the vehicles")
    ap.add_argument("--for", dest="duration", type=float, default=0.0, help="stop after this long (0: never)")
    ap.add_argument("--stamp-wall", action="store_true", help="add pub_wall_ns to samples (latency benchmarks)")


def main(a: argparse.Namespace) -> int:
    import zenoh
    urls = a.url or [f"udpin:127.0.0.1:{14550 + i}" for i in range(a.instances)]
    listen = a.zenoh_listen if a.zenoh_listen is not None else ([DEFAULT_LISTEN] if a.zenoh_mode != "client" else [])
    try:
        session = zenoh.open(zenoh_config(a.zenoh_mode, listen, a.zenoh_connect))
    except Exception as exc:    # zenoh raises ZError for a bad or busy endpoint
        say(f"error: cannot open zenoh session ({a.zenoh_mode}, listen {listen}, connect {a.zenoh_connect}): {exc}")
        return 2
    try:
        bridge = Bridge(urls, session, a.setpoints, a.stamp_wall)
    except Exception as exc:
        session.close()
        say(f"error: cannot open MAVLink {urls}: {exc}")
        return 2
    say(f"{' '.join(urls)} -> zenoh {a.zenoh_mode} (listen {listen}, connect {a.zenoh_connect}); "
        f"setpoints {'on' if a.setpoints else 'off'}")
    try:
        bridge.run(a.duration)
    except KeyboardInterrupt:
        pass
    finally:
        session.close()
    return 0


def watch_zenoh(a: argparse.Namespace) -> int:
    """``quadsitl watch --zenoh``: every vehicle's estimates, live, from zenoh."""
    import zenoh
    session = zenoh.open(zenoh_config("peer", [], a.zenoh_connect or [DEFAULT_LISTEN]))
    latest: dict[int, dict] = {}

    def on_sample(s):
        try:
            d = json.loads(s.payload.to_string())
            latest[int(d["sysid"])] = d
        except (ValueError, KeyError, TypeError):
            pass

    sub = session.declare_subscriber(a.key, on_sample)
    end = time.monotonic() + a.duration if a.duration else math.inf
    try:
        while time.monotonic() < end:
            time.sleep(a.period)
            if not latest:
                print("(waiting for samples on zenoh)", flush=True)
            for sysid, d in sorted(latest.items()):
                print(f"vehicle {sysid}: t={d.get('time_s', 0):8.2f} s  Jx_hat {d.get('jx', math.nan):.5f}  "
                      f"Jy_hat {d.get('jy', math.nan):.5f} kg m^2  {d.get('mode', '?')}"
                      f"{'  converged' if d.get('converged') else ''}", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        sub.undeclare()
        session.close()
    return 0
