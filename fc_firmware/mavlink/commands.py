"""COMMAND_LONG / COMMAND_INT handlers: one function per command, in one table (pure).

Each handler takes the protocol (its state and services) and the command's parameters and
returns the MAV_RESULT and any messages to send besides the COMMAND_ACK. Parameters a command
uses must be finite (checked before the handler runs).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Callable, NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.commander import FORCE_DISARM, MODE_HOLD, MODE_LAND, MODE_MISSION, MODE_NAMES_PX4, MODE_RTL, Verdict, mode_key
from fc_firmware.mavlink import messages
from fc_firmware.mission import items as mission_items

if TYPE_CHECKING:
    from fc_firmware.mavlink.protocol import GroundStationProtocol

M = mavlink2
CMD_APPLY_INERTIA = M.MAV_CMD_USER_1         # copy Ĵx, Ĵy into ATT_J_X, ATT_J_Y
CMD_EXCITE = M.MAV_CMD_USER_2                # param1: 1 start the onboard square wave now, 0 stop
MAX_TAKEOFF_M = 500.0                        # highest take-off altitude above home accepted
MAX_GOTO_M = 10_000.0                        # farthest goto target accepted
SUPPORTED_MODES = ", ".join(f"{name} {key & 0xFF}" + (f"/{key >> 8}" if key >> 8 else "")
                            for key, name in MODE_NAMES_PX4.items())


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


def takeoff(g: GroundStationProtocol, *params: float) -> Outcome:
    """param7: altitude AMSL (PX4); NaN or 0: MIS_TAKEOFF_ALT above home; a value below home's
    altitude is taken as relative to home (what MAVProxy's ``takeoff 5`` sends)."""
    alt = params[6]
    if math.isinf(alt):
        return g.refuse(M.MAV_RESULT_DENIED, "takeoff: altitude not finite")
    relative = None
    if math.isfinite(alt) and alt != 0.0:
        home_amsl = g.ap.home_amsl_m()
        relative = alt - home_amsl if home_amsl is not None and alt > home_amsl else alt
        if not 0.5 <= relative <= MAX_TAKEOFF_M:
            return g.refuse(M.MAV_RESULT_DENIED, f"takeoff: altitude {relative:.1f} m above home outside "
                            f"[0.5, {MAX_TAKEOFF_M:g}] m")
    if not g.fc.armed:
        return g.refuse(M.MAV_RESULT_TEMPORARILY_REJECTED, "takeoff: disarmed")
    return _mode_outcome(g, g.ap.takeoff(g.time_us, relative), "takeoff")


def land(g: GroundStationProtocol) -> Outcome:
    return _mode_outcome(g, g.ap.set_mode(MODE_LAND, g.time_us), "land")


def return_to_launch(g: GroundStationProtocol) -> Outcome:
    return _mode_outcome(g, g.ap.set_mode(MODE_RTL, g.time_us), "RTL")


def reposition(g: GroundStationProtocol, speed: float, flags: float, _p3: float, yaw_deg: float,
               lat_deg: float, lon_deg: float, alt_amsl_m: float) -> Outcome:
    """MAV_CMD_DO_REPOSITION (MAVSDK's goto_location): fly to lat, lon, alt (AMSL) and hold there;
    NaN fields keep the current value (PX4)."""
    target = g.ap.global_to_local(lat_deg, lon_deg, alt_amsl_m)
    if target is None:
        return g.refuse(M.MAV_RESULT_TEMPORARILY_REJECTED, "goto: no position yet")
    if any(math.isinf(v) for v in (lat_deg, lon_deg, alt_amsl_m, yaw_deg)):
        return g.refuse(M.MAV_RESULT_DENIED, "goto: parameter not finite")
    if math.hypot(target[0] - g.ap.state.position_m[0], target[1] - g.ap.state.position_m[1]) > MAX_GOTO_M:
        return g.refuse(M.MAV_RESULT_DENIED, f"goto: target more than {MAX_GOTO_M:g} m away")
    yaw = math.radians(yaw_deg) if math.isfinite(yaw_deg) else math.nan
    return _mode_outcome(g, g.ap.goto(g.time_us, target, yaw), "goto")


def mission_start(g: GroundStationProtocol, first: float, _last: float) -> Outcome:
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


def set_message_interval(g: GroundStationProtocol, msg_id: float, interval_us: float) -> Outcome:
    period = g.fc.params.integer("VEH_PERIOD_US")
    change = g.streams.set_interval(int(msg_id), interval_us, period)
    if not change.accepted:
        return g.refuse(M.MAV_RESULT_DENIED, f"message {int(msg_id)} is not streamed")
    if change.clamped:
        g.reporter.say(M.MAV_SEVERITY_INFO, f"message {int(msg_id)}: interval {interval_us:g} us faster than "
                       f"the loop, set to {period} us")
    return _accepted(messages.message_interval(int(msg_id), change.interval_us))


def get_message_interval(g: GroundStationProtocol, msg_id: float) -> Outcome:
    return _accepted(messages.message_interval(int(msg_id), g.streams.interval(int(msg_id))))


def request_message(g: GroundStationProtocol, msg_id: float) -> Outcome:
    msg = g.message_by_id(int(msg_id))
    return Outcome(M.MAV_RESULT_UNSUPPORTED, []) if msg is None else _accepted(msg)


def capabilities(g: GroundStationProtocol, flag: float) -> Outcome:
    return _accepted(messages.autopilot_version(g.system_id))


def home(g: GroundStationProtocol) -> Outcome:
    msg = g.message_by_id(M.MAVLINK_MSG_ID_HOME_POSITION)
    return Outcome(M.MAV_RESULT_TEMPORARILY_REJECTED, []) if msg is None else _accepted(msg)


def apply_inertia(g: GroundStationProtocol) -> Outcome:
    jx, jy = g.fc.apply_inertia_estimates()
    g.reporter.say(M.MAV_SEVERITY_INFO, f"applied Jx={jx:.5f} Jy={jy:.5f}")
    table = g.fc.params
    return Outcome(M.MAV_RESULT_ACCEPTED, [], tuple(g.params.value_message(table.index(n))
                                                     for n in ("ATT_J_X", "ATT_J_Y")))


def excite(g: GroundStationProtocol, start: float) -> Outcome:
    p = g.fc.params
    if start == 1.0:
        p.update({"REF_MODE": 2, "REF_START_S": round(g.time_us / 1e6, 3)})
    elif start == 0.0:
        p.set("REF_MODE", 0)
    else:
        return Outcome(M.MAV_RESULT_DENIED, [])
    g.reporter.say(M.MAV_SEVERITY_INFO, "excitation " + ("started" if start else "stopped"))
    return _accepted()


class Command(NamedTuple):
    handler: Callable[..., Outcome]
    n_params: int                    # how many of param1..7 it uses
    nan_ok: frozenset[int] = frozenset()   # which of them (0-based) may be NaN ("unset", MAVLink's convention)


COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: Command(arm, 2, frozenset({1})),
    M.MAV_CMD_NAV_TAKEOFF: Command(takeoff, 7, frozenset(range(7))),
    M.MAV_CMD_NAV_LAND: Command(land, 0),
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: Command(return_to_launch, 0),
    M.MAV_CMD_DO_REPOSITION: Command(reposition, 7, frozenset(range(7))),
    M.MAV_CMD_DO_SET_MODE: Command(set_mode, 3),
    M.MAV_CMD_MISSION_START: Command(mission_start, 2, frozenset({0, 1})),
    M.MAV_CMD_DO_SET_MISSION_CURRENT: Command(set_mission_current, 2, frozenset({1})),
    M.MAV_CMD_DO_PAUSE_CONTINUE: Command(pause_continue, 1),
    M.MAV_CMD_SET_MESSAGE_INTERVAL: Command(set_message_interval, 2),
    M.MAV_CMD_GET_MESSAGE_INTERVAL: Command(get_message_interval, 1),
    M.MAV_CMD_REQUEST_MESSAGE: Command(request_message, 1),
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Command(capabilities, 1),
    M.MAV_CMD_GET_HOME_POSITION: Command(home, 0),
    CMD_APPLY_INERTIA: Command(apply_inertia, 0),
    CMD_EXCITE: Command(excite, 1),
}
