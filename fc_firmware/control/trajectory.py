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
    """The vertical position reference, as :class:`Trajectory` in one axis (NED: down positive)."""

    def __init__(self) -> None:
        self.active = False
        self.z = self.v = self.a = 0.0

    def to_position(self, target: float, here: float, velocity: float, dt: float, up_m_s: float, down_m_s: float,
                    a_max: float, j_max: float) -> tuple[float, float, float]:
        if not self.active:
            self.active, self.z, self.v, self.a = True, here, velocity, 0.0
        if dt > 0.0:
            d = target - self.z
            speed = min(APPROACH_Z * abs(d), math.sqrt(a_max * abs(d)), down_m_s if d > 0 else up_m_s)
            v_des = math.copysign(speed, d)
            a_des = min(max(TRACK_Z * (v_des - self.v), -a_max), a_max)
            self.a += min(max(a_des - self.a, -j_max * dt), j_max * dt)
            self.v += self.a * dt
            self.z += self.v * dt
        return self.z, self.v, self.a


def _slew(last: tuple[float, float], target: tuple[float, float], step: float) -> tuple[float, float]:
    """``target``, moved at most ``step`` (vector length) from ``last``."""
    dx, dy = target[0] - last[0], target[1] - last[1]
    d = math.hypot(dx, dy)
    if d <= step:
        return target
    k = step / d
    return last[0] + dx * k, last[1] + dy * k


