"""Trajectory references: a point that moves towards a target with limited speed, acceleration
and jerk, open loop (pure). The position controller tracks it with its velocity and acceleration
as feed-forward (the role of PX4's trajectory generator; see fc_firmware.control.position).
"""
from __future__ import annotations

import math

Vec2 = tuple[float, float]
# The references' own gains: velocity follows its target with TRACK, near a position target the
# speed is APPROACH times the distance. Chosen (by simulation of the reference alone) so that it
# does not overshoot a target at any distance from 0.5 to 50 m by more than 3 cm under its jerk
# limit (tests/test_position_control.py): horizontally the low MPC_JERK_MAX keeps the tilt rate within what the attitude loop
# follows; vertically (no tilt involved) a higher jerk allows the faster gains.
TRACK_XY, APPROACH_XY = 1.5, 0.5          # 1/s
TRACK_Z, APPROACH_Z = 3.0, 1.0            # 1/s
JERK_Z_M_S3 = 8.0


def limit_norm(v: Vec2, limit: float) -> Vec2:
    n = math.hypot(v[0], v[1])
    return (v[0] * limit / n, v[1] * limit / n) if n > limit else v


class Trajectory:
    """A horizontal reference point that moves towards a position or velocity target with limited
    speed, acceleration and jerk (open loop: the vehicle's state only starts it)."""

    def __init__(self) -> None:
        self.kind = ""                           # "position" or "velocity": what it follows now
        self.p: Vec2 = (0.0, 0.0)
        self.v: Vec2 = (0.0, 0.0)
        self.a: Vec2 = (0.0, 0.0)

    def _start(self, kind: str, here: Vec2, velocity: Vec2) -> None:
        if self.kind != kind:
            if not self.kind:                    # from nothing: from where the vehicle is
                self.p, self.v, self.a = here, velocity, (0.0, 0.0)
            elif kind == "position":             # from a velocity: on from here at the same speed
                self.p = here
            self.kind = kind

    def _accelerate(self, v_des: Vec2, dt: float, a_max: float, j_max: float) -> None:
        """Towards ``v_des`` with gain TRACK_XY, acceleration and jerk limited (a well-damped second
        order: an infinite gain would chatter against the jerk limit)."""
        a_des = limit_norm((TRACK_XY * (v_des[0] - self.v[0]), TRACK_XY * (v_des[1] - self.v[1])), a_max)
        self.a = _slew(self.a, a_des, j_max * dt)
        self.v = (self.v[0] + self.a[0] * dt, self.v[1] + self.a[1] * dt)

    def to_position(self, target: Vec2, here: Vec2, velocity: Vec2, dt: float, v_max: float, a_max: float,
                    j_max: float) -> tuple[Vec2, Vec2, Vec2]:
        self._start("position", here, velocity)
        if dt <= 0.0:
            return self.p, self.v, self.a
        dx, dy = target[0] - self.p[0], target[1] - self.p[1]
        d = math.hypot(dx, dy)
        # approach: linear near the target, and never faster than a quarter of the acceleration
        # limit can brake within d (the rest is the margin the tracking gain and jerk limit need)
        speed = min(v_max, APPROACH_XY * d, math.sqrt(0.5 * a_max * d))
        v_des = (dx / d * speed, dy / d * speed) if d > 1e-9 else (0.0, 0.0)
        self._accelerate(v_des, dt, a_max, j_max)
        self.p = (self.p[0] + self.v[0] * dt, self.p[1] + self.v[1] * dt)
        return self.p, self.v, self.a

    def to_velocity(self, target: Vec2, velocity: Vec2, dt: float, a_max: float, j_max: float) -> tuple[Vec2, Vec2]:
        self._start("velocity", (0.0, 0.0), velocity)
        if dt > 0.0:
            self._accelerate(target, dt, a_max, j_max)
        return self.v, self.a


class VerticalTrajectory:
    """The vertical reference, as :class:`Trajectory` in one axis (NED: down positive): a position
    reference (:meth:`to_position`) or a velocity reference (:meth:`to_velocity`)."""

    def __init__(self) -> None:
        self.kind = ""                           # "position" or "velocity": what it follows now ("": nothing)
        self.z = self.v = self.a = 0.0

    def _start(self, kind: str, here: float, velocity: float) -> None:
        """A new kind of target: from where the vehicle is, at its speed; from another kind with the
        reference's acceleration (as PX4's flight tasks start from the last setpoint's), from
        nothing unaccelerated."""
        if self.kind != kind:
            self.a = self.a if self.kind else 0.0
            self.kind, self.z, self.v = kind, here, velocity

    def _accelerate(self, v_des: float, dt: float, a_up: float, a_down: float, j_max: float) -> None:
        """Towards ``v_des`` with gain TRACK_Z, the acceleration within [-a_up, a_down] and slewed at j_max."""
        a_des = min(max(TRACK_Z * (v_des - self.v), -a_up), a_down)
        self.a += min(max(a_des - self.a, -j_max * dt), j_max * dt)
        self.v += self.a * dt

    def to_position(self, target: float, here: float, velocity: float, dt: float, up_m_s: float, down_m_s: float,
                    a_max: float, j_max: float) -> tuple[float, float, float]:
        self._start("position", here, velocity)
        if dt > 0.0:
            d = target - self.z
            speed = min(APPROACH_Z * abs(d), math.sqrt(a_max * abs(d)), down_m_s if d > 0 else up_m_s)
            self._accelerate(math.copysign(speed, d), dt, a_max, a_max, j_max)
            self.z += self.v * dt
        return self.z, self.v, self.a

    def to_velocity(self, target: float, velocity: float, dt: float, a_up: float, a_down: float,
                    j_max: float) -> tuple[float, float]:
        """The velocity reference towards ``target`` (down positive), its acceleration bounded by
        ``a_up`` upwards and ``a_down`` downwards (PX4's MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX) and its
        jerk by ``j_max``; started at the vehicle's ``velocity``. Returns (velocity, acceleration)."""
        self._start("velocity", 0.0, velocity)
        if dt > 0.0:
            self._accelerate(target, dt, a_up, a_down, j_max)
        return self.v, self.a


def _slew(last: tuple[float, float], target: tuple[float, float], step: float) -> tuple[float, float]:
    """``target``, moved at most ``step`` (vector length) from ``last``."""
    dx, dy = target[0] - last[0], target[1] - last[1]
    d = math.hypot(dx, dy)
    if d <= step:
        return target
    k = step / d
    return last[0] + dx * k, last[1] + dy * k


