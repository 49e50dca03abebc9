"""COMMAND_LONG / COMMAND_INT handlers: one function per command, in one table (pure).

Each handler takes the protocol (its state and services) and the command's parameters and
returns the MAV_RESULT and any messages to send besides the COMMAND_ACK. Parameters a command
uses must be finite (checked before the handler runs).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.commander import mode_key
from fc_firmware.mavlink import messages

if TYPE_CHECKING:
    from fc_firmware.mavlink.protocol import GroundStationProtocol

M = mavlink2
CMD_APPLY_INERTIA = M.MAV_CMD_USER_1         # copy Ĵx, Ĵy into ATT_J_X, ATT_J_Y
CMD_EXCITE = M.MAV_CMD_USER_2                # param1: 1 start the onboard square wave now, 0 stop


class Outcome(NamedTuple):
    result: int
    replies: list[Any]                  # to the sender, after the COMMAND_ACK
    broadcast: tuple[Any, ...] = ()     # to every ground-station peer (e.g. changed parameters)


def _accepted(*replies: Any) -> Outcome:
    return Outcome(M.MAV_RESULT_ACCEPTED, list(replies))


def arm(g: GroundStationProtocol, param1: float) -> Outcome:
    if param1 == 1.0:
        if not g.plant_ok:
            return g.refuse(M.MAV_RESULT_TEMPORARILY_REJECTED, "arm: no plant samples")
        g.fc.arm()
    elif param1 == 0.0:
        g.fc.disarm()
    else:
        return g.refuse(M.MAV_RESULT_DENIED, f"arm: param1 {param1:g} not 0 or 1")
    return _accepted()


def set_mode(g: GroundStationProtocol, base_mode: float, main_mode: float, sub_mode: float) -> Outcome:
    if not int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return g.refuse(M.MAV_RESULT_UNSUPPORTED, f"mode {main_mode:g}/{sub_mode:g}: custom mode flag not set")
    request = g.commander.request_mode(mode_key(int(main_mode), int(sub_mode)), g.time_us)
    if request.accepted:
        return _accepted()
    if request.reason == "unsupported mode":
        return g.refuse(M.MAV_RESULT_UNSUPPORTED,
                        f"mode {main_mode:g}/{sub_mode:g}: only STABILIZED 7, OFFBOARD 6, HOLD 4/3")
    return g.refuse(M.MAV_RESULT_DENIED, request.reason)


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
    return _accepted(messages.home_position(g.time_us))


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


COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: Command(arm, 1),
    M.MAV_CMD_DO_SET_MODE: Command(set_mode, 3),
    M.MAV_CMD_SET_MESSAGE_INTERVAL: Command(set_message_interval, 2),
    M.MAV_CMD_GET_MESSAGE_INTERVAL: Command(get_message_interval, 1),
    M.MAV_CMD_REQUEST_MESSAGE: Command(request_message, 1),
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Command(capabilities, 1),
    M.MAV_CMD_GET_HOME_POSITION: Command(home, 0),
    CMD_APPLY_INERTIA: Command(apply_inertia, 0),
    CMD_EXCITE: Command(excite, 1),
}
