"""Follow-target: fly at a distance, angle and height from a moving target (pure, as PX4's
FlightTaskAutoFollowTarget and its target estimator).

The target comes in FOLLOW_TARGET messages (MAVSDK's follow_me sends them about once a second)
as :class:`TargetFix` records. Each fix updates the target estimate with FLW_TGT_RS smoothing:
``estimate = RS x (previous estimate, carried to this time with its velocity) + (1 - RS) x fix``,
so 0 follows every fix as it comes and values near 1 smooth hard (lower is more responsive, as
PX4). The velocity is the fix's when it says it carries one (``est_capabilities`` bit 1), else
the change of position between fixes, smoothed alike. Between fixes the target is carried on with
that velocity (at most :data:`PREDICT_MAX_S`); a target silent for :data:`TARGET_TIMEOUT_S` is
lost and the vehicle holds where it is until a fix comes again (PX4's estimator times out too).

The vehicle's point is the target's position plus FLW_TGT_DST along the target's course turned
by FLW_TGT_FA (0 in front, 90 to its right, 180 behind, clockwise seen from above). The course is
the target's velocity direction while it moves faster than :data:`MIN_COURSE_SPEED_M_S`; before
that, the direction from the target to the vehicle seen as "behind" (the vehicle stays on its
side). The offset's direction turns towards a new one at most FLW_TGT_MAX_VEL / FLW_TGT_DST rad/s
(the tangential speed of PX4's follow orbit). The height: FLW_TGT_ALT_M 0 (and 1: there is no
terrain here, so as 0) holds the altitude the mode was entered at, at least FLW_TGT_HT above
home; 2 tracks the target's altitude + FLW_TGT_HT. Never below :data:`MIN_HEIGHT_M` above home
(PX4's minimum safety altitude). As PX4, the vehicle first reaches its height (within
:data:`ALT_ACCEPTANCE_M`) and only then moves horizontally; it faces the target beyond 1 m.

The point is smoothed open loop, as PX4's target position filter: a first-order lag of
:data:`POINT_FILTER_S` fed with the point carried :data:`POINT_FILTER_S` ahead at the target's
velocity, so a fix's jump is spread out and a target at constant velocity is not lagged. The
setpoint is the point with the target's velocity as feed-forward, flown as given (``direct_xy``:
not through the position controller's trajectory, whose lag inside this loop made the vehicle
swing metres about a moving point), as PX4's follow task feeds its position controller.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from fc_firmware.control.position import Limits, Setpoint, State
from fc_firmware.parameters.params import Param, ParamGroup, ParamTable

PARAMS = ParamGroup("FLW_TGT", [
    Param("FLW_TGT_HT", 8.0, 8.0, 1000.0, "m", "follow-target: height above the target (or home)"),
    Param("FLW_TGT_DST", 8.0, 1.0, 1000.0, "m", "follow-target: horizontal distance from the target"),
    Param("FLW_TGT_FA", 180.0, -180.0, 180.0, "deg", "follow-target: angle from the target's course, clockwise "
          "(0 in front, 90 right, 180 behind)"),
    Param("FLW_TGT_RS", 0.1, 0.0, 1.0, "", "follow-target: smoothing of the target's fixes (0 none; lower is "
          "more responsive)"),
    Param("FLW_TGT_ALT_M", 0, 0, 2, "", "follow-target altitude: 0 constant (at least FLW_TGT_HT above home), "
          "1 terrain (no terrain here: as 0), 2 track the target's altitude + FLW_TGT_HT", integer=True),
    Param("FLW_TGT_MAX_VEL", 5.0, 0.0, 20.0, "m/s", "follow-target: tangential speed of a change of the "
          "follow angle (the offset turns at this / FLW_TGT_DST)"),
])

NAN = math.nan
TARGET_TIMEOUT_S = 5.0          # a target silent this long is lost (hold)
PREDICT_MAX_S = 1.0             # the target is carried on with its velocity at most this long after a fix
MIN_COURSE_SPEED_M_S = 0.3      # slower than this the target's course is kept (PX4: heading from motion)
MIN_HEIGHT_M = 1.0              # never lower above home (PX4's minimum safety altitude)
ALT_ACCEPTANCE_M = 3.0          # height first, then horizontally (PX4's ALT_ACCEPTANCE_THRESHOLD)
FACE_TARGET_M = 1.0             # faces the target when farther than this
POINT_FILTER_S = 1.0            # the vehicle's point is filtered over about one fix (MAVSDK: 1 Hz)
CAP_VELOCITY = 2                # FOLLOW_TARGET est_capabilities: bit 1, the velocity is valid


class TargetFix(NamedTuple):
    time_us: int
    position_m: tuple[float, float, float]       # NED; down NaN: no altitude
    velocity_m_s: tuple[float, float, float]     # NED; NaN: not known


class TargetEstimate(NamedTuple):
    time_us: int
    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]


def smooth(previous: TargetEstimate | None, last_fix: TargetFix | None, fix: TargetFix, rs: float) -> TargetEstimate:
    """The target estimate after ``fix`` (``last_fix``: the fix before it, for a velocity from motion)."""
    vel = fix.velocity_m_s
    if not all(map(math.isfinite, vel[:2])):
        if last_fix is not None and fix.time_us > last_fix.time_us:
            dt = (fix.time_us - last_fix.time_us) * 1e-6
            vel = tuple((a - b) / dt if math.isfinite(a - b) else 0.0
                        for a, b in zip(fix.position_m, last_fix.position_m))   # type: ignore[assignment]
        else:
            vel = (0.0, 0.0, 0.0)
    vel = tuple(v if math.isfinite(v) else 0.0 for v in vel)                    # type: ignore[assignment]
    if previous is None:
        return TargetEstimate(fix.time_us, fix.position_m, vel)
    carried = predict(previous, fix.time_us)
    pos = tuple(p if not math.isfinite(c) else rs * c + (1.0 - rs) * p for c, p in zip(carried, fix.position_m))
    vel_smoothed = tuple(rs * a + (1.0 - rs) * b for a, b in zip(previous.velocity_m_s, vel))
    return TargetEstimate(fix.time_us, pos, vel_smoothed)                       # type: ignore[arg-type]


def predict(e: TargetEstimate, now_us: int) -> tuple[float, float, float]:
    """Where the target is at ``now_us``: carried on with its velocity (at most PREDICT_MAX_S)."""
    dt = min(max((now_us - e.time_us) * 1e-6, 0.0), PREDICT_MAX_S)
    return (e.position_m[0] + e.velocity_m_s[0] * dt, e.position_m[1] + e.velocity_m_s[1] * dt,
            e.position_m[2] + e.velocity_m_s[2] * dt)


def _rotate(u: tuple[float, float], angle_rad: float) -> tuple[float, float]:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return c * u[0] - s * u[1], s * u[0] + c * u[1]


class FollowTarget:
    """The follow task: :meth:`fix` for each FOLLOW_TARGET, :meth:`update` every iteration."""

    def __init__(self, params: ParamTable, s: State, home_down_m: float) -> None:
        self.params = params
        self.estimate: TargetEstimate | None = None
        self._last_fix: TargetFix | None = None
        self._course: tuple[float, float] | None = None       # the target's direction of motion (unit)
        self._offset_dir: tuple[float, float] | None = None   # unit, from the target to the vehicle's point
        self._hold = s.position_m
        self._holding = True
        self._entry_down_m = s.position_m[2]
        self._home_down_m = home_down_m
        self._last_us: int | None = None
        self._point: tuple[float, float] | None = None         # the vehicle's point, filtered

    def fix(self, f: TargetFix) -> None:
        self.estimate = smooth(self.estimate, self._last_fix, f, self.params["FLW_TGT_RS"])
        self._last_fix = f

    def lost(self, now_us: int) -> bool:
        e = self.estimate
        return e is None or now_us - e.time_us > TARGET_TIMEOUT_S * 1e6

    def desired_down_m(self, target_down_m: float) -> float:
        p = self.params.values
        floor = self._home_down_m - MIN_HEIGHT_M
        if int(p["FLW_TGT_ALT_M"]) == 2 and math.isfinite(target_down_m):
            return min(target_down_m - p["FLW_TGT_HT"], floor)
        return min(self._entry_down_m, self._home_down_m - p["FLW_TGT_HT"], floor)

    def update(self, s: State, now_us: int, cruise: Limits) -> tuple[Setpoint, Limits]:
        p = self.params.values
        dt = 0.0 if self._last_us is None else (now_us - self._last_us) * 1e-6
        self._last_us = now_us
        limits = cruise._replace(xy_m_s=p["MPC_XY_VEL_MAX"])
        e = self.estimate
        if e is None or self.lost(now_us):        # no target: hold where it was when the target went
            if not self._holding:
                self._hold, self._holding, self._offset_dir, self._point = s.position_m, True, None, None
            return Setpoint(self._hold), cruise
        self._holding = False
        target = predict(e, now_us)
        v = e.velocity_m_s
        if math.hypot(v[0], v[1]) > MIN_COURSE_SPEED_M_S:
            speed = math.hypot(v[0], v[1])
            self._course = (v[0] / speed, v[1] / speed)
        to_vehicle = (s.position_m[0] - target[0], s.position_m[1] - target[1])
        d = math.hypot(*to_vehicle)
        if self._course is None:     # not moved yet: the vehicle's side is "behind"
            self._course = (-to_vehicle[0] / d, -to_vehicle[1] / d) if d > 1e-6 else (math.cos(s.yaw_rad),
                                                                                      math.sin(s.yaw_rad))
        wanted = _rotate(self._course, math.radians(p["FLW_TGT_FA"]))
        self._offset_dir = wanted if self._offset_dir is None else self._turn(self._offset_dir, wanted, dt)
        dist = p["FLW_TGT_DST"]
        down = self.desired_down_m(target[2])
        yaw = math.atan2(-to_vehicle[1], -to_vehicle[0]) if d > FACE_TARGET_M else NAN
        if abs(down - s.position_m[2]) > ALT_ACCEPTANCE_M:      # the height first
            self._point = None
            return Setpoint((NAN, NAN, down), (0.0, 0.0, NAN), yaw_rad=yaw), limits
        point = self._filtered((target[0] + self._offset_dir[0] * dist, target[1] + self._offset_dir[1] * dist),
                               v, dt)
        # the point and the target's velocity as feed-forward, flown as given (direct_xy): the position
        # controller's trajectory would put its lag inside this loop around a moving point and swing
        return Setpoint((point[0], point[1], down), (v[0], v[1], NAN), yaw_rad=yaw, direct_xy=True), limits

    def _filtered(self, point: tuple[float, float], v: tuple[float, float, float], dt: float) -> tuple[float, float]:
        """``point`` through a first-order lag of POINT_FILTER_S, fed ``point + v POINT_FILTER_S`` (as
        PX4's target position filter fed its prediction): a fix's jump is smoothed, and a target at
        constant velocity is not lagged (the lag of a ramp is its slope times the time constant)."""
        f = self._point
        if f is None:
            self._point = point
            return point
        a = dt / (POINT_FILTER_S + dt)
        lead = (point[0] + v[0] * POINT_FILTER_S, point[1] + v[1] * POINT_FILTER_S)
        self._point = (f[0] + a * (lead[0] - f[0]), f[1] + a * (lead[1] - f[1]))
        return self._point

    def _turn(self, current: tuple[float, float], wanted: tuple[float, float], dt: float) -> tuple[float, float]:
        """``current`` turned towards ``wanted`` at most FLW_TGT_MAX_VEL / FLW_TGT_DST x ``dt``."""
        p = self.params.values
        step = p["FLW_TGT_MAX_VEL"] / p["FLW_TGT_DST"] * dt
        a = math.atan2(current[1], current[0])
        delta = math.remainder(math.atan2(wanted[1], wanted[0]) - a, 2 * math.pi)
        a += max(-step, min(step, delta))
        return math.cos(a), math.sin(a)
