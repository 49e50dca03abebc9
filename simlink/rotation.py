"""Attitude conversions of the paper, Sec. II (pure functions, plain floats).

Z-Y-X Euler angles (psi, theta, phi), eq. (1); quaternion q = (q0, q1, q2, q3)
with q0 the scalar part. This is the one implementation both processes use:
the firmware to turn the measured quaternion into the controlled angles, the
plant to set an initial attitude.
"""
from __future__ import annotations

import math


def quat_to_euler(q0: float, q1: float, q2: float, q3: float) -> tuple[float, float, float]:
    """Euler angles (phi, theta, psi) [rad] of a unit quaternion, eq. (13).

    The arcsin argument is clipped to [-1, 1] so rounding gives +-pi/2, not NaN.
    At theta = +-90 deg (gimbal lock) only phi -+ psi is defined and both atan2
    arguments of (13) vanish; there psi = 0 and phi comes from the elements
    R12, R22 of eq. (9) that stay well conditioned.
    """
    s = 2.0 * (q1 * q3 - q0 * q2)
    if abs(s) >= 1.0 - 1e-15:
        r12 = 2.0 * (q1 * q2 - q0 * q3)
        r22 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
        theta = -math.copysign(0.5 * math.pi, s)
        return (math.atan2(r12, r22) if theta > 0 else math.atan2(-r12, r22)), theta, 0.0
    phi = math.atan2(2.0 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)
    theta = -math.asin(s)
    psi = math.atan2(2.0 * (q1 * q2 + q0 * q3), q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3)
    return phi, theta, psi


def euler_to_quat(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """Unit quaternion of Z-Y-X Euler angles [rad], eq. (14)."""
    cf, sf = math.cos(phi / 2), math.sin(phi / 2)
    ct, st = math.cos(theta / 2), math.sin(theta / 2)
    cp, sp = math.cos(psi / 2), math.sin(psi / 2)
    return (cf * ct * cp + sf * st * sp,
            sf * ct * cp - cf * st * sp,
            cf * st * cp + sf * ct * sp,
            cf * ct * sp - sf * st * cp)


def euler_rates(phi: float, theta: float, wx: float, wy: float, wz: float) -> tuple[float, float, float]:
    """Euler angle rates (phi_dot, theta_dot, psi_dot) [rad/s] from body rates, eq. (6).

    Singular at theta = +-90 deg (gimbal lock); cos(theta) is kept away from
    zero so the controllers receive large but finite rates there.
    """
    sf, cf = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    if abs(ct) < 1e-6:
        ct = math.copysign(1e-6, ct)
    tt = math.sin(theta) / ct
    return (wx + (wy * sf + wz * cf) * tt,
            wy * cf - wz * sf,
            (wy * sf + wz * cf) / ct)


def rotation_matrix(q0: float, q1: float, q2: float, q3: float) -> tuple[tuple[float, float, float], ...]:
    """Body-to-inertial rotation matrix I_R_B of a unit quaternion, eq. (9)."""
    return ((q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)),
            (2 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 - q0 * q1)),
            (2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3))
