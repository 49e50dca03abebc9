"""Orbit: circle a centre at a radius and a tangential speed (pure, as PX4's FlightTaskOrbit).

:func:`plan` turns MAV_CMD_DO_ORBIT's parameters into an :class:`OrbitPlan` or the reason it is
refused, the way PX4's ``applyCommandParameters`` reads them: param1 the radius (its sign with
param2's gives the direction: positive clockwise seen from above), param2 the tangential speed,
param3 the yaw behaviour (``ORBIT_YAW_BEHAVIOUR_*``), param5-7 the centre and altitude; NaN keeps
the current orbit's value, or (not orbiting yet) the vehicle's position and altitude, radius
1 m and speed 1 m/s (PX4's defaults on activation). The radius is clipped to [1 m,
MC_ORBIT_RAD_MAX]; a speed beyond MPC_XY_VEL_MAX, or whose centripetal acceleration v²/r reaches
MPC_ACC_HOR, is refused (PX4's ``setVelocity`` fails then).

:class:`Orbit` flies the plan: first a straight approach to the nearest point of the circle at
MPC_XY_CRUISE (PX4's circle approach line), then the circle: the tangential velocity, a radial
velocity correction proportional to the radius error (1/s), the centripetal acceleration v²/r as
feed-forward, the yaw by the plan's behaviour.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from fc_firmware.control.position import Limits, Setpoint, State
from fc_firmware.parameters.params import Param, ParamGroup, ParamTable

PARAMS = ParamGroup("MC_ORBIT", [
    Param("MC_ORBIT_RAD_MAX", 1000.0, 1.0, 10000.0, "m", "largest orbit radius (a larger one is clipped)"),
])

NAN = math.nan
RADIUS_MIN_M = 1.0              # PX4's smallest orbit radius (and the radius when none is given)
DEFAULT_SPEED_M_S = 1.0         # PX4's tangential speed when none is given
APPROACH_DONE_M = 0.5           # the approach ends within this of its point on the circle
# ORBIT_YAW_BEHAVIOUR
YAW_TO_CENTRE, YAW_INITIAL, YAW_UNCONTROLLED, YAW_TANGENT, YAW_RC, YAW_UNCHANGED = 0, 1, 2, 3, 4, 5


class OrbitPlan(NamedTuple):
    centre_ne_m: tuple[float, float]
    down_m: float
    radius_m: float
    speed_m_s: float            # signed: positive clockwise seen from above
    yaw_behaviour: int
    initial_yaw_rad: float      # the heading when commanded (YAW_INITIAL)


def plan(params: ParamTable, s: State, radius: float, speed: float, yaw_behaviour: float,
         centre_ne_m: tuple[float, float] | None, down_m: float, current: OrbitPlan | None) -> OrbitPlan | str:
    """The orbit MAV_CMD_DO_ORBIT asks for, or why it is refused. ``centre_ne_m`` None and ``down_m``
    NaN: keep (the current orbit's, else the vehicle's)."""
    p = params.values
    clockwise = current is None or current.speed_m_s > 0.0
    r = current.radius_m if current else RADIUS_MIN_M
    v = abs(current.speed_m_s) if current else DEFAULT_SPEED_M_S
    if math.isfinite(radius):
        if radius == 0.0:
            return "orbit: radius 0"
        clockwise, r = radius > 0.0, min(max(abs(radius), RADIUS_MIN_M), p["MC_ORBIT_RAD_MAX"])
    if math.isfinite(speed):
        v = speed
    v = v if clockwise else -v
    if abs(v) > p["MPC_XY_VEL_MAX"]:
        return f"orbit: speed {abs(v):.1f} m/s beyond MPC_XY_VEL_MAX {p['MPC_XY_VEL_MAX']:g}"
    if v * v >= p["MPC_ACC_HOR"] * r:
        return (f"orbit: {abs(v):.1f} m/s on {r:.1f} m needs {v * v / r:.1f} m/s^2, MPC_ACC_HOR is "
                f"{p['MPC_ACC_HOR']:g}")
    yaw = current.yaw_behaviour if current else YAW_TO_CENTRE
    if math.isfinite(yaw_behaviour) and yaw_behaviour != YAW_UNCHANGED:
        if yaw_behaviour not in (YAW_TO_CENTRE, YAW_INITIAL, YAW_UNCONTROLLED, YAW_TANGENT, YAW_RC):
            return f"orbit: yaw behaviour {yaw_behaviour:g} not 0..5"
        yaw = int(yaw_behaviour)
    here = current.centre_ne_m if current else (s.position_m[0], s.position_m[1])
    centre = here if centre_ne_m is None else centre_ne_m
    down = down_m if math.isfinite(down_m) else (current.down_m if current else s.position_m[2])
    return OrbitPlan(centre, down, r, v, yaw, s.yaw_rad)


def circle_points(o: OrbitPlan, n: int = 36) -> list[tuple[float, float, float]]:
    """``n`` points of the circle (NED), for the geofence's check of the whole orbit."""
    (cn, ce), r = o.centre_ne_m, o.radius_m
    return [(cn + r * math.cos(a), ce + r * math.sin(a), o.down_m) for a in (2 * math.pi * k / n for k in range(n))]


class Orbit:
    """Flies one :class:`OrbitPlan`; a new plan (a new command while orbiting) approaches again."""

    def __init__(self, o: OrbitPlan, s: State) -> None:
        self.plan = o
        self.approaching = True
        self._approach_to = self._nearest_on_circle(s)

    def _nearest_on_circle(self, s: State) -> tuple[float, float]:
        (cn, ce), r = self.plan.centre_ne_m, self.plan.radius_m
        dn, de = s.position_m[0] - cn, s.position_m[1] - ce
        d = math.hypot(dn, de)
        if d < 1e-6:                               # at the centre: out along the heading
            dn, de, d = math.cos(s.yaw_rad), math.sin(s.yaw_rad), 1.0
        return cn + dn / d * r, ce + de / d * r

    def update(self, s: State, cruise: Limits) -> tuple[Setpoint, Limits]:
        o = self.plan
        (cn, ce), r, v = o.centre_ne_m, o.radius_m, o.speed_m_s
        dn, de = s.position_m[0] - cn, s.position_m[1] - ce
        if self.approaching:
            an, ae = self._approach_to
            if math.hypot(an - s.position_m[0], ae - s.position_m[1]) > APPROACH_DONE_M:
                yaw = math.atan2(ae - s.position_m[1], an - s.position_m[0])
                return Setpoint((an, ae, o.down_m), yaw_rad=yaw), cruise
            self.approaching = False
        d = math.hypot(dn, de)
        un, ue = (dn / d, de / d) if d > 1e-6 else (1.0, 0.0)
        radial = r - d                             # m -> m/s at 1/s, as PX4
        vel = (-ue * v + un * radial, un * v + ue * radial, NAN)
        acc = (-un * v * v / r, -ue * v * v / r, NAN)
        yaw, yaw_rate = self._yaw(un, ue)
        limits = cruise._replace(xy_m_s=max(cruise.xy_m_s, abs(v) + 1.0))
        return Setpoint((NAN, NAN, o.down_m), vel, acc, yaw, yaw_rate), limits

    def _yaw(self, un: float, ue: float) -> tuple[float, float]:
        o = self.plan
        rate = o.speed_m_s / o.radius_m
        if o.yaw_behaviour == YAW_INITIAL:
            return o.initial_yaw_rad, NAN
        if o.yaw_behaviour in (YAW_UNCONTROLLED, YAW_RC):
            return NAN, NAN
        if o.yaw_behaviour == YAW_TANGENT:
            sign = 1.0 if o.speed_m_s > 0 else -1.0
            return math.atan2(sign * un, -sign * ue), rate
        return math.atan2(-ue, -un), rate             # YAW_TO_CENTRE
