"""Commander: arming, flight modes, setpoint sources and failsafes (pure, simulation time).

As PX4's commander, one place decides whether the vehicle may arm or disarm, which mode it is
in and which failsafe is in effect. Inputs are flags and times (``now_us``), outputs are the
mode, actions (disarm) and notices to report. No sockets, no clocks: unit-tested on synthetic
time. The navigator and the position controller carry a mode out (:mod:`fc_firmware.vehicle.autopilot`).

Modes (PX4's main modes and AUTO sub modes, keyed ``main | sub << 8``):

=============  ==========================================================================
STABILIZED     tilt, yaw rate and climb rate from MANUAL_CONTROL sticks (the paper's height
               loop; level and holding height without sticks)
ALTCTL         tilt and yaw rate from the sticks, climb rate from the throttle stick through
               the vertical position loop (altitude held at centre)
POSCTL         horizontal and vertical speed from the sticks; position held at centre
OFFBOARD       SET_POSITION_TARGET_* or SET_ATTITUDE_TARGET stream; entered only with a fresh
               stream
AUTO.TAKEOFF   climb to MIS_TAKEOFF_ALT, then AUTO.LOITER
AUTO.LOITER    hold position and heading ("hold"; also the goto target)
AUTO.RTL       climb to RTL_RETURN_ALT, fly home (or to the nearest rally point), land
AUTO.LAND      land where it is, disarm after COM_DISARM_LAND
AUTO.MISSION   fly the stored mission (fc_firmware.navigator.mission.executor); only with one stored
=============  ==========================================================================

Arming: only with plant samples, on the ground and (EST_SOURCE 1) with an attitude and a height
estimate; on the ground the motors idle until a
take-off (a take-off command, a climb from the sticks or an offboard setpoint). Auto-disarm:
COM_DISARM_PRFLT after arming without taking off, COM_DISARM_LAND after landing. A disarm
request in the air is denied unless forced (param2 = 21196, as PX4).

Failsafes, each in effect until the vehicle is disarmed, the operator selects a mode, or (where
stated) the input returns; ``system_status`` is CRITICAL while one is in effect:

* OFFBOARD setpoints silent for SP_LOSS_T: COM_OBL_ACT (0 HOLD, then LAND after COM_OF_HOLD_T;
  1 HOLD; 2 LAND; 3 RTL).
* MANUAL_CONTROL silent for SP_LOSS_T in a stick mode: level, hold height (STABILIZED) or hold
  position (ALTCTL, POSCTL); ends when sticks return.
* GCS heartbeats silent for GCS_HB_LOSS_T (once a GCS has been heard): GCS_LOSS_ACT (0 report,
  1 HOLD, 2 RTL, 3 LAND) while in the air. Ends when heartbeats return.
* Battery at BAT_CRIT_THR / BAT_EMERGEN_THR: COM_LOW_BAT_ACT (0 warn, 1 RTL at critical, 2 LAND
  at critical, 3 RTL at critical then LAND at emergency).
* The onboard estimate (EST_SOURCE 1) lost what the mode needs, in the air
  (:func:`fc_firmware.estimation.health.estimate_failsafe`, PX4's mode fallback): without a position,
  POSCTL falls back to ALTCTL with COM_POSCTL_NAVL 0 and sticks present, else, as every auto or
  offboard position mode, to LAND (PX4's RTL cannot run, so Land: horizontal position uncontrolled); without
  a height (every mode needs it, STABILIZED's height loop too), or without an attitude, to
  DESCEND (PX4's: reported as AUTO.LAND; a thrust below hover, level, until the land detector
  confirms the landing, :mod:`fc_firmware.setpoints.descend`). Position modes are refused while
  the position estimate is invalid.
* Geofence breach (decided by fc_firmware.navigator.geofence): GF_ACTION (warn, HOLD, RTL, LAND, terminate).
"""
from __future__ import annotations

from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.commander import transitions
from fc_firmware.estimation.health import EstimateAction, ModeNeeds, estimate_failsafe
from fc_firmware.commander.modes import (MODE_ALTCTL, MODE_AUTO, MODE_DESCEND, MODE_HOLD, MODE_LAND, MODE_MISSION,  # noqa: F401 (re-exported)
                               MODE_NAMES_PX4, MODE_OFFBOARD, MODE_POSCTL, MODE_RTL, MODE_STABILIZED, MODE_TAKEOFF,
                               POSITION_MODES, STICK_MODES, mode_key, mode_of_custom, px4_custom_mode)
from fc_firmware.parameters.params import Param, ParamGroup, ParamTable
from fc_firmware.setpoints.types import SetpointStream, TiltSetpoint
from fc_firmware.commander.transitions import Decision, Request, Source

PARAMS = [
    ParamGroup("GCS", [
        Param("GCS_HB_LOSS_T", 10.0, 0.5, 600.0, "s", "GCS heartbeat silence counted as a lost link (as COM_DL_LOSS_T)"),
        Param("GCS_LOSS_ACT", 0, 0, 3, "", "on GCS link loss in the air (as NAV_DLL_ACT): 0 report only (PX4's "
              "default), 1 HOLD, 2 RTL, 3 LAND", integer=True),
    ]),
    ParamGroup("COM", [
        Param("COM_DISARM_LAND", 2.0, 0.0, 20.0, "s", "disarm this long after landing (0: never)"),
        Param("COM_DISARM_PRFLT", 10.0, 0.0, 60.0, "s", "disarm this long after arming without a take-off (0: never)"),
        Param("COM_OBL_ACT", 0, 0, 3, "", "offboard loss: 0 HOLD then LAND after COM_OF_HOLD_T, 1 HOLD, 2 LAND, "
              "3 RTL", integer=True),
        Param("COM_OF_HOLD_T", 5.0, 0.0, 600.0, "s", "offboard loss: how long to hold before landing (COM_OBL_ACT 0)"),
        Param("COM_LOW_BAT_ACT", 3, 0, 3, "", "battery failsafe: 0 warn, 1 RTL at critical, 2 LAND at critical, "
              "3 RTL at critical then LAND at emergency", integer=True),
    ]),
]

FORCE_DISARM = 21196            # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in the air (PX4)

#: failsafe codes in the log (NavRecord.failsafe)
FAILSAFES = {None: 0, "offboard": 1, "sticks": 2, "gcs": 3, "battery": 4, "estimate": 5, "geofence": 6, "plant": 7}

INFO, WARNING, CRITICAL = mavlink2.MAV_SEVERITY_INFO, mavlink2.MAV_SEVERITY_WARNING, mavlink2.MAV_SEVERITY_CRITICAL
BAT_LOW, BAT_CRITICAL, BAT_EMERGENCY = 1, 2, 3                  # fc_firmware.commander.battery warning levels


class Notice(NamedTuple):
    severity: int
    text: str


class Verdict(NamedTuple):
    accepted: bool
    reason: str = ""        # why not


class Situation(NamedTuple):
    """What the commander is told every iteration."""

    armed: bool
    landed: bool
    plant_ok: bool
    battery_warning: int = 0
    attitude_valid: bool = True      # the state estimate (always true on the plant's truth, EST_SOURCE 0)
    xy_valid: bool = True
    z_valid: bool = True
    mission_ok: bool = False           # a mission is stored (AUTO.MISSION may be entered)
    inside_fence: bool = True          # inside every inclusion zone, outside every exclusion zone, within the limits
    still: bool = True                 # not moving (the land detector's speeds): at rest, not falling


class Commander:
    """Arming, mode and failsafe state machine; :meth:`update` runs once per iteration.

    Every mode change, whoever asks for it, goes through :meth:`transition` (the table of
    :mod:`fc_firmware.commander.transitions`); ``epoch`` counts the accepted ones, so the autopilot starts the
    mode's task afresh even when the mode stays the same (a failsafe HOLD ends a goto in HOLD)."""

    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.nav_mode = MODE_STABILIZED
        self.epoch = 0                           # accepted transitions so far
        self.last_source = Source.OPERATOR       # who made the last one
        self.offboard = SetpointStream()         # SET_ATTITUDE_TARGET / SET_POSITION_TARGET_*: OFFBOARD
        self.sticks = SetpointStream()           # MANUAL_CONTROL: the stick modes
        self.failsafe: str | None = None         # the failsafe in effect, if any
        self.last_gcs_heartbeat_us: int | None = None
        self.gcs_lost = False
        self.took_off = False                    # since arming
        self._armed = False
        self._landed_since_us: int | None = None
        self._armed_since_us = 0
        self._offboard_hold_since_us: int | None = None
        self._battery_level = 0
        self._notices: list[Notice] = []
        self._disarm = False
        self._now_us = 0

    # -- the gate ------------------------------------------------------------------------------
    def gate_state(self, sit: Situation, now_us: int | None = None) -> transitions.State:
        """The gate's view of ``sit`` (and of the offboard stream at ``now_us``)."""
        fresh = self.offboard.fresh(self._now_us if now_us is None else now_us, self.params["SP_LOSS_T"])
        return transitions.State(sit.armed, sit.landed, sit.attitude_valid, sit.xy_valid, sit.z_valid, fresh,
                                 sit.mission_ok, sit.inside_fence)

    def transition(self, request: Request, sit: Situation, now_us: int | None = None, failsafe: str = "",
                   text: str = "") -> Decision:
        """The one path of every mode and target change: decided by :func:`transitions.decide`,
        applied here. A failsafe's change (``failsafe`` its kind, ``text`` reported CRITICAL with the
        mode taken) preempts what was flying: the offboard setpoint is dropped (OFFBOARD needs a new
        stream), the navigator's target is ended (``epoch``)."""
        decision = transitions.decide(request, self.gate_state(sit, now_us))
        if not decision.accepted:
            return decision
        self.epoch += 1
        self.last_source = request.source
        if request.source is Source.FAILSAFE:
            self.offboard.clear()
            self.failsafe = failsafe or self.failsafe
            self._notify(CRITICAL, f"{text}: failsafe {MODE_NAMES_PX4[decision.mode]}")
        elif request.source is Source.OPERATOR:
            self.failsafe = None                 # the operator has taken over
            self._offboard_hold_since_us = None
        elif decision.reason:
            self._notify(WARNING, decision.reason)
        self._set_mode(decision.mode)
        return decision

    # -- requests ------------------------------------------------------------------------------
    def gcs_heartbeat(self, now_us: int) -> None:
        if self.gcs_lost:
            self.gcs_lost = False
            self._notify(INFO, "GCS link regained")
            if self.failsafe == "gcs":
                self.failsafe = None
        self.last_gcs_heartbeat_us = now_us

    def may_arm(self, sit: Situation, now_us: int | None = None) -> Verdict:
        if not sit.plant_ok:
            return Verdict(False, "arm: no plant samples")
        if not sit.landed or not sit.still:    # still: a vehicle falling after a forced disarm is not landed yet
            return Verdict(False, "arm: not on the ground" if not sit.landed else "arm: the vehicle is moving")
        if sit.battery_warning >= BAT_CRITICAL:
            return Verdict(False, "arm: battery critical")
        if not sit.attitude_valid:       # the onboard estimate (EST_SOURCE 1) not ready yet (PX4's preflight check)
            return Verdict(False, "arm: no attitude estimate")
        if not sit.z_valid:
            return Verdict(False, "arm: no height estimate")
        if not sit.inside_fence:         # PX4's geofence arming check
            return Verdict(False, "arm: outside the geofence")
        mode = transitions.available(self.nav_mode, self.gate_state(sit, now_us))
        if not mode.accepted or mode.mode != self.nav_mode:
            return Verdict(False, f"arm: mode {mode.reason}")
        return Verdict(True)

    def may_disarm(self, sit: Situation, force: bool) -> Verdict:
        if sit.landed or force:
            return Verdict(True)
        return Verdict(False, "disarm: in the air (force with param2 = 21196)")

    def request_mode(self, mode: int, now_us: int, sit: Situation, goto: bool = False,
                     target_inside_fence: bool = True) -> Verdict:
        """The operator asks for ``mode`` (a mode key; ``goto``: with a new target)."""
        d = self.transition(Request(mode, Source.OPERATOR, goto, target_inside_fence), sit, now_us)
        return Verdict(d.accepted, "" if d.accepted else d.reason)

    def take_disarm(self) -> bool:
        """True once when the commander decided to disarm (auto-disarm)."""
        d, self._disarm = self._disarm, False
        return d

    # -- once per iteration --------------------------------------------------------------------
    def update(self, now_us: int, sit: Situation) -> None:
        """Arming edges, auto-disarm, failsafe checks at ``now_us``."""
        self._now_us = now_us
        if sit.armed and not self._armed:
            self._armed_since_us, self.took_off = now_us, False
        if self._armed != sit.armed:             # armed or disarmed: nothing is failing any more
            self.failsafe = None
            self._offboard_hold_since_us = None
        self._armed = sit.armed
        if sit.armed and not sit.landed:
            self.took_off = True
        self._auto_disarm(now_us, sit)
        self._check_gcs_link(now_us, sit)
        self._check_offboard(now_us, sit)
        self._check_sticks(now_us, sit)
        self._check_battery(sit)
        self._check_estimate(sit)

    def takeoff_done(self, sit: Situation) -> None:
        """The navigator reached the take-off altitude: hold there (PX4: AUTO.LOITER)."""
        if self.nav_mode == MODE_TAKEOFF:
            self.transition(Request(MODE_HOLD, Source.NAVIGATOR), sit)

    def navigator_mode(self, mode: int, sit: Situation) -> Decision:
        """The navigator hands over to ``mode`` (a mission's RTL or LAND item, its end action)."""
        d = self.transition(Request(mode, Source.NAVIGATOR), sit)
        if not d.accepted:
            self._notify(WARNING, f"mission: {d.reason}")
        return d

    def failsafe_action(self, kind: str, mode: int | None, text: str, sit: Situation, terminate: bool = False) -> None:
        """A failsafe decided by another unit (``kind`` "geofence"): a CRITICAL ``text`` and, in the
        air, ``mode`` to fly or (``terminate``) the rotors stopped; None and not terminate: a warning."""
        if terminate and sit.armed:
            self._disarm = True
            self.failsafe = kind
            self._notify(CRITICAL, f"{text}: flight termination")
        elif mode is not None:
            self._failsafe(kind, mode, text, sit)
        else:
            self._notify(WARNING, text)

    def notify(self, severity: int, text: str) -> None:
        """Report ``text`` from another unit (the mission executor) with the commander's notices."""
        self._notify(severity, text)

    def _failsafe(self, kind: str, mode: int, text: str, sit: Situation) -> bool:
        """Ask the gate for the failsafe's ``mode``; report ``text`` with what it did. True when taken."""
        d = self.transition(Request(mode, Source.FAILSAFE), sit, failsafe=kind, text=text)
        if not d.accepted:
            self._notify(WARNING if not sit.armed else CRITICAL, text)
        return d.accepted

    def _auto_disarm(self, now_us: int, sit: Situation) -> None:
        if not (sit.armed and sit.landed):
            self._landed_since_us = None
            return
        if self._landed_since_us is None:
            self._landed_since_us = now_us
        p = self.params.values
        wait_s, since = ((p["COM_DISARM_LAND"], self._landed_since_us) if self.took_off
                         else (p["COM_DISARM_PRFLT"], self._armed_since_us))
        if wait_s > 0.0 and now_us - since >= wait_s * 1e6:
            self._disarm = True
            self._notify(INFO, "landed: auto-disarm" if self.took_off else "no take-off: auto-disarm")

    def _check_offboard(self, now_us: int, sit: Situation) -> None:
        p = self.params.values
        if self.nav_mode == MODE_OFFBOARD and self.offboard.check_loss(now_us, p["SP_LOSS_T"]):
            action = int(p["COM_OBL_ACT"])
            mode = {0: MODE_HOLD, 1: MODE_HOLD, 2: MODE_LAND, 3: MODE_RTL}[action]
            if self._failsafe("offboard", mode, f"setpoint stream lost for {p['SP_LOSS_T']:g} s", sit):
                self._offboard_hold_since_us = now_us if action == 0 else None
        hold = self._offboard_hold_since_us
        if (hold is not None and self.failsafe == "offboard" and self.nav_mode == MODE_HOLD
                and now_us - hold >= p["COM_OF_HOLD_T"] * 1e6):
            self._offboard_hold_since_us = None
            if sit.armed and not sit.landed:
                self._failsafe("offboard", MODE_LAND, "offboard still lost", sit)

    def _check_sticks(self, now_us: int, sit: Situation) -> None:
        timeout = self.params["SP_LOSS_T"]
        if self.nav_mode not in STICK_MODES:
            return
        if self.sticks.check_loss(now_us, timeout):
            self._notify(CRITICAL, f"manual control lost for {timeout:g} s: failsafe level, hold height")
            if sit.armed:
                self.failsafe = "sticks"
        elif self.failsafe == "sticks" and not self.sticks.lost:
            self.failsafe = None             # sticks are back

    def _check_gcs_link(self, now_us: int, sit: Situation) -> None:
        p = self.params.values
        last = self.last_gcs_heartbeat_us
        if last is None or self.gcs_lost or now_us - last <= p["GCS_HB_LOSS_T"] * 1e6:
            return
        self.gcs_lost = True
        mode = {1: MODE_HOLD, 2: MODE_RTL, 3: MODE_LAND}.get(int(p["GCS_LOSS_ACT"]))
        text = f"GCS heartbeat lost for {p['GCS_HB_LOSS_T']:g} s"
        if mode is not None and sit.armed and not sit.landed:     # the action is for the air (NAV_DLL_ACT)
            self._failsafe("gcs", mode, text, sit)
        else:
            self._notify(WARNING, text)

    def _check_estimate(self, sit: Situation) -> None:
        if sit.attitude_valid and sit.xy_valid and sit.z_valid:
            return
        mode = self.nav_mode
        offboard_attitude = mode == MODE_OFFBOARD and isinstance(self.offboard.setpoint, TiltSetpoint)
        sp = self.offboard.setpoint
        own_thrust = offboard_attitude and isinstance(sp, TiltSetpoint) and sp.thrust_n is not None
        needs = ModeNeeds(position=mode in POSITION_MODES or (mode == MODE_OFFBOARD and not offboard_attitude),
                          altitude=mode != MODE_DESCEND and not own_thrust,    # STABILIZED: the paper's height loop
                          manual=mode == MODE_POSCTL)
        fs = estimate_failsafe(sit.armed and not sit.landed, needs, sit.attitude_valid, sit.xy_valid, sit.z_valid,
                               int(self.params["COM_POSCTL_NAVL"]), self.sticks.fresh(self._now_us, self.params["SP_LOSS_T"]))
        if fs.action is EstimateAction.NONE:
            return
        target = {EstimateAction.ALTITUDE: MODE_ALTCTL, EstimateAction.LAND: MODE_LAND}.get(fs.action, MODE_DESCEND)
        if target != mode:
            self._failsafe("estimate", target, fs.reason, sit)

    def _check_battery(self, sit: Situation) -> None:
        level = sit.battery_warning
        if level <= self._battery_level:
            if level < self._battery_level:
                self._battery_level = level
            return
        self._battery_level = level
        names = {BAT_LOW: "low", BAT_CRITICAL: "critical", BAT_EMERGENCY: "emergency"}
        action = int(self.params["COM_LOW_BAT_ACT"])
        mode = None
        if level >= BAT_CRITICAL and action in (1, 3):
            mode = MODE_RTL
        if (level >= BAT_CRITICAL and action == 2) or (level >= BAT_EMERGENCY and action == 3):
            mode = MODE_LAND
        text = f"battery {names.get(level, level)}"
        if mode is not None and sit.armed and not sit.landed and self.nav_mode != mode \
                and not (mode == MODE_RTL and self.nav_mode == MODE_LAND):
            self._failsafe("battery", mode, text, sit)
        else:
            self._notify(WARNING if level == BAT_LOW else CRITICAL, text)

    # -- outputs -------------------------------------------------------------------------------
    def critical(self, armed: bool, plant_ok: bool, fallback: bool) -> bool:
        """True while armed with something failing now (HEARTBEAT system_status CRITICAL)."""
        return armed and (not plant_ok or fallback or self.failsafe is not None)

    def take_notices(self) -> list[Notice]:
        notices, self._notices = self._notices, []
        return notices

    def _set_mode(self, mode: int) -> None:
        if self.nav_mode != mode:
            self.nav_mode = mode
            self._notify(INFO, f"mode {MODE_NAMES_PX4[mode]}")

    def _notify(self, severity: int, text: str) -> None:
        self._notices.append(Notice(severity, text))
