"""Position and velocity control: the PX4-style cascade around the paper's attitude loop (pure).

    position error --P--> velocity setpoint (limited) --PID--> acceleration setpoint (limited)
      --> tilt references (roll, pitch about the vehicle's heading) and collective thrust u1 [N]

As PX4's ``PositionControl``: four verbs (set the state, set the setpoint, :meth:`update`, read
the attitude setpoint), and a setpoint component left NaN is not controlled, so one controller
serves position, velocity and acceleration setpoints and any mix (e.g. hold x, y and command
a climb rate). The horizontal components come in pairs, as in PX4's
``PositionControl::_inputValid``: x and y of the position, of the velocity and of the
acceleration are each both set or both NaN (the trajectory smoothing below runs only on a whole
pair); the offboard intake (:mod:`fc_firmware.setpoints.position_targets`) refuses a half pair, and the
navigator's and the stick tasks' setpoints are whole pairs.

Acceleration to attitude (NED, z down; thrust along the body's -z axis, ZYX Euler angles):
with a = (a_x, a_y, a_z) and yaw psi, the heading-frame components are
a_f = cos psi a_x + sin psi a_y and a_r = -sin psi a_x + cos psi a_y, and

    theta = atan(-a_f / (g - a_z)),   phi = atan(a_r cos theta / (g - a_z)),
    u1 = m (g - a_z) / (cos phi cos theta)

(the rigid-body translation of eq. 12 solved for the attitude). The horizontal acceleration is
limited so that the tilt stays within MPC_TILTMAX_AIR, and u1 within [HGT_U1_MIN, HGT_U1_MAX].

Smoothness (the role of PX4's trajectory generator): a horizontal position or velocity setpoint
is not flown directly but through :class:`Trajectory`, a reference point that moves towards it
with speed, acceleration (MPC_ACC_HOR) and jerk (MPC_JERK_MAX) limits; the controller tracks the
reference point with its velocity and acceleration as feed-forward. So the tilt references are
ramps the paper's attitude loop (settling ~0.6 s) follows closely, its supervisor's
tracking-error limit is not a bound on how hard the vehicle manoeuvres, and since the reference
runs open loop, its limits add no lag inside the feedback loop (a task that closes its own loop
around a moving point, follow-target, marks its setpoint ``direct_xy``: flown as given horizontally,
as PX4's follow-target task feeds PositionControl directly). Vertically, a position target goes
through :class:`VerticalTrajectory` the same way, and a climb or descent rate (LAND, the sticks,
offboard velocity) through its velocity reference: a ramp whose acceleration stays within
MPC_ACC_UP_MAX upwards and MPC_ACC_DOWN_MAX downwards (jerk-limited), as PX4's velocity smoothing,
so LAND's start lowers the thrust to no less than m (g - MPC_ACC_DOWN_MAX) instead of stepping it.

Anti-windup. Horizontal: tracking anti-windup (Astrom & Hagglund, *Advanced PID Control*,
sec. 3.5, as PX4's ``PositionControl::_velocityControl``): the integrator is fed the velocity
error less the part of the acceleration the limit removed, (a_unlimited - a_limited) / K_p.
Vertical: conditional integration: the integrator holds while the thrust is saturated in the
direction the error would push it.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from fc_firmware.control.trajectory import JERK_Z_M_S3, Trajectory, VerticalTrajectory, limit_norm
from fc_firmware.parameters.params import Param, ParamGroup, ParamTable
from simlink.gravity import GRAVITY_M_S2

PARAMS = ParamGroup("MPC", [
    Param("MPC_XY_P", 0.95, 0.0, 2.0, "1/s", "horizontal position error to velocity gain"),
    Param("MPC_XY_VEL_P_ACC", 1.8, 0.1, 5.0, "1/s", "horizontal velocity error to acceleration gain"),
    Param("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "1/s^2", "horizontal velocity integral gain"),
    Param("MPC_XY_VEL_D_ACC", 0.2, 0.0, 2.0, "", "horizontal velocity derivative gain (on the measurement)"),
    Param("MPC_Z_P", 1.0, 0.0, 1.5, "1/s", "vertical position error to velocity gain"),
    Param("MPC_Z_VEL_P_ACC", 4.0, 0.5, 15.0, "1/s", "vertical velocity error to acceleration gain"),
    Param("MPC_Z_VEL_I_ACC", 2.0, 0.0, 10.0, "1/s^2", "vertical velocity integral gain"),
    Param("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "", "vertical velocity derivative gain (on the measurement)"),
    Param("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "m/s", "largest horizontal speed any mode commands"),
    Param("MPC_XY_CRUISE", 5.0, 0.5, 20.0, "m/s", "horizontal speed of auto modes (take-off, goto, RTL)"),
    Param("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s", "largest climb rate"),
    Param("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s", "largest descent rate"),
    Param("MPC_ACC_HOR_MAX", 5.0, 2.0, 15.0, "m/s^2", "largest horizontal acceleration"),
    Param("MPC_ACC_HOR", 2.0, 0.5, 15.0, "m/s^2", "how fast the horizontal velocity setpoint may change"),
    Param("MPC_JERK_MAX", 2.0, 0.5, 80.0, "m/s^3", "how fast the horizontal acceleration may change: keeps "
          "the tilt references a ramp the attitude loop can follow"),
    Param("MPC_ACC_UP_MAX", 2.0, 0.5, 15.0, "m/s^2", "how fast a vertical position reference may accelerate; "
          "the upward bound of a vertical velocity reference"),
    Param("MPC_ACC_DOWN_MAX", 3.0, 2.0, 15.0, "m/s^2", "the downward acceleration bound of a vertical velocity "
          "reference (LAND's start: thrust >= m (g - MPC_ACC_DOWN_MAX))"),
    Param("MPC_TILTMAX_AIR", 35.0, 10.0, 80.0, "deg", "largest tilt the position loops command"),
    Param("MPC_YAW_P", 1.0, 0.0, 5.0, "1/s", "yaw angle error to yaw-rate gain (as MC_YAW_P)"),
    Param("MPC_YAWRAUTO_MAX", 45.0, 5.0, 360.0, "deg/s", "largest yaw rate the yaw angle loop commands"),
])

NAN = math.nan


class Setpoint(NamedTuple):
    """Trajectory setpoint in local NED; NaN components are not controlled (PX4's convention)."""

    position_m: tuple[float, float, float] = (NAN, NAN, NAN)
    velocity_m_s: tuple[float, float, float] = (NAN, NAN, NAN)      # feed-forward when position is set
    acceleration_m_s2: tuple[float, float, float] = (NAN, NAN, NAN)  # feed-forward
    yaw_rad: float = NAN
    yaw_rate_rad_s: float = NAN                                       # feed-forward when yaw is set
    # the horizontal position and velocity flown as given, not through the trajectory: a task that
    # closes its own loop on a moving point (follow-target) must not have the trajectory's lag inside it
    direct_xy: bool = False


class State(NamedTuple):
    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]
    yaw_rad: float


class AttitudeSetpoint(NamedTuple):
    roll_rad: float
    pitch_rad: float
    yaw_rate_rad_s: float
    thrust_n: float
    velocity_sp_m_s: tuple[float, float, float]      # the velocity setpoint used (for the log)


class Limits(NamedTuple):
    """Speed limits of the current mode (auto modes fly slower than the controller's maximum)."""

    xy_m_s: float
    up_m_s: float
    down_m_s: float


def wrap_pi(angle_rad: float) -> float:
    """``angle_rad`` in [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


class PositionController:
    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self._dt = 0.0
        self.reset()

    def reset(self) -> None:
        """Integrators, derivative memory and the slew-limited setpoints to zero (on the ground)."""
        self.integral_xy = [0.0, 0.0]          # [m/s^2]
        self.integral_z = 0.0
        self._last_velocity: tuple[float, float, float] | None = None
        self.trajectory = Trajectory()
        self.vertical = VerticalTrajectory()

    def release(self) -> None:
        """Another loop flies now (the paper's height loop): when the position loops take over again,
        their references start from the vehicle's state, not from where they were left, and the
        velocity derivative from the first new sample (no kick). The integrators keep their trim."""
        self.trajectory.kind = self.vertical.kind = ""
        self._last_velocity = None

    def limits(self) -> Limits:
        p = self.params.values
        return Limits(p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"])

    def update(self, state: State, sp: Setpoint, dt_s: float, limits: Limits | None = None,
               tilt_rad: tuple[float, float] | None = None) -> AttitudeSetpoint:
        """One iteration: the attitude and thrust that fly ``sp`` from ``state``.

        ``tilt_rad`` (roll, pitch) given: the tilt is the operator's (ALTCTL) and only the
        vertical channel is controlled, its thrust compensating that tilt."""
        p = self.params.values
        lim = limits or self.limits()
        lim = Limits(min(lim.xy_m_s, p["MPC_XY_VEL_MAX"]), min(lim.up_m_s, p["MPC_Z_VEL_MAX_UP"]),
                     min(lim.down_m_s, p["MPC_Z_VEL_MAX_DN"]))
        self._dt = dt_s
        sp = self._smoothed(state, sp, lim, dt_s)
        vel_sp = self._velocity_setpoint(state, sp, lim)
        a0, a1, a2 = sp.acceleration_m_s2
        acc_ff = (a0 if a0 == a0 else 0.0, a1 if a1 == a1 else 0.0, a2 if a2 == a2 else 0.0)   # NaN -> 0
        v, last = state.velocity_m_s, self._last_velocity
        d_vel = ((0.0, 0.0, 0.0) if last is None or dt_s <= 0.0 else
                 ((v[0] - last[0]) / dt_s, (v[1] - last[1]) / dt_s, (v[2] - last[2]) / dt_s))
        self._last_velocity = v
        az_unlimited = self._vertical_acceleration(state, vel_sp, acc_ff, d_vel)
        if tilt_rad is None:
            ax, ay = self._horizontal(state, vel_sp, acc_ff, d_vel, dt_s)
            roll, pitch, thrust, saturated = self._attitude(ax, ay, az_unlimited, state.yaw_rad)
        else:
            roll, pitch = tilt_rad
            thrust, saturated = self._thrust(max(GRAVITY_M_S2 - az_unlimited, 0.1 * GRAVITY_M_S2), roll, pitch)
        self._integrate_z(state, vel_sp, dt_s, saturated)
        return AttitudeSetpoint(roll, pitch, self._yaw_rate(state, sp), thrust, vel_sp)

    # -- position -> velocity ------------------------------------------------------------------
    def _velocity_setpoint(self, s: State, sp: Setpoint, lim: Limits) -> tuple[float, float, float]:
        p = self.params.values
        ff = sp.velocity_m_s
        pos = sp.position_m
        v = [NAN, NAN, NAN]        # NaN: the channel's velocity is not controlled (acceleration only)
        for i, gain in ((0, p["MPC_XY_P"]), (1, p["MPC_XY_P"]), (2, p["MPC_Z_P"])):
            if math.isfinite(pos[i]):
                v[i] = gain * (pos[i] - s.position_m[i]) + (ff[i] if math.isfinite(ff[i]) else 0.0)
            elif math.isfinite(ff[i]):
                v[i] = ff[i]
            elif not math.isfinite(sp.acceleration_m_s2[i]):
                v[i] = 0.0         # nothing commanded at all: hold still
        if math.isfinite(v[0]) and math.isfinite(v[1]):
            speed = math.hypot(v[0], v[1])
            if speed > lim.xy_m_s:
                k = lim.xy_m_s / speed
                v[0], v[1] = v[0] * k, v[1] * k

        if math.isfinite(v[2]):
            v[2] = min(max(v[2], -lim.up_m_s), lim.down_m_s)
        return (v[0], v[1], v[2])

    # -- velocity -> acceleration --------------------------------------------------------------
    def _horizontal(self, s: State, vel_sp, acc_ff, d_vel, dt_s: float) -> tuple[float, float]:
        p = self.params.values
        kp, ki, kd = p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_D_ACC"]
        if not (math.isfinite(vel_sp[0]) and math.isfinite(vel_sp[1])):
            return self._limit_xy(acc_ff[0], acc_ff[1])          # acceleration only: no velocity loop
        err = (vel_sp[0] - s.velocity_m_s[0], vel_sp[1] - s.velocity_m_s[1])
        a = [kp * err[i] + self.integral_xy[i] - kd * d_vel[i] + acc_ff[i] for i in (0, 1)]
        a_lim = list(self._limit_xy(a[0], a[1]))
        for i in (0, 1):        # tracking anti-windup: feed back what the limit took away
            self.integral_xy[i] += ki * (err[i] - (a[i] - a_lim[i]) / kp) * dt_s
        return a_lim[0], a_lim[1]

    def _limit_xy(self, ax: float, ay: float) -> tuple[float, float]:
        norm = math.hypot(ax, ay)
        a_max = self.params["MPC_ACC_HOR_MAX"]
        k = a_max / norm if norm > a_max else 1.0
        return ax * k, ay * k

    def _smoothed(self, s: State, sp: Setpoint, lim: Limits, dt_s: float) -> Setpoint:
        """``sp`` with its horizontal position or velocity replaced by the trajectory's reference."""
        p, t = self.params.values, self.trajectory
        (x, y, z), (vx, vy, vz), (ax, ay, az) = sp.position_m, sp.velocity_m_s, sp.acceleration_m_s2
        if math.isfinite(z):
            z, vz, az = self.vertical.to_position(z, s.position_m[2], s.velocity_m_s[2], dt_s,
                                                  lim.up_m_s, lim.down_m_s, p["MPC_ACC_UP_MAX"], JERK_Z_M_S3)
        elif math.isfinite(vz) and not math.isfinite(az):
            # a climb or descent rate (LAND, the sticks, offboard velocity): a ramp, as PX4's velocity
            # smoothing, so a descent never starts with a thrust step below m (g - MPC_ACC_DOWN_MAX)
            vz, az = self.vertical.to_velocity(min(max(vz, -lim.up_m_s), lim.down_m_s), s.velocity_m_s[2], dt_s,
                                               p["MPC_ACC_UP_MAX"], p["MPC_ACC_DOWN_MAX"], JERK_Z_M_S3)
        else:
            self.vertical.kind = ""
        a_max, j_max = p["MPC_ACC_HOR"], p["MPC_JERK_MAX"]
        if sp.direct_xy:
            t.kind = ""                          # a later smoothed setpoint starts from the vehicle
        elif math.isfinite(x) and math.isfinite(y):
            (x, y), (vx, vy), (ax, ay) = t.to_position((x, y), (s.position_m[0], s.position_m[1]),
                                                       (s.velocity_m_s[0], s.velocity_m_s[1]),
                                                       dt_s, lim.xy_m_s, a_max, j_max)
        elif math.isfinite(vx) and math.isfinite(vy):
            (vx, vy), (ax, ay) = t.to_velocity(limit_norm((vx, vy), lim.xy_m_s),
                                               (s.velocity_m_s[0], s.velocity_m_s[1]), dt_s, a_max, j_max)
        else:
            t.kind = ""
        return Setpoint((x, y, z), (vx, vy, vz), (ax, ay, az), sp.yaw_rad, sp.yaw_rate_rad_s, sp.direct_xy)


    def _vertical_acceleration(self, s: State, vel_sp, acc_ff, d_vel) -> float:
        p = self.params.values
        if not math.isfinite(vel_sp[2]):
            return acc_ff[2]
        err = vel_sp[2] - s.velocity_m_s[2]
        return p["MPC_Z_VEL_P_ACC"] * err + self.integral_z - p["MPC_Z_VEL_D_ACC"] * d_vel[2] + acc_ff[2]

    def _integrate_z(self, s: State, vel_sp, dt_s: float, saturated: int) -> None:
        """Conditional integration: hold while the thrust is saturated in the error's direction."""
        err = vel_sp[2] - s.velocity_m_s[2]          # > 0: needs to go down, i.e. less thrust
        if not math.isfinite(err) or (saturated > 0 and err < 0.0) or (saturated < 0 and err > 0.0):
            return
        self.integral_z += self.params["MPC_Z_VEL_I_ACC"] * err * dt_s

    # -- acceleration -> attitude and thrust ---------------------------------------------------
    def _attitude(self, ax: float, ay: float, az: float, yaw: float) -> tuple[float, float, float, int]:
        p = self.params.values
        lift = GRAVITY_M_S2 - az                     # specific force the rotors must give, vertical part
        lift = max(lift, 0.1 * GRAVITY_M_S2)         # never command thrust downwards (a rotor cannot)
        tilt_max = math.radians(p["MPC_TILTMAX_AIR"])
        horizontal = math.hypot(ax, ay)
        if horizontal > lift * math.tan(tilt_max):   # keep the tilt limit: give way horizontally
            k = lift * math.tan(tilt_max) / horizontal
            ax, ay = ax * k, ay * k
        c, s_ = math.cos(yaw), math.sin(yaw)
        a_fwd, a_right = c * ax + s_ * ay, -s_ * ax + c * ay
        pitch = math.atan(-a_fwd / lift)
        roll = math.atan(a_right * math.cos(pitch) / lift)
        thrust, saturated = self._thrust(lift, roll, pitch)
        return roll, pitch, thrust, saturated

    def _thrust(self, lift_m_s2: float, roll: float, pitch: float) -> tuple[float, int]:
        """u1 [N] giving the vertical specific force ``lift_m_s2`` at this tilt, limited; and the
        side it saturated on (+1 upper, -1 lower, 0 none)."""
        p = self.params.values
        thrust = p["VEH_MASS"] * lift_m_s2 / max(math.cos(roll) * math.cos(pitch), 0.1)
        lo, hi = p["HGT_U1_MIN"], p["HGT_U1_MAX"]
        saturated = 1 if thrust >= hi else -1 if thrust <= lo else 0
        return min(max(thrust, lo), hi), saturated

    def _yaw_rate(self, s: State, sp: Setpoint) -> float:
        p = self.params.values
        ff = sp.yaw_rate_rad_s if math.isfinite(sp.yaw_rate_rad_s) else 0.0
        if not math.isfinite(sp.yaw_rad):
            return ff
        rate = p["MPC_YAW_P"] * wrap_pi(sp.yaw_rad - s.yaw_rad) + ff
        r_max = math.radians(p["MPC_YAWRAUTO_MAX"])
        return min(max(rate, -r_max), r_max)
