"""The mission executor: AUTO.MISSION flown item by item through the navigator (pure, simulation time).

As PX4's navigator in mission mode, each item becomes one of the navigator's tasks
(:mod:`fc_firmware.navigator.navigator`: take-off, loiter at a target, land) and the executor decides when
the item is done:

=====================  ===========================================================================
NAV_TAKEOFF            climb straight up to the item's altitude (at least MIS_TAKEOFF_ALT above
                       home); done within NAV_MC_ALT_RAD. In the air: climb or descend to it.
                       Its latitude and longitude are not flown (a multicopter takes off vertically)
NAV_WAYPOINT           fly to it (at the mission speed); reached within the acceptance radius
                       (param2, 0 or NaN: NAV_ACC_RAD) horizontally and NAV_MC_ALT_RAD vertically;
                       then hold param1 seconds; yaw param4 [deg] (NaN: keep the heading)
NAV_LOITER_TIME        fly there, then hold param1 seconds
NAV_LOITER_UNLIM       fly there and hold until the operator moves on (MISSION_SET_CURRENT, a mode)
NAV_LAND               fly over the point (lat, lon 0: where it is) at the altitude flown, land on it
                       (MPC_LAND_SPEED near the ground); done when the land detector says landed
NAV_RETURN_TO_LAUNCH   the mission ends and the vehicle switches to AUTO.RTL (PX4: not reported
                       reached, which MAVSDK's "mission finished" relies on)
DO_CHANGE_SPEED        the mission's horizontal (type 0, 1), climb (2) or descent (3) speed from now
                       on (-1: unchanged, -2: the default; at most MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_*)
DO_JUMP                go to item param1, param2 times (counted per DO_JUMP; the counts start over
                       when the mission is loaded or started again)
DO_LAND_START          nothing when flown through; marks the landing sequence that the
                       DO_LAND_START command (MAVProxy's ``land``) jumps to (:func:`land_start`)
=====================  ===========================================================================

A position item first takes off (to its altitude, at least MIS_TAKEOFF_ALT) when the vehicle is
on the ground, so a mission of waypoints flies from the ground (PX4 without MIS_TAKEOFF_REQ). An
item with autocontinue 0 waits at its position once done. Leaving AUTO.MISSION (HOLD, a failsafe)
pauses the mission at its current item; entering it again resumes that item from where the
vehicle is. After the last item the mission is finished: MIS_END_ACT 0 holds at the last position
in AUTO.MISSION (PX4's behaviour), 1 returns to launch, 2 lands; a mission that ended on the
ground stays there, and once the vehicle is disarmed it starts again at item 0 (PX4). Every
completed item is reported (MISSION_ITEM_REACHED, and a STATUSTEXT for the position items).

A mission stored in flight is flown at once from its current item (flagged in the upload, else
the index kept within the new mission, as PX4). A mission cleared, or marked not feasible by the
mission service (:meth:`MissionStore.mark`), while in AUTO.MISSION is no longer flown: the vehicle
holds where it is and the executor hands it over to HOLD (:class:`Handover`; PX4: "no valid
mission available, loitering"), and it is not :attr:`MissionExecutor.valid` (AUTO.MISSION refused)
until a feasible one is stored.
"""
from __future__ import annotations

import math
from collections import deque
from enum import Enum
from typing import Callable, NamedTuple, Sequence

from fc_firmware.control.position import State
from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission.items import MissionItem
from fc_firmware.navigator.mission.storage import MissionStore
from fc_firmware.navigator.navigator import DEFAULT_SPEEDS, Navigator, NavOutput, Task
from fc_firmware.parameters.params import Param, ParamGroup, ParamTable

PARAMS = ParamGroup("MIS", [
    Param("MIS_END_ACT", 0, 0, 2, "", "after the last mission item (unless it landed): 0 hold there in "
          "AUTO.MISSION (PX4), 1 RTL, 2 LAND", integer=True),
])

NAN = math.nan
MAX_STEPS = 64                   # items (DO_*, jumps) completed in one iteration at most
REACHED_KEPT = 64                # reached items remembered for the telemetry
END_HOLD, END_RTL, END_LAND = 0, 1, 2

Vec3 = tuple[float, float, float]


class Handover(str, Enum):
    """The mode the executor hands the vehicle to (:meth:`MissionExecutor.take_mode_request`); a
    ``str`` so it also compares equal to its value ("rtl", "land", "hold")."""

    RTL = "rtl"                  # a NAV_RETURN_TO_LAUNCH item, MIS_END_ACT 1
    LAND = "land"                # MIS_END_ACT 2
    HOLD = "hold"                # the mission can no longer be flown (cleared, not feasible): hold here


class Phase(Enum):
    START = "start the current item"
    CLIMB = "take off before a position item"
    TAKEOFF = "take off (the item)"
    FLY = "fly to the item"
    HOLD = "hold at the item"
    WAIT = "wait at the item"
    APPROACH = "fly over the landing point"
    LAND = "land"
    DONE = "finished"


class Context(NamedTuple):
    """What the executor reads each iteration."""

    state: State
    landed: bool
    armed: bool
    now_us: int
    home_down_m: float
    locate: Callable[[MissionItem], Vec3]     # the item's NED position (lat, lon 0: here; NaN altitude kept NaN)


class MissionExecutor:
    """Runs the stored mission (:class:`MissionStore`, type MISSION) on the navigator ``nav``."""

    def __init__(self, params: ParamTable, nav: Navigator, store: MissionStore) -> None:
        self.params = params
        self.nav = nav
        self.store = store
        self.items: tuple[MissionItem, ...] = ()
        self.current = 0
        self.active = False              # in AUTO.MISSION
        self.started = False             # started since loaded / rewound
        self.finished = False
        self.reached: deque[int] = deque(maxlen=REACHED_KEPT)
        self.reached_count = 0           # items reached in total (the telemetry sends the new ones)
        self.current_changes = 0         # incremented whenever `current` changes (MISSION_CURRENT is sent)
        self._revision = -1                  # the store's plan not taken yet
        self._phase = Phase.START
        self._target: Vec3 = (NAN, NAN, NAN)
        self._yaw = NAN
        self._hold_until_us = 0
        self._jumps: dict[int, int] = {}
        self._climb_down = NAN
        self._announce = False
        self._texts: list[str] = []
        self._flying = False             # airborne since the mission was (re)started
        self._touched_down = False       # landed since, by the mission: only a take-off item flies on
        self._mode_request: Handover | None = None
        self._problem = ""               # why the stored mission cannot be flown (the store's mark)
        self._stop = False               # hold where the vehicle is at the next update

    # -- the mission -------------------------------------------------------------------------
    @property
    def valid(self) -> bool:
        """A mission to fly is stored (also one stored since the last iteration) and feasible."""
        return not self.unflyable

    @property
    def unflyable(self) -> str:
        """Why the stored mission cannot be flown ("" when it can): none stored, or not feasible."""
        plan = self.store.plan(it.MISSION)
        return "no mission stored" if not plan.items else plan.problem

    def sync(self, armed: bool) -> None:
        """Once per iteration: take a newly stored mission (in flight: flown from its current item
        at once, as PX4) or its feasibility; rewind a finished one once disarmed. In AUTO.MISSION,
        a mission cleared or no longer feasible is handed over to HOLD (PX4: "no valid mission
        available, loitering")."""
        revision, plan = self.store.revision[it.MISSION], self.store.plan(it.MISSION)
        problem = plan.problem if plan.items else ""
        if revision != self._revision:
            self._revision = revision
            self.items = plan.items
            # no item flagged current: PX4 keeps the index (within the new mission)
            self._rewind(plan.current if plan.current is not None else min(self.current, max(len(self.items) - 1, 0)))
            if self.items:
                self._texts.append(f"mission: {len(self.items)} items loaded")
            elif self.active:
                self._hand_over_to_hold(armed, "mission cleared")
        elif self.finished and not armed:
            self._rewind(0)
        if problem != self._problem:
            self._problem = problem
            if problem and self.active:
                self._hand_over_to_hold(armed, "mission not feasible")
            elif not problem and plan.items:
                self._announce = self.active

    def _hand_over_to_hold(self, armed: bool, why: str) -> None:
        """The mission can no longer be flown while in AUTO.MISSION: hold where the vehicle is."""
        self._phase = Phase.START
        if not armed:
            return
        self._stop = True
        self._mode_request = Handover.HOLD
        self._texts.append(f"{why}: no valid mission, holding")

    def _rewind(self, current: int) -> None:
        self._set_current(current)
        self.started = self.finished = False
        self._announce = self.active
        self._jumps.clear()
        self.nav.speeds = DEFAULT_SPEEDS
        self._phase = Phase.START

    def _set_current(self, seq: int) -> None:
        if seq != self.current:
            self.current = seq
            self.current_changes += 1

    def set_current(self, seq: int, reset_jumps: bool = False) -> bool:
        """MISSION_SET_CURRENT / MAV_CMD_DO_SET_MISSION_CURRENT: fly item ``seq`` next (now, when in
        AUTO.MISSION). False if there is no such item."""
        if not 0 <= seq < len(self.items):
            return False
        self._set_current(seq)
        self.current_changes += 1       # reported even when unchanged (the spec: broadcast MISSION_CURRENT)
        self.finished = False
        if reset_jumps:
            self._jumps.clear()
        self._phase = Phase.START
        self._texts.append(f"mission: current item {seq}")
        return True

    def activate(self, on: bool) -> None:
        """Entering (``on``) or leaving AUTO.MISSION; leaving pauses at the current item."""
        if on and not self.active:
            self._flying = self._touched_down = False      # the operator started (or resumed) it
            if self.finished:
                self._rewind(0)
            self._phase = Phase.START
            self._announce = True
        self.active = on

    @property
    def has_texts(self) -> bool:
        return bool(self._texts)

    def take_texts(self) -> list[str]:
        texts, self._texts = self._texts, []
        return texts

    def take_mode_request(self) -> Handover | None:
        """RTL, LAND or HOLD once, when the mission hands the vehicle to that mode."""
        request, self._mode_request = self._mode_request, None
        return request

    @property
    def state(self) -> str:
        """no_mission, not_started, active, paused or complete (MISSION_CURRENT.mission_state)."""
        if not self.items:
            return "no_mission"
        if self.finished:
            return "complete"
        if not self.started:
            return "not_started"
        return "active" if self.active else "paused"

    # -- every iteration in AUTO.MISSION -----------------------------------------------------
    def update(self, ctx: Context) -> NavOutput:
        s = ctx.state
        if self._stop:                    # the mission was taken away: brake and hold here
            self._stop = False
            self.nav.loiter(s)
        if not ctx.armed or not self.items or self._problem:
            self._phase = Phase.START if self.items and not self.finished else self._phase
            if self.nav.task is not Task.LOITER:
                self.nav.loiter(s)
            return self._output(ctx, idle=ctx.landed or not ctx.armed)
        if self._announce:
            self._announce = False
            self._texts.append(f"mission {'resumed' if self.started else 'started'} at item {self.current} "
                               f"of {len(self.items)}")
            self.started = True
        if not ctx.landed:
            self._flying = True
        elif self._flying:                # a touchdown in this mission (its LAND item, or the ground)
            self._flying, self._touched_down = False, True
        for _ in range(MAX_STEPS):
            if not self._step(ctx):
                break
        idle = ctx.landed and self._phase in (Phase.DONE, Phase.WAIT, Phase.START)
        return self._output(ctx, idle=idle)

    def _output(self, ctx: Context, idle: bool) -> NavOutput:
        out = self.nav.update(ctx.state, ctx.landed, ctx.home_down_m)
        if idle and ctx.landed:
            return out._replace(task=Task.IDLE, climbing=False, descending=False)
        if out.task is Task.TAKEOFF:                 # never "done" to the autopilot: the mission moves on
            out = out._replace(done=False)
        return out

    def _step(self, ctx: Context) -> bool:
        """Advance the current item once; True if something changed that needs another look now."""
        phase = self._phase
        if phase is Phase.START:
            return self._begin(ctx)
        if phase is Phase.DONE or phase is Phase.WAIT:
            return False
        s, p = ctx.state, self.params.values
        item = self.items[self.current]
        if phase is Phase.CLIMB or phase is Phase.TAKEOFF:
            if abs(s.position_m[2] - self._climb_down) > p["NAV_MC_ALT_RAD"]:
                return False
            if phase is Phase.TAKEOFF:
                return self._complete(ctx)
            self._fly(s, item)                       # airborne: now to the item itself
            return False
        if phase is Phase.FLY:
            if not self._at_target(s, item):
                return False
            if item.command == it.LOITER_UNLIM:
                self._phase = Phase.WAIT
                self._report(item)
                return False
            hold = item.param1 if item.command in (it.WAYPOINT, it.LOITER_TIME) else 0.0
            if math.isfinite(hold) and hold > 0.0:
                self._phase, self._hold_until_us = Phase.HOLD, ctx.now_us + round(hold * 1e6)
                return False
            return self._complete(ctx)
        if phase is Phase.HOLD:
            return ctx.now_us >= self._hold_until_us and self._complete(ctx)
        if phase is Phase.APPROACH:
            if math.hypot(s.position_m[0] - self._target[0], s.position_m[1] - self._target[1]) \
                    > p["NAV_ACC_RAD"] / 4:
                return False
            self._phase = Phase.LAND
            self.nav.land(s, (self._target[0], self._target[1]))
            return False
        if phase is Phase.LAND:
            return ctx.landed and self._complete(ctx)
        return False

    def _begin(self, ctx: Context) -> bool:
        """Start the current item; True if it completed at once (DO_* items, jumps)."""
        s, item, p = ctx.state, self.items[self.current], self.params.values
        cmd = item.command
        if cmd == it.DO_CHANGE_SPEED:
            self._change_speed(item)
            return self._complete(ctx)
        if cmd == it.DO_LAND_START:
            return self._complete(ctx)
        if cmd == it.DO_JUMP:
            target, repeat = int(item.param1), int(item.param2)
            taken = self._jumps.get(self.current, 0)
            if taken < repeat:
                self._jumps[self.current] = taken + 1
                self._texts.append(f"mission: item {self.current} jumps to item {target} "
                                   f"({taken + 1} of {repeat})")
                self._set_current(target)
                return True
            return self._complete(ctx, report=False)
        if cmd == it.RETURN_TO_LAUNCH:        # not reported reached (PX4; MAVSDK counts on it): handed over
            self._texts.append(f"mission: item {self.current} (NAV_RETURN_TO_LAUNCH): returning to launch")
            self._finish(ctx, Handover.RTL)
            return False
        north, east, down = ctx.locate(item)
        self._yaw = math.radians(item.param4) if cmd != it.LOITER_TIME and math.isfinite(item.param4) else NAN
        if cmd == it.LAND:
            if ctx.landed:
                return self._complete(ctx)
            self._target = (north, east, s.position_m[2])
            self._phase = Phase.APPROACH
            self.nav.loiter(s, self._target, self._yaw)
            return False
        self._target = (north, east, down)
        climb_to = min(down, ctx.home_down_m - p["MIS_TAKEOFF_ALT"])     # at least MIS_TAKEOFF_ALT up
        if ctx.landed and self._touched_down and cmd != it.TAKEOFF:
            # landed by the mission itself: only a take-off item flies on (never airborne again unasked)
            self._texts.append(f"mission: item {self.current} ({it.COMMAND_NAMES.get(cmd, cmd)}) after the landing needs a "
                               f"take-off item first: the mission ends")
            self._finish(ctx, None)
            return False
        if ctx.landed:
            self._touched_down = False
            self._climb_down = climb_to
            self._phase = Phase.TAKEOFF if cmd == it.TAKEOFF else Phase.CLIMB
            self.nav.takeoff(s, ctx.home_down_m, ctx.home_down_m - climb_to)
            if not math.isnan(self._yaw):
                self.nav.yaw_rad = self._yaw
            return False
        if cmd == it.TAKEOFF:                 # in the air: climb (or descend) to the take-off altitude
            self._climb_down = climb_to
            self._phase = Phase.TAKEOFF
            self.nav.loiter(s, (s.position_m[0], s.position_m[1], climb_to), self._yaw)
            return False
        self._fly(s, item)
        return False

    def _fly(self, s: State, item: MissionItem) -> None:
        self._phase = Phase.FLY
        if item.here:                          # lat, lon 0: stay over the point where the item began
            self._target = (s.position_m[0], s.position_m[1], self._target[2])
        self.nav.loiter(s, self._target, self._yaw)

    def _at_target(self, s: State, item: MissionItem) -> bool:
        p = self.params.values
        radius = item.param2 if item.command == it.WAYPOINT and item.param2 > 0.0 else p["NAV_ACC_RAD"]
        t = self._target
        return (math.hypot(s.position_m[0] - t[0], s.position_m[1] - t[1]) <= radius
                and abs(s.position_m[2] - t[2]) <= p["NAV_MC_ALT_RAD"])

    def _change_speed(self, item: MissionItem) -> None:
        kind = 1 if math.isnan(item.param1) else int(item.param1)
        speed = item.param2
        if speed == -1.0:
            return
        self._texts.append("mission: " + self.nav.change_speed(kind, None if speed == -2.0 else speed))

    def _report(self, item: MissionItem) -> None:
        self.reached.append(self.current)
        self.reached_count += 1
        if item.command in it.NAV_POSITION:
            self._texts.append(f"mission: item {self.current} ({it.COMMAND_NAMES[item.command]}) reached")

    def _complete(self, ctx: Context, report: bool = True) -> bool:
        """The current item is done: report it, go on to the next one (or finish)."""
        item = self.items[self.current]
        if report:
            self._report(item)
        if not item.autocontinue and item.command in it.NAV_POSITION and item.command != it.LAND:
            self._phase = Phase.WAIT           # autocontinue 0: wait here for the operator
            return False
        if self.current + 1 >= len(self.items):
            self._finish(ctx, None)
            return False
        self._set_current(self.current + 1)
        self._phase = Phase.START
        return True

    def _finish(self, ctx: Context, handover: Handover | None) -> None:
        self.finished = True
        self._phase = Phase.DONE
        action = int(self.params["MIS_END_ACT"])
        if handover is None and not ctx.landed:
            handover = {END_RTL: Handover.RTL, END_LAND: Handover.LAND}.get(action)
            if handover is None:                # hold where the last item left it
                self.nav.loiter(ctx.state, self._target if all(map(math.isfinite, self._target)) else None,
                                self._yaw)
        self._mode_request = handover
        self._texts.append("mission finished" + (f": {handover.value.upper()}" if handover else
                                                 ", landed" if ctx.landed else ", holding"))


def land_start(items: Sequence[MissionItem]) -> int | None:
    """The index of the mission's (first) DO_LAND_START item, the start of its landing sequence
    (PX4's ``get_land_start_index``), or None without one."""
    return next((seq for seq, item in enumerate(items) if item.command == it.DO_LAND_START), None)


def item_position(item: MissionItem, to_local: Callable[[float, float, float], Vec3], home_amsl_m: float,
                  here_m: Vec3) -> Vec3:
    """NED of ``item``: its latitude, longitude and altitude (above home in the relative frames)
    through ``to_local(lat, lon, alt_amsl)``; latitude and longitude 0 keep ``here_m``'s."""
    alt = item.z + home_amsl_m if item.relative else item.z
    if item.here:
        down = to_local(0.0, 0.0, alt)[2] if math.isfinite(alt) else NAN
        return here_m[0], here_m[1], down
    north, east, down = to_local(item.lat_deg, item.lon_deg, alt if math.isfinite(alt) else 0.0)
    return north, east, down if math.isfinite(alt) else NAN
