"""COMMAND_LONG / COMMAND_INT handlers: one function per command, in one table (pure).

Each handler takes the protocol (its state and services) and the parameters it uses (its
:class:`Command` entry names them) and returns the MAV_RESULT and any messages to send besides
the COMMAND_ACK; it never sends the ACK itself. :func:`dispatch` is the one way in: it reads
COMMAND_INT's x, y, z by frame, refuses parameters that are not finite (NaN only where it means
"unset"), runs the handler, and turns a fault in it into FAILED, so every command gets exactly
one answer.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Callable, NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.commander.commander import FORCE_DISARM, MODE_HOLD, MODE_LAND, MODE_MISSION, MODE_RTL, Verdict, mode_key
from fc_firmware.commander.modes import REQUESTABLE_MODES
from fc_firmware.mavlink import messages
from fc_firmware.navigator.mission import items as mission_items
from fc_firmware.parameters.params import ParamError
from fc_firmware.setpoints import orbit as orbit_task

if TYPE_CHECKING:
    from fc_firmware.mavlink.protocol import GroundStationProtocol

M = mavlink2
CMD_APPLY_INERTIA = M.MAV_CMD_USER_1         # copy Ĵx, Ĵy into ATT_J_X, ATT_J_Y
CMD_EXCITE = M.MAV_CMD_USER_2                # param1: 1 start the onboard square wave now, 0 stop
MAX_TAKEOFF_M = 500.0                        # highest take-off altitude above home accepted
MAX_GOTO_M = 10_000.0                        # farthest goto target accepted
SUPPORTED_MODES = ", ".join(f"{name} {key & 0xFF}" + (f"/{key >> 8}" if key >> 8 else "")
                            for key, name in REQUESTABLE_MODES.items())


class Outcome(NamedTuple):
    result: int
    replies: list[Any]                  # to the sender, after the COMMAND_ACK
    broadcast: tuple[Any, ...] = ()     # to every ground-station peer (e.g. changed parameters)


def _accepted(*replies: Any) -> Outcome:
    return Outcome(M.MAV_RESULT_ACCEPTED, list(replies))


def arm(g: GroundStationProtocol, param1: float, param2: float) -> Outcome:
    """param1 1 arm (on the ground, with plant samples), 0 disarm (on the ground; in the air only
    with param2 = 21196, as PX4)."""
    if param1 == 1.0:
        verdict = g.ap.arm()
        if not verdict.accepted:
            return g.refuse(M.MAV_RESULT_TEMPORARILY_REJECTED, verdict.reason)
    elif param1 == 0.0:
        verdict = g.ap.disarm(force=param2 == FORCE_DISARM)
        if not verdict.accepted:
            return g.refuse(M.MAV_RESULT_DENIED, verdict.reason)
    else:
        return g.refuse(M.MAV_RESULT_DENIED, f"arm: param1 {param1:g} not 0 or 1")
    return _accepted()


def set_mode(g: GroundStationProtocol, base_mode: float, main_mode: float, sub_mode: float) -> Outcome:
    if not int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return g.refuse(M.MAV_RESULT_UNSUPPORTED, f"mode {main_mode:g}/{sub_mode:g}: custom mode flag not set")
    return _mode_outcome(g, g.ap.set_mode(mode_key(int(main_mode), int(sub_mode)), g.time_us),
                         f"mode {main_mode:g}/{sub_mode:g}")


def _mode_outcome(g: GroundStationProtocol, verdict: Verdict, what: str) -> Outcome:
    if verdict.accepted:
        return _accepted()
    if verdict.reason == "unsupported mode":
        return g.refuse(M.MAV_RESULT_UNSUPPORTED, f"{what}: unsupported (supported: {SUPPORTED_MODES})")
    return g.refuse(M.MAV_RESULT_TEMPORARILY_REJECTED, verdict.reason)


def takeoff(g: GroundStationProtocol, alt_amsl_m: float) -> Outcome:
    """param7: altitude AMSL, as PX4 reads it (never metres above home); NaN: MIS_TAKEOFF_ALT
    above home. An altitude below home + MIS_TAKEOFF_ALT climbs to that minimum, with a notice
    (PX4's navigator: "Using minimum takeoff altitude"), so a client that sends the height above
    home (MAVProxy's ``takeoff 5``) still takes off. Params 1-6 are not used."""
    relative = None
    if math.isfinite(alt_amsl_m):
        home_amsl = g.ap.home_amsl_m()
        if home_amsl is None:
            return g.refuse(M.MAV_RESULT_TEMPORARILY_REJECTED, "takeoff: no home altitude yet")
        relative = alt_amsl_m - home_amsl
        if relative > MAX_TAKEOFF_M:
            return g.refuse(M.MAV_RESULT_DENIED, f"takeoff: {alt_amsl_m:.1f} m AMSL is {relative:.1f} m above home "
                            f"({home_amsl:.1f} m AMSL), more than {MAX_TAKEOFF_M:g} m (param7 is AMSL)")
        minimum = g.fc.params["MIS_TAKEOFF_ALT"]
        if relative < minimum:
            if relative < minimum - 0.1:
                g.reporter.say(M.MAV_SEVERITY_INFO, f"takeoff: {alt_amsl_m:.1f} m AMSL is below home + "
                               f"MIS_TAKEOFF_ALT: using the minimum take-off altitude {minimum:g} m (param7 is AMSL)")
            relative = minimum
    return _mode_outcome(g, g.ap.takeoff(g.time_us, relative), "takeoff")


def land(g: GroundStationProtocol) -> Outcome:
    return _mode_outcome(g, g.ap.set_mode(MODE_LAND, g.time_us), "land")


def return_to_launch(g: GroundStationProtocol) -> Outcome:
    return _mode_outcome(g, g.ap.set_mode(MODE_RTL, g.time_us), "RTL")


def reposition(g: GroundStationProtocol, yaw_deg: float, lat_deg: float, lon_deg: float,
               alt_amsl_m: float) -> Outcome:
    """MAV_CMD_DO_REPOSITION (MAVSDK's goto_location): fly to lat, lon, alt (AMSL) and hold there;
    NaN fields keep the current value (PX4). Param1 (speed) and param2 (flags) are not used."""
    if (math.isfinite(lat_deg) and not abs(lat_deg) <= 90.0) or (math.isfinite(lon_deg) and not abs(lon_deg) <= 180.0):
        return g.refuse(M.MAV_RESULT_DENIED, f"goto: lat {lat_deg:.7f} / lon {lon_deg:.7f} deg outside "
                        "[-90, 90] / [-180, 180]")
    target = g.ap.global_to_local(lat_deg, lon_deg, alt_amsl_m)
    if target is None:
        return g.refuse(M.MAV_RESULT_TEMPORARILY_REJECTED, "goto: no position yet")
    if math.hypot(target[0] - g.ap.state.position_m[0], target[1] - g.ap.state.position_m[1]) > MAX_GOTO_M:
        return g.refuse(M.MAV_RESULT_DENIED, f"goto: target more than {MAX_GOTO_M:g} m away")
    yaw = math.radians(yaw_deg) if math.isfinite(yaw_deg) else math.nan
    return _mode_outcome(g, g.ap.goto(g.time_us, target, yaw), "goto")


def do_orbit(g: GroundStationProtocol, radius_m: float, speed_m_s: float, yaw_behaviour: float,
             lat_deg: float, lon_deg: float, alt_amsl_m: float) -> Outcome:
    """MAV_CMD_DO_ORBIT (MAVSDK's do_orbit): ORBIT about lat, lon at alt (AMSL); NaN (INT32_MAX in
    COMMAND_INT) keeps the current orbit's value or the vehicle's (fc_firmware.setpoints.orbit.plan)."""
    if (math.isfinite(lat_deg) and not abs(lat_deg) <= 90.0) or (math.isfinite(lon_deg) and not abs(lon_deg) <= 180.0):
        return g.refuse(M.MAV_RESULT_DENIED, f"orbit: lat {lat_deg:.7f} / lon {lon_deg:.7f} deg outside "
                        "[-90, 90] / [-180, 180]")
    ap = g.ap
    centre = ap.global_to_local(lat_deg, lon_deg, alt_amsl_m)
    if centre is None:
        return g.refuse(M.MAV_RESULT_TEMPORARILY_REJECTED, "orbit: no position yet")
    given = math.isfinite(lat_deg) and math.isfinite(lon_deg)
    if given and math.hypot(centre[0] - ap.state.position_m[0], centre[1] - ap.state.position_m[1]) > MAX_GOTO_M:
        return g.refuse(M.MAV_RESULT_DENIED, f"orbit: centre more than {MAX_GOTO_M:g} m away")
    o = orbit_task.plan(ap.params, ap.state, radius_m, speed_m_s, yaw_behaviour,
                        (centre[0], centre[1]) if given else None, centre[2] if math.isfinite(alt_amsl_m) else math.nan,
                        ap.orbit_plan())
    if isinstance(o, str):
        return g.refuse(M.MAV_RESULT_DENIED, o)
    return _mode_outcome(g, ap.orbit(g.time_us, o), "orbit")


def mission_start(g: GroundStationProtocol, first: float) -> Outcome:
    """MAV_CMD_MISSION_START: p1 the first item (NaN or -1: the current one), p2 not used; arms on
    the ground and flies AUTO.MISSION (PX4)."""
    ap = g.ap
    count = len(ap.missions.items(mission_items.MISSION))
    if count == 0:
        return g.refuse(M.MAV_RESULT_DENIED, "mission start: no mission stored")
    current = math.isnan(first) or first == -1.0
    if not current and (first != int(first) or not 0 <= first < count):
        return g.refuse(M.MAV_RESULT_DENIED, f"mission start: item {first:g} outside 0..{count - 1}")
    verdict = ap.start_mission(g.time_us, None if current else int(first))
    return _mode_outcome(g, verdict, "mission start")


def set_mission_current(g: GroundStationProtocol, seq: float, reset: float) -> Outcome:
    """MAV_CMD_DO_SET_MISSION_CURRENT: p1 the item (-1: keep), p2 1 resets the jump counters."""
    ap = g.ap
    ap.mission.sync(ap.fc.armed)
    target = ap.mission.current if seq == -1.0 else seq
    if target != int(target) or not ap.mission.set_current(int(target), reset_jumps=reset == 1.0):
        return g.refuse(M.MAV_RESULT_DENIED, f"set mission current: no item {seq:g} "
                        f"(the mission has {len(ap.mission.items)})")
    return _accepted()


def pause_continue(g: GroundStationProtocol, go_on: float) -> Outcome:
    """MAV_CMD_DO_PAUSE_CONTINUE: p1 0 pauses the mission (HOLD), 1 continues it (AUTO.MISSION)."""
    if go_on not in (0.0, 1.0):
        return g.refuse(M.MAV_RESULT_DENIED, f"pause/continue: param1 {go_on:g} not 0 or 1")
    return _mode_outcome(g, g.ap.set_mode(MODE_MISSION if go_on else MODE_HOLD, g.time_us), "pause/continue")


def _message_id(g: GroundStationProtocol, what: str, msg_id: float) -> int | Outcome:
    """``msg_id`` as a MAVLink message id (an integer in 0..65535), or the refusal."""
    if msg_id != int(msg_id) or not 0 <= msg_id <= 0xFFFF:
        return g.refuse(M.MAV_RESULT_DENIED, f"{what}: message id {msg_id:g} not an integer in 0..65535")
    return int(msg_id)


def set_message_interval(g: GroundStationProtocol, msg_id: float, interval_us: float) -> Outcome:
    mid = _message_id(g, "message interval", msg_id)
    if isinstance(mid, Outcome):
        return mid
    if interval_us > INT32_MAX:
        return g.refuse(M.MAV_RESULT_DENIED, f"message {mid}: interval {interval_us:g} us beyond {INT32_MAX} us")
    period = g.fc.params.integer("VEH_PERIOD_US")
    change = g.streams.set_interval(mid, interval_us, period)
    if not change.accepted:
        return g.refuse(M.MAV_RESULT_DENIED, f"message {mid} is not streamed")
    if change.clamped:
        g.reporter.say(M.MAV_SEVERITY_INFO, f"message {mid}: interval {interval_us:g} us faster than "
                       f"the loop, set to {period} us")
    return _accepted(messages.message_interval(mid, change.interval_us))


def get_message_interval(g: GroundStationProtocol, msg_id: float) -> Outcome:
    mid = _message_id(g, "message interval", msg_id)
    return mid if isinstance(mid, Outcome) else _accepted(messages.message_interval(mid, g.streams.interval(mid)))


def request_message(g: GroundStationProtocol, msg_id: float) -> Outcome:
    mid = _message_id(g, "request message", msg_id)
    if isinstance(mid, Outcome):
        return mid
    msg = g.message_by_id(mid)
    return Outcome(M.MAV_RESULT_UNSUPPORTED, []) if msg is None else _accepted(msg)


def capabilities(g: GroundStationProtocol) -> Outcome:
    return _accepted(messages.autopilot_version(g.system_id))


def home(g: GroundStationProtocol) -> Outcome:
    msg = g.message_by_id(M.MAVLINK_MSG_ID_HOME_POSITION)
    return Outcome(M.MAV_RESULT_TEMPORARILY_REJECTED, []) if msg is None else _accepted(msg)


def apply_inertia(g: GroundStationProtocol) -> Outcome:
    """Copy Ĵx, Ĵy into ATT_J_X, ATT_J_Y; an estimate outside their range changes neither (DENIED)."""
    try:
        jx, jy = g.fc.apply_inertia_estimates()
    except ParamError as exc:
        return g.refuse(M.MAV_RESULT_DENIED, f"apply inertia: {exc}")
    g.reporter.say(M.MAV_SEVERITY_INFO, f"applied Jx={jx:.5f} Jy={jy:.5f}")
    table = g.fc.params
    return Outcome(M.MAV_RESULT_ACCEPTED, [], tuple(g.params.value_message(table.index(n))
                                                     for n in ("ATT_J_X", "ATT_J_Y")))


def excite(g: GroundStationProtocol, start: float) -> Outcome:
    p = g.fc.params
    try:
        if start == 1.0:
            p.update({"REF_MODE": 2, "REF_START_S": round(g.time_us / 1e6, 3)})
        elif start == 0.0:
            p.set("REF_MODE", 0)
        else:
            return g.refuse(M.MAV_RESULT_DENIED, f"excitation: param1 {start:g} not 0 or 1")
    except ParamError as exc:
        return g.refuse(M.MAV_RESULT_DENIED, f"excitation: {exc}")
    g.reporter.say(M.MAV_SEVERITY_INFO, "excitation " + ("started" if start else "stopped"))
    return _accepted()


def inject_failure(g: GroundStationProtocol, unit: float, failure_type: float, instance: float) -> Outcome:
    """param1 failure unit, param2 failure type, param3 instance (0 all): forwarded to the plant, or
    the battery simulator's (:mod:`fc_firmware.commander.failure_injection`); DENIED unless
    SYS_FAILURE_EN is 1."""
    decision = g.ap.inject_failure(unit, failure_type, instance)
    return _accepted() if decision.result == M.MAV_RESULT_ACCEPTED else g.refuse(decision.result, decision.text)


def change_speed(g: GroundStationProtocol, kind: float, speed_m_s: float) -> Outcome:
    """MAV_CMD_DO_CHANGE_SPEED (MAVSDK's set_current_speed): p1 the speed type (0 air, 1 ground:
    horizontal; 2 climb, 3 descent), p2 the speed, <= 0 (-1, -2) the default; from now on for the
    goto, mission leg or return being flown (PX4's navigator: one cruising speed; always accepted).
    p3 (throttle) not used."""
    if kind not in (0.0, 1.0, 2.0, 3.0):
        return g.refuse(M.MAV_RESULT_DENIED, f"change speed: speed type {kind:g} not 0..3")
    text = g.ap.navigator.change_speed(int(kind), speed_m_s if speed_m_s > 0.0 else None)
    g.reporter.say(M.MAV_SEVERITY_INFO, text)
    return _accepted()


def set_home(g: GroundStationProtocol, current: float, yaw_deg: float, lat_deg: float, lon_deg: float,
             alt_amsl_m: float) -> Outcome:
    """MAV_CMD_DO_SET_HOME: p1 1 (> 0.5) where the vehicle is now, else p5-p7 lat, lon, alt (AMSL;
    all finite, else DENIED) with p4 the heading (NaN: kept); kept through arming (PX4's manual
    home). HOME_POSITION is sent to every peer."""
    ap = g.ap
    if current > 0.5:
        if ap.origin is None:
            return g.refuse(M.MAV_RESULT_TEMPORARILY_REJECTED, "set home: no position yet")
        ap.set_home(None)
    else:
        if not all(map(math.isfinite, (lat_deg, lon_deg, alt_amsl_m))) or abs(lat_deg) > 90.0 or abs(lon_deg) > 180.0:
            return g.refuse(M.MAV_RESULT_DENIED, f"set home: lat {lat_deg:g} / lon {lon_deg:g} / alt {alt_amsl_m:g} "
                            "not a position (param1 0: param5-7 needed)")
        target = ap.global_to_local(lat_deg, lon_deg, alt_amsl_m)
        if target is None:
            return g.refuse(M.MAV_RESULT_TEMPORARILY_REJECTED, "set home: no position yet")
        here = ap.state.position_m
        if math.hypot(target[0] - here[0], target[1] - here[1]) > MAX_GOTO_M:
            return g.refuse(M.MAV_RESULT_DENIED, f"set home: more than {MAX_GOTO_M:g} m away")
        ap.set_home(target, math.radians(yaw_deg) if math.isfinite(yaw_deg) else math.nan)
    home_msg = g.message_by_id(M.MAVLINK_MSG_ID_HOME_POSITION)
    g.reporter.say(M.MAV_SEVERITY_INFO, "home set" + (" (kept through arming)" if ap.manual_home else " here"))
    return Outcome(M.MAV_RESULT_ACCEPTED, [], () if home_msg is None else (home_msg,))


def fence_enable(g: GroundStationProtocol, enable: float) -> Outcome:
    """MAV_CMD_DO_FENCE_ENABLE (MAVProxy's fence enable / disable): p1 1 enables the geofence, 0
    disables it (zones and limits; the stored plan is kept); 2 (the floor only) UNSUPPORTED."""
    if enable == 2.0:
        return g.refuse(M.MAV_RESULT_UNSUPPORTED, "fence: no floor fence to disable (param1 2)")
    if enable not in (0.0, 1.0):
        return g.refuse(M.MAV_RESULT_DENIED, f"fence: param1 {enable:g} not 0 or 1")
    g.ap.fence.enabled = enable == 1.0
    g.reporter.say(M.MAV_SEVERITY_INFO, "geofence " + ("enabled" if enable else "disabled"))
    return _accepted()


def loiter_unlimited(g: GroundStationProtocol, yaw_deg: float, lat_deg: float, lon_deg: float,
                     alt_amsl_m: float) -> Outcome:
    """MAV_CMD_NAV_LOITER_UNLIM as a command: HOLD where the vehicle is (p5-p7 unset), else fly to
    p5-p7 and hold there, as DO_REPOSITION (p4 yaw; p3 radius not used: a multicopter holds a point)."""
    if not any(map(math.isfinite, (lat_deg, lon_deg, alt_amsl_m))):
        return _mode_outcome(g, g.ap.set_mode(MODE_HOLD, g.time_us), "loiter")
    return reposition(g, yaw_deg, lat_deg, lon_deg, alt_amsl_m)


def land_start(g: GroundStationProtocol) -> Outcome:
    """MAV_CMD_DO_LAND_START (MAVProxy's ``land``): the mission's landing sequence (from its
    DO_LAND_START item, PX4's navigator) when one is stored and the vehicle flies, else AUTO.LAND."""
    verdict, text = g.ap.land_start(g.time_us)
    if verdict.accepted and text:
        g.reporter.say(M.MAV_SEVERITY_INFO, text)
    return _mode_outcome(g, verdict, "land start")


def motor_test(g: GroundStationProtocol, motor: float, throttle_type: float, throttle_pct: float,
               timeout_s: float, count: float) -> Outcome:
    """MAV_CMD_DO_MOTOR_TEST, disarmed only (:mod:`fc_firmware.commander.motor_test`, PX4's rules)."""
    answer = g.ap.motor_test.request(g.ap.fc.armed, g.time_us, motor, throttle_type, throttle_pct, timeout_s, count)
    if answer.result != M.MAV_RESULT_ACCEPTED:
        return g.refuse(answer.result, answer.text)
    g.reporter.say(M.MAV_SEVERITY_INFO, answer.text)
    return _accepted()


class Command(NamedTuple):
    handler: Callable[..., Outcome]
    params: tuple[int, ...] = ()           # which of param1..7 (0-based) it takes, in order
    nan_ok: frozenset[int] = frozenset()   # which of them may be NaN ("unset", MAVLink's convention)
    position: bool = False                 # params 5-7 are a position (COMMAND_INT: global frames only)
    z_amsl: bool = False                   # COMMAND_INT's z is AMSL in every global frame (PX4 reads no frame)


ALL = frozenset(range(7))
COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: Command(arm, (0, 1), frozenset({1})),
    M.MAV_CMD_NAV_TAKEOFF: Command(takeoff, (6,), ALL, position=True),
    M.MAV_CMD_NAV_LAND: Command(land),
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: Command(return_to_launch),
    M.MAV_CMD_DO_REPOSITION: Command(reposition, (3, 4, 5, 6), ALL, position=True),
    # MAVSDK's do_orbit sends an AMSL altitude in its default frame GLOBAL_RELATIVE_ALT; PX4 takes z as AMSL
    M.MAV_CMD_DO_ORBIT: Command(do_orbit, (0, 1, 2, 4, 5, 6), ALL, position=True, z_amsl=True),
    M.MAV_CMD_DO_SET_MODE: Command(set_mode, (0, 1, 2)),
    M.MAV_CMD_MISSION_START: Command(mission_start, (0,), frozenset({0})),
    M.MAV_CMD_DO_SET_MISSION_CURRENT: Command(set_mission_current, (0, 1), frozenset({1})),
    M.MAV_CMD_DO_PAUSE_CONTINUE: Command(pause_continue, (0,)),
    M.MAV_CMD_SET_MESSAGE_INTERVAL: Command(set_message_interval, (0, 1)),
    M.MAV_CMD_GET_MESSAGE_INTERVAL: Command(get_message_interval, (0,)),
    M.MAV_CMD_REQUEST_MESSAGE: Command(request_message, (0,)),
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Command(capabilities),
    M.MAV_CMD_GET_HOME_POSITION: Command(home),
    CMD_APPLY_INERTIA: Command(apply_inertia),
    CMD_EXCITE: Command(excite, (0,)),
    M.MAV_CMD_INJECT_FAILURE: Command(inject_failure, (0, 1, 2)),
    M.MAV_CMD_DO_CHANGE_SPEED: Command(change_speed, (0, 1)),
    M.MAV_CMD_DO_SET_HOME: Command(set_home, (0, 3, 4, 5, 6), frozenset({3, 4, 5, 6}), position=True),
    M.MAV_CMD_DO_FENCE_ENABLE: Command(fence_enable, (0,)),
    M.MAV_CMD_NAV_LOITER_UNLIM: Command(loiter_unlimited, (3, 4, 5, 6), ALL, position=True),
    M.MAV_CMD_DO_LAND_START: Command(land_start),
    M.MAV_CMD_DO_MOTOR_TEST: Command(motor_test, (0, 1, 2, 3, 4)),
}

# -- COMMAND_INT: x, y, z by frame ---------------------------------------------------------------
GLOBAL_FRAMES, RELATIVE_ALT_FRAMES = mission_items.GLOBAL_FRAMES, mission_items.RELATIVE_FRAMES
INT32_MAX = 2**31 - 1
NAN_AS_INT = 0x7FF80000              # a float NaN's high word sent as an int32 (PX4 refuses it)
LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_ENU, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_LOCAL_FRD, M.MAV_FRAME_LOCAL_FLU)
#: the frames a COMMAND_INT may name; MAV_FRAME_MISSION: x, y are not positions (taken as sent)
COMMAND_INT_FRAMES = (*sorted(GLOBAL_FRAMES), *LOCAL_FRAMES, M.MAV_FRAME_MISSION)
FRAME_SCALE = {**{f: 1e-7 for f in GLOBAL_FRAMES}, **{f: 1e-4 for f in LOCAL_FRAMES}, M.MAV_FRAME_MISSION: 1.0}


def _int_params(g: GroundStationProtocol, command: int, entry: Command, frame: int,
                p: tuple[float, ...]) -> tuple[float, ...] | Outcome:
    """COMMAND_INT's param1..4, x, y, z as COMMAND_LONG's param1..7, or the refusal. x, y: degE7 in
    the global frames, metres x 1e4 in the local ones (MAVLink), INT32_MAX in both: unset (NaN, as
    PX4); z: AMSL, above home in the *_RELATIVE_ALT frames (made AMSL here) unless the command's z is
    AMSL in every frame (``Command.z_amsl``)."""
    x, y, z = p[4], p[5], p[6]
    if frame not in COMMAND_INT_FRAMES:
        return g.refuse(M.MAV_RESULT_UNSUPPORTED, f"command {command}: COMMAND_INT frame {frame} not supported "
                        "(global 0, 3, 5, 6; local 1, 4, 7, 8, 9, 20, 21; mission 2)")
    if entry.position and frame not in GLOBAL_FRAMES:
        return g.refuse(M.MAV_RESULT_UNSUPPORTED, f"command {command}: a position in frame {frame}; only the "
                        "global frames 0, 3, 5, 6")
    if x == NAN_AS_INT and y == NAN_AS_INT:
        return g.refuse(M.MAV_RESULT_DENIED, f"command {command}: x, y 0x7ff80000 (a NaN sent as an integer; "
                        "INT32_MAX means unset)")
    scale = FRAME_SCALE[frame]
    px, py = (math.nan, math.nan) if x == INT32_MAX and y == INT32_MAX else (x * scale, y * scale)
    if entry.position and not entry.z_amsl and frame in RELATIVE_ALT_FRAMES and math.isfinite(z):
        home_amsl = g.ap.home_amsl_m()
        if home_amsl is None:
            return g.refuse(M.MAV_RESULT_TEMPORARILY_REJECTED, f"command {command}: no home for a relative altitude")
        z += home_amsl
    return (*p[:4], px, py, z)


def command_name(command: int) -> str:
    """The command's MAV_CMD name (pymavlink's enums), with its number: "MAV_CMD_DO_SET_ROI (201)"."""
    entry = M.enums["MAV_CMD"].get(command)
    return f"{entry.name} ({command})" if entry is not None and entry.name.startswith("MAV_CMD_") else f"command {command}"


def dispatch(g: GroundStationProtocol, command: int, p: tuple[float, ...], frame: int | None = None) -> Outcome:
    """The one answer to a command: COMMAND_LONG's param1..7 (``frame`` None) or COMMAND_INT's
    param1..4, x, y, z in ``frame``. Never raises: a fault in a handler is counted, reported
    (rate-limited) and answered FAILED, so every command gets exactly one COMMAND_ACK."""
    try:
        return _answer(g, command, p, frame)
    except Exception as exc:           # a handler's fault must not leave the command unanswered
        g.counters.command_faults += 1
        return g.refuse(M.MAV_RESULT_FAILED, f"command {command}: failed ({type(exc).__name__}: {exc})")


def _answer(g: GroundStationProtocol, command: int, p: tuple[float, ...], frame: int | None) -> Outcome:
    entry = COMMANDS.get(command)
    if entry is None:       # counted, and said (rate-limited per command) by its MAVLink name
        return g.refuse(M.MAV_RESULT_UNSUPPORTED, f"command unsupported: {command_name(command)}")
    if frame is not None:
        converted = _int_params(g, command, entry, frame, p)
        if isinstance(converted, Outcome):
            return converted
        p = converted
    elif p[4] == p[5] == float(INT32_MAX + 1):   # INT32_MAX as a float32: meant for COMMAND_INT (PX4 refuses)
        return g.refuse(M.MAV_RESULT_DENIED, f"command {command}: param5, param6 INT32_MAX in COMMAND_LONG "
                        "(NaN means unset)")
    used = [p[k] for k in entry.params]
    bad = [k + 1 for k, v in zip(entry.params, used) if not (math.isfinite(v) or (math.isnan(v) and k in entry.nan_ok))]
    if bad:
        return g.refuse(M.MAV_RESULT_DENIED, f"command {command}: param{bad[0]} not finite")
    return entry.handler(g, *used)
