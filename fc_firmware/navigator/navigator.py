"""Navigator: the auto modes as trajectory setpoints (pure, simulation time).

As PX4's navigator, each auto mode is a small task that turns the vehicle's state into a
:class:`~fc_firmware.control.position.Setpoint` for the position controller, with the speed
limits of the mode, and says when it is done:

=========  ==================================================================================
TAKEOFF    climb straight up to MIS_TAKEOFF_ALT above home (or the commanded altitude), heading
           kept; done within NAV_ACC_RAD (vertically) of the target; the commander then loiters
LOITER     hold a position and heading: where braking from the speed the mode was entered at
           comes to rest (PX4's braking stop point: :func:`stopping_point`), or the goto target
           (MAV_CMD_DO_REPOSITION) flown to at MPC_XY_CRUISE
LAND       descend over the entry position (MPC_Z_VEL_MAX_DN above MPC_LAND_ALT2, then MPC_LAND_SPEED); done when the land detector says
           landed (the commander disarms after COM_DISARM_LAND)
RTL        climb to RTL_RETURN_ALT above home (or stay higher), fly home at MPC_XY_CRUISE, land
=========  ==================================================================================

The cruise speeds (horizontal, climb, descent) are the parameters' unless changed: a mission's
DO_CHANGE_SPEED item or the DO_CHANGE_SPEED command (MAVSDK's ``set_current_speed``) set them for
every task from then on (the current goto, mission leg or return), at most MPC_XY_VEL_MAX /
MPC_Z_VEL_MAX_UP / _DN, until the default is asked back, a take-off starts or a mission is
(re)loaded or started again (as PX4's navigator, one cruising speed for mission, goto and RTL).
"""
from __future__ import annotations

import math
from enum import Enum
from typing import NamedTuple

from fc_firmware.control.position import Limits, Setpoint, State
from fc_firmware.parameters.params import Param, ParamGroup, ParamTable

PARAMS = [
    ParamGroup("MIS", [
        Param("MIS_TAKEOFF_ALT", 2.5, 0.5, 100.0, "m", "take-off altitude above home"),
    ]),
    ParamGroup("NAV", [
        Param("NAV_ACC_RAD", 2.0, 0.05, 200.0, "m", "acceptance radius: a target is reached within it "
              "(PX4: 10 m, sized for missions)"),
        Param("NAV_MC_ALT_RAD", 0.3, 0.05, 10.0, "m", "vertical acceptance: take-off done within it"),
    ]),
    ParamGroup("RTL", [
        Param("RTL_RETURN_ALT", 30.0, 0.0, 1000.0, "m", "return altitude above home (PX4: 60 m)"),
    ]),
    ParamGroup("MPC", [
        Param("MPC_LAND_SPEED", 0.5, 0.2, 3.0, "m/s", "descent rate of LAND and RTL's landing near the ground "
              "(PX4: 0.7 m/s)"),
        Param("MPC_LAND_ALT2", 5.0, 0.0, 100.0, "m", "above this height a landing descends at MPC_Z_VEL_MAX_DN"),
    ]),
]

NAN = math.nan
BRAKE_DELAY_S = 0.6      # PX4's braking prediction: the deceleration builds up over this long at the jerk limit


def stopping_point(s: State, accel_m_s2: float) -> tuple[float, float, float]:
    """Where a multirotor braking from its horizontal velocity comes to rest, at its height now: along
    its course, ``v (v / (2 a) + BRAKE_DELAY_S)`` ahead (PX4's navigator predicts its loiter point
    this way, with ``a`` = MPC_ACC_HOR: holding where the mode was entered, the vehicle would
    overshoot it and fly back)."""
    vn, ve = s.velocity_m_s[0], s.velocity_m_s[1]
    v = math.hypot(vn, ve)
    if not v > 0.0:
        return s.position_m
    ahead = v / (2.0 * accel_m_s2) + BRAKE_DELAY_S            # distance / v
    return (s.position_m[0] + vn * ahead, s.position_m[1] + ve * ahead, s.position_m[2])


class Task(Enum):
    IDLE = "idle"
    TAKEOFF = "takeoff"
    LOITER = "loiter"
    LAND = "land"
    RTL_CLIMB = "rtl climb"
    RTL_RETURN = "rtl return"
    RTL_LAND = "rtl land"


class NavOutput(NamedTuple):
    setpoint: Setpoint
    limits: Limits
    task: Task
    done: bool              # the task reached its end (take-off altitude; landed)
    climbing: bool          # for the land detector
    descending: bool


class Speeds(NamedTuple):
    """Cruise speeds that replace the parameters' (None: the parameter)."""

    xy_m_s: float | None = None
    up_m_s: float | None = None
    down_m_s: float | None = None


DEFAULT_SPEEDS = Speeds()
SPEED_KINDS = ("horizontal", "horizontal", "climb", "descent")     # DO_CHANGE_SPEED param1 0..3


class Navigator:
    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.task = Task.IDLE
        self.target_m = (NAN, NAN, NAN)      # NED
        self.yaw_rad = NAN
        self.speeds = DEFAULT_SPEEDS

    def change_speed(self, kind: int, speed_m_s: float | None) -> str:
        """DO_CHANGE_SPEED: the ``kind`` (0, 1 horizontal, 2 climb, 3 descent) cruise speed from now
        on (None: the default); what changed, as a text."""
        field = ("xy_m_s", "xy_m_s", "up_m_s", "down_m_s")[kind]
        self.speeds = self.speeds._replace(**{field: speed_m_s})
        return f"{SPEED_KINDS[kind]} speed " + ("default" if speed_m_s is None else f"{speed_m_s:g} m/s")

    def limits(self) -> Limits:
        """The cruise limits: the changed speeds (at most the parameters' maxima), else the defaults."""
        p, s = self.params.values, self.speeds
        return Limits(p["MPC_XY_CRUISE"] if s.xy_m_s is None else min(s.xy_m_s, p["MPC_XY_VEL_MAX"]),
                      p["MPC_Z_VEL_MAX_UP"] if s.up_m_s is None else min(s.up_m_s, p["MPC_Z_VEL_MAX_UP"]),
                      p["MPC_Z_VEL_MAX_DN"] if s.down_m_s is None else min(s.down_m_s, p["MPC_Z_VEL_MAX_DN"]))

    # -- starting a task -----------------------------------------------------------------------
    def takeoff(self, s: State, home_down_m: float, altitude_m: float | None = None) -> None:
        """Climb to ``altitude_m`` (default MIS_TAKEOFF_ALT) above home, over the current position."""
        alt = self.params["MIS_TAKEOFF_ALT"] if altitude_m is None else altitude_m
        self.task = Task.TAKEOFF
        self.target_m = (s.position_m[0], s.position_m[1], home_down_m - alt)
        self.yaw_rad = s.yaw_rad

    def loiter(self, s: State, target_m: tuple[float, float, float] | None = None, yaw_rad: float = NAN) -> None:
        """Hold ``target_m`` (default: where braking from the speed now stops) with ``yaw_rad`` (default:
        the heading now)."""
        self.task = Task.LOITER
        self.target_m = stopping_point(s, self.params["MPC_ACC_HOR"]) if target_m is None else target_m
        self.yaw_rad = s.yaw_rad if not math.isfinite(yaw_rad) else yaw_rad

    def hold_target(self, s: State) -> None:
        """Loiter at the current target (after a take-off: the take-off point, not where it is now)."""
        self.loiter(s, self.target_m if all(map(math.isfinite, self.target_m)) else None, self.yaw_rad)

    def land(self, s: State, at_m: tuple[float, float] | None = None) -> None:
        """Descend over ``at_m`` (north, east; default: where the vehicle is) until landed."""
        self.task = Task.LAND
        self.target_m = (s.position_m[0], s.position_m[1], NAN) if at_m is None else (at_m[0], at_m[1], NAN)
        self.yaw_rad = s.yaw_rad

    def rtl(self, s: State, home_m: tuple[float, float, float]) -> None:
        self.task = Task.RTL_CLIMB
        self._home = home_m
        self.yaw_rad = s.yaw_rad
        self.target_m = (s.position_m[0], s.position_m[1], min(s.position_m[2], self._return_down_m()))

    def stop(self) -> None:
        self.task = Task.IDLE

    def _return_down_m(self) -> float:
        return self._home[2] - self.params["RTL_RETURN_ALT"]

    # -- every iteration -----------------------------------------------------------------------
    def update(self, s: State, landed: bool, home_down_m: float) -> NavOutput:
        p = self.params.values
        cruise = self.limits()
        t = self.task
        if t is Task.RTL_CLIMB and abs(s.position_m[2] - self.target_m[2]) <= p["NAV_MC_ALT_RAD"]:
            self.task = t = Task.RTL_RETURN
            self.target_m = (self._home[0], self._home[1], self.target_m[2])
        if t is Task.RTL_RETURN and math.hypot(s.position_m[0] - self._home[0],
                                              s.position_m[1] - self._home[1]) <= p["NAV_ACC_RAD"] / 4:
            self.task = t = Task.RTL_LAND
            self.target_m = (self._home[0], self._home[1], NAN)
        if t in (Task.LAND, Task.RTL_LAND):
            height = home_down_m - s.position_m[2]
            rate = p["MPC_Z_VEL_MAX_DN"] if height > p["MPC_LAND_ALT2"] else p["MPC_LAND_SPEED"]
            sp = Setpoint((self.target_m[0], self.target_m[1], NAN), (NAN, NAN, rate), yaw_rad=self.yaw_rad)
            return NavOutput(sp, cruise, t, landed, False, True)
        if t is Task.IDLE:
            return NavOutput(Setpoint(), cruise, t, False, False, False)
        sp = Setpoint(self.target_m, yaw_rad=self.yaw_rad)
        done = t is Task.TAKEOFF and abs(s.position_m[2] - self.target_m[2]) <= p["NAV_MC_ALT_RAD"]
        climbing = t in (Task.TAKEOFF, Task.RTL_CLIMB) and s.position_m[2] > self.target_m[2]
        return NavOutput(sp, cruise, t, done, climbing, False)
