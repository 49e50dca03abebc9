"""The scenario's onboard schedule: parameter changes and commands at simulation times (pure).

Commands: ``arm``, ``disarm`` (forced), ``apply_inertia``, ``takeoff`` (``altitude_m``), ``land``,
``rtl``, ``hold``, ``goto`` (``target_m`` NED, ``yaw_deg``), ``offboard_velocity``
(``velocity_m_s`` NED, ``yaw_deg``) and ``offboard_position`` (``target_m``): these two feed an
onboard offboard setpoint from then on, as a companion computer would, and switch to OFFBOARD;
``mission`` flies the scenario's ``[mission]`` (AUTO.MISSION, arming first, as MAV_CMD_MISSION_START);
``orbit`` (``center_m`` NED, default here; ``radius_m``, ``speed_m_s`` signed, ``yaw_behaviour``) as
MAV_CMD_DO_ORBIT; ``follow`` (``target_m`` NED, ``target_velocity_m_s``) feeds a target moving from
``target_m`` at that velocity (a FOLLOW_TARGET fix a second, as MAVSDK's follow_me) and enters
AUTO.FOLLOW_TARGET.
``inject_failure`` (``unit``, ``failure``, ``instance``: MAV_CMD_INJECT_FAILURE's unit and type by
name, e.g. ``gps``, ``off``) injects a failure as the command does (``SYS_FAILURE_EN`` 1 needed).

Run onboard, from the firmware's own clock, so lockstep runs reproduce them exactly
(``[[firmware.schedule]]`` in a scenario file; :mod:`fc_firmware.parameters.config` parses it).
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.vehicle.autopilot import Autopilot
from fc_firmware.commander.commander import MODE_HOLD, MODE_LAND, MODE_RTL, Verdict
from fc_firmware.commander.modes import MODE_FOLLOW
from fc_firmware.setpoints import orbit as orbit_task
from fc_firmware.parameters.config import ScheduledAction
from fc_firmware.control.position import Setpoint
from simlink import failures


class Schedule:
    def __init__(self, actions: list[ScheduledAction] | None = None) -> None:
        self._actions = sorted(actions or [], key=lambda a: a.time_us)

    def due(self, time_us: int) -> list[ScheduledAction]:
        """The actions due at ``time_us`` (each returned once, in time order)."""
        actions = self._actions
        if not actions or actions[0].time_us > time_us:      # the common case: nothing due
            return []
        n = 0
        while n < len(actions) and actions[n].time_us <= time_us:
            n += 1
        due, self._actions = actions[:n], actions[n:]
        return due


def apply(action: ScheduledAction, ap: Autopilot, now_us: int) -> list[str]:
    """Carry out ``action`` on the autopilot ``ap``; the texts to report (a refused command says why)."""
    texts = []
    if action.params:
        ap.params.update(action.params)
        texts.append("schedule: " + " ".join(f"{k}={v:g}" for k, v in action.params.items()))
    cmd, a = action.command, action.args
    yaw = math.radians(a["yaw_deg"]) if "yaw_deg" in a else math.nan
    verdict: Verdict | None = None
    if cmd == "apply_inertia":
        ap.fc.apply_inertia_estimates()
    elif cmd == "arm":
        verdict = ap.arm()
    elif cmd == "disarm":
        verdict = ap.disarm(force=True)
    elif cmd == "takeoff":
        verdict = ap.takeoff(now_us, a.get("altitude_m"))
    elif cmd in ("land", "rtl", "hold"):
        verdict = ap.set_mode({"land": MODE_LAND, "rtl": MODE_RTL, "hold": MODE_HOLD}[cmd], now_us)
    elif cmd == "goto":
        verdict = ap.goto(now_us, tuple(a["target_m"]), yaw)
    elif cmd == "offboard_velocity":
        verdict = ap.fly_scripted(now_us, Setpoint(velocity_m_s=tuple(a["velocity_m_s"]), yaw_rad=yaw))
    elif cmd == "offboard_position":
        verdict = ap.fly_scripted(now_us, Setpoint(position_m=tuple(a["target_m"]), yaw_rad=yaw))
    elif cmd == "mission":
        verdict = ap.start_mission(now_us)
    elif cmd == "orbit":
        centre = a.get("center_m")
        o = orbit_task.plan(ap.params, ap.state, a.get("radius_m", math.nan), a.get("speed_m_s", math.nan),
                            a.get("yaw_behaviour", math.nan), (centre[0], centre[1]) if centre else None,
                            centre[2] if centre else math.nan, ap.orbit_plan())
        verdict = Verdict(False, o) if isinstance(o, str) else ap.orbit(now_us, o)
    elif cmd == "follow":
        ap.script_target(now_us, tuple(a["target_m"]), tuple(a.get("target_velocity_m_s", (0.0, 0.0, 0.0))))
        verdict = ap.set_mode(MODE_FOLLOW, now_us)
    elif cmd == "inject_failure":
        decision = ap.inject_failure(failures.UNITS[a["unit"]], failures.TYPES[a["failure"]], a.get("instance", 0))
        if decision.result != mavlink2.MAV_RESULT_ACCEPTED:
            texts.append(f"schedule: {cmd} refused: {decision.text}")
    if verdict is not None and not verdict.accepted:
        texts.append(f"schedule: {cmd} refused: {verdict.reason}")
    return texts
