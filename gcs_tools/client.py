"""Ground-station commands: setpoint, params, watch, excite, apply-inertia, arm, disarm.

Each talks MAVLink 2 through pymavlink to any vehicle URL (default: listen as a GCS on
udpin:127.0.0.1:14550, where the firmware sends) and fails with a clear message when no vehicle
answers within --timeout.
"""
from __future__ import annotations

import math
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from fc_firmware.commander.commander import FORCE_DISARM, MODE_OFFBOARD  # noqa: E402
from fc_firmware.mavlink.commands import CMD_APPLY_INERTIA, CMD_EXCITE  # noqa: E402
from fc_firmware.mavlink.param_service import decode_param, encode_param  # noqa: E402
from fc_firmware.mavlink import signing  # noqa: E402
from simlink.rotation import euler_to_quat  # noqa: E402

DEFAULT_URL = "udpin:127.0.0.1:14550"


class NoVehicle(RuntimeError):
    pass


def say(msg: str) -> None:
    print(msg, flush=True)


def connect(url: str, timeout: float, signing_key: str | None = None):
    """Open ``url`` and wait for a vehicle heartbeat; returns the pymavlink connection."""
    try:
        conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="common")
    except Exception as exc:  # pymavlink raises many kinds for a bad URL or a busy port
        raise NoVehicle(f"cannot open {url}: {exc}") from None
    if signing_key:
        try:
            signing.enable(conn.mav, signing.load_key(signing_key), link_id=2, sign_outgoing=True)
        except signing.SigningError as exc:
            raise NoVehicle(str(exc)) from None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if m is not None and m.get_srcComponent() == 1 and m.type != M.MAV_TYPE_GCS:
            conn.target_system, conn.target_component = m.get_srcSystem(), 1
            return conn
    conn.close()
    raise NoVehicle(f"no vehicle heartbeat on {url} within {timeout:g} s (is `quadsitl up` running?)")


class Heartbeat:
    """Sends a GCS heartbeat at most once a second, as ground stations do, from a polling loop."""

    def __init__(self, conn) -> None:
        self.conn = conn
        self.last = 0.0

    def tick(self) -> None:
        if time.monotonic() - self.last >= 1.0:
            self.last = time.monotonic()
            self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def command(conn, cmd: int, *params: float, timeout: float = 3.0) -> int:
    """COMMAND_LONG and its COMMAND_ACK result (raises NoVehicle without an answer)."""
    p = list(params) + [0.0] * (7 - len(params))
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        conn.mav.command_long_send(conn.target_system, conn.target_component, cmd, 0, *p)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if ack is not None and ack.command == cmd:
            return ack.result
    raise NoVehicle(f"no COMMAND_ACK for command {cmd} within {timeout:g} s")


def result_name(result: int) -> str:
    return M.enums["MAV_RESULT"][result].name if result in M.enums["MAV_RESULT"] else str(result)


def param_get(conn, name: str, timeout: float = 3.0) -> float:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        conn.mav.param_request_read_send(conn.target_system, conn.target_component, name.encode(), -1)
        m = conn.recv_match(type=["PARAM_VALUE", "STATUSTEXT"], blocking=True, timeout=0.5)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT" and "param" in m.text:
            raise NoVehicle(m.text)
        if m.get_type() == "PARAM_VALUE" and m.param_id == name:
            return decode_param(m.param_value, m.param_type)
    raise NoVehicle(f"no PARAM_VALUE for {name} within {timeout:g} s")


def param_set(conn, name: str, value: float, integer: bool, timeout: float = 3.0) -> tuple[float, str]:
    """Set and return (value the vehicle now holds, its STATUSTEXT if it refused)."""
    raw, ptype = encode_param(value, integer)
    deadline = time.monotonic() + timeout
    refusal = ""
    while time.monotonic() < deadline:
        conn.mav.param_set_send(conn.target_system, conn.target_component, name.encode(), raw, ptype)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            m = conn.recv_match(type=["PARAM_VALUE", "STATUSTEXT"], blocking=True, timeout=0.2)
            if m is None:
                continue
            if m.get_type() == "STATUSTEXT":
                refusal = m.text if name in m.text else refusal
            elif m.param_id == name:
                return decode_param(m.param_value, m.param_type), refusal
    raise NoVehicle(f"no PARAM_VALUE for {name} within {timeout:g} s")


def param_list(conn, timeout: float = 5.0) -> dict[str, tuple[int, float, int]]:
    conn.mav.param_request_list_send(conn.target_system, conn.target_component)
    params: dict[str, tuple[int, float, int]] = {}
    count = None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and (count is None or len(params) < count):
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if m is not None:
            count = m.param_count
            params[m.param_id] = (m.param_index, decode_param(m.param_value, m.param_type), m.param_type)
    if count is None or len(params) < count:
        raise NoVehicle(f"parameter list incomplete: {len(params)} of {count}")
    return params


# -- subcommands --------------------------------------------------------------------------------
def cmd_params(a) -> int:
    conn = connect(a.url, a.timeout, a.signing_key)
    if a.action == "list":
        for name, (index, value, ptype) in sorted(param_list(conn).items(), key=lambda kv: kv[1][0]):
            say(f"{index:3d} {name:16s} {value:g}")
    elif a.action == "get":
        say(f"{a.name} = {param_get(conn, a.name):g}")
    else:
        listing = param_list(conn)
        if a.name not in listing:
            raise NoVehicle(f"unknown parameter {a.name}")
        integer = listing[a.name][2] != M.MAV_PARAM_TYPE_REAL32
        value, refusal = param_set(conn, a.name, a.value, integer)
        if refusal or abs(value - a.value) > 1e-6 * max(1.0, abs(a.value)):    # float32 on the wire
            say(f"{a.name} not set: {refusal or 'the vehicle kept its value'} ({a.name} = {value:g})")
            return 1
        say(f"{a.name} = {value:g}")
    return 0


def cmd_setpoint(a) -> int:
    conn = connect(a.url, a.timeout, a.signing_key)
    for name, v in (("roll", a.roll), ("pitch", a.pitch), ("yaw-rate", a.yaw_rate), ("thrust", a.thrust)):
        if not math.isfinite(v):
            raise NoVehicle(f"--{name} must be finite")
    q = euler_to_quat(math.radians(a.roll), math.radians(a.pitch), 0.0)
    period = 1.0 / a.rate
    end = time.monotonic() + a.duration
    offboard_sent = False
    last_print = 0.0
    heartbeat = Heartbeat(conn)
    while time.monotonic() < end:
        heartbeat.tick()
        t_ms = int(time.monotonic() * 1000) & 0xFFFFFFFF
        conn.mav.set_attitude_target_send(t_ms, conn.target_system, conn.target_component,
                                          M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                                          | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
                                          list(q), 0.0, 0.0, math.radians(a.yaw_rate), a.thrust)
        if not offboard_sent and time.monotonic() > end - a.duration + 0.3:    # stream first, as PX4 wants
            r = command(conn, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_OFFBOARD)
            say(f"offboard: {result_name(r)}")
            offboard_sent = True
        while True:
            m = conn.recv_match(type=["ATTITUDE", "STATUSTEXT"], blocking=False)
            if m is None:
                break
            if m.get_type() == "STATUSTEXT":
                say(f"vehicle: {m.text}")
            elif time.monotonic() - last_print > 0.5:
                last_print = time.monotonic()
                say(f"roll {math.degrees(m.roll):7.2f} deg  pitch {math.degrees(m.pitch):7.2f} deg")
        time.sleep(period)
    return 0


def cmd_watch(a) -> int:
    conn = connect(a.url, a.timeout, a.signing_key)
    est: dict[str, float] = {}
    att = None
    end = time.monotonic() + a.duration if a.duration else math.inf
    last = 0.0
    heartbeat = Heartbeat(conn)
    while time.monotonic() < end:
        heartbeat.tick()
        m = conn.recv_match(type=["ATTITUDE", "NAMED_VALUE_FLOAT", "STATUSTEXT"], blocking=True, timeout=1.0)
        if m is None:
            say("(no telemetry)")
            continue
        if m.get_type() == "NAMED_VALUE_FLOAT":
            est[m.name] = m.value
        elif m.get_type() == "ATTITUDE":
            att = m
        else:
            say(f"vehicle: {m.text}")
        if att is not None and "EST_JX" in est and time.monotonic() - last >= a.period:
            last = time.monotonic()
            mode = {0: "fixed", 1: "MIAC", 2: "MRAC"}.get(int(est.get("EST_MODE", -1)), "?")
            say(f"t={att.time_boot_ms / 1000:8.2f} s  roll {math.degrees(att.roll):7.2f}  pitch "
                f"{math.degrees(att.pitch):7.2f} deg  Jx_hat {est.get('EST_JX', math.nan):.5f}  "
                f"Jy_hat {est.get('EST_JY', math.nan):.5f} kg m^2  {mode}"
                f"{'  converged' if est.get('EST_CONV') else ''}")
    return 0


def cmd_excite(a) -> int:
    conn = connect(a.url, a.timeout, a.signing_key)
    r = command(conn, CMD_EXCITE, 1.0 if a.action == "start" else 0.0)
    say(f"excitation {a.action}: {result_name(r)}")
    return 0 if r == M.MAV_RESULT_ACCEPTED else 1


def cmd_apply_inertia(a) -> int:
    conn = connect(a.url, a.timeout, a.signing_key)
    r = command(conn, CMD_APPLY_INERTIA)
    if r != M.MAV_RESULT_ACCEPTED:
        say(f"apply-inertia: {result_name(r)}")
        return 1
    say(f"ATT_J_X = {param_get(conn, 'ATT_J_X'):g} kg m^2, ATT_J_Y = {param_get(conn, 'ATT_J_Y'):g} kg m^2")
    return 0


def cmd_arm(a) -> int:
    conn = connect(a.url, a.timeout, a.signing_key)
    force = a.command == "disarm" and a.force
    r = command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if a.command == "arm" else 0.0,
                float(FORCE_DISARM) if force else 0.0)
    say(f"{a.command}: {result_name(r)}")
    return 0 if r == M.MAV_RESULT_ACCEPTED else 1


def add_subcommands(sub) -> None:
    def common(p):
        p.add_argument("--url", default=DEFAULT_URL, help=f"MAVLink connection string (default {DEFAULT_URL})")
        p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the vehicle")
        p.add_argument("--signing-key", metavar="FILE", help="sign what is sent (MAVLink 2 signing key file)")

    p = sub.add_parser("params", help="list, get or set firmware parameters")
    p.add_argument("action", choices=["list", "get", "set"])
    p.add_argument("name", nargs="?", type=str.upper)
    p.add_argument("value", nargs="?", type=float)
    common(p)
    p.set_defaults(func=cmd_params)
    p = sub.add_parser("setpoint", help="fly an attitude setpoint in OFFBOARD (SET_ATTITUDE_TARGET stream)")
    p.add_argument("--roll", type=float, default=0.0, help="roll [deg]")
    p.add_argument("--pitch", type=float, default=0.0, help="pitch [deg]")
    p.add_argument("--yaw-rate", type=float, default=0.0, help="yaw rate [deg/s]")
    p.add_argument("--thrust", type=float, default=0.5, help="0.5 holds height, 1 climbs, 0 sinks")
    p.add_argument("--for", dest="duration", type=float, default=5.0, help="how long to stream [s]")
    p.add_argument("--rate", type=float, default=20.0, help="stream rate [Hz]")
    common(p)
    p.set_defaults(func=cmd_setpoint)
    p = sub.add_parser("watch", help="live attitude and inertia estimates")
    p.add_argument("--for", dest="duration", type=float, default=0.0, help="stop after this long (0: never)")
    p.add_argument("--period", type=float, default=0.5, help="seconds between lines")
    p.add_argument("--zenoh", action="store_true", help="from zenoh (quadsitl bridge) instead of MAVLink")
    p.add_argument("--zenoh-connect", action="append", default=[],
                   help="zenoh endpoint (default tcp/127.0.0.1:7447, the bridge's)")
    p.add_argument("--key", default="quadsitl/*/inertia", help="zenoh key expression (wildcards allowed)")
    common(p)
    p.set_defaults(func=cmd_watch)
    p = sub.add_parser("excite", help="start or stop the onboard +-5 deg square wave")
    p.add_argument("action", choices=["start", "stop"])
    common(p)
    p.set_defaults(func=cmd_excite)
    p = sub.add_parser("apply-inertia", help="copy the tuned inertias into ATT_J_X, ATT_J_Y")
    common(p)
    p.set_defaults(func=cmd_apply_inertia)
    for name in ("arm", "disarm"):
        p = sub.add_parser(name, help=f"{name} the vehicle")
        if name == "disarm":
            p.add_argument("--force", action="store_true",
                           help="disarm in the air too (param2 21196, as PX4): the rotors stop")
        common(p)
        p.set_defaults(func=cmd_arm)


def run_client(func, a) -> int:
    if a.command == "params" and a.action in ("get", "set") and not a.name:
        say("params get/set: NAME is required")
        return 2
    if a.command == "params" and a.action == "set" and a.value is None:
        say("params set: VALUE is required")
        return 2
    try:
        return func(a)
    except NoVehicle as exc:
        print(f"quadsitl {a.command}: {exc}", file=sys.stderr, flush=True)
        return 1
    except KeyboardInterrupt:
        return 130
