"""Quaternion rigid-body model of the quadrotor, eq. (12) with the errata (pure, plain floats).

State x (13): (vx, vy, vz, q0, q1, q2, q3, wx, wy, wz, x, y, z), NED inertial frame
with z down (errata 3, 4), body rates in the body frame.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

#: indices into the 13-state vector
VX, VY, VZ, Q0, Q1, Q2, Q3, WX, WY, WZ, PX, PY, PZ = range(13)
STATE_SIZE = 13


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters, defaults from the paper's Table I (units per errata 6)."""

    mass_kg: float = 0.58
    arm_length_m: float = 0.25
    jx_kg_m2: float = 0.01
    jy_kg_m2: float = 0.01
    jz_kg_m2: float = 0.02
    jr_kg_m2: float = 3.8e-5
    drag_d_nms2: float = 2.82e-7
    thrust_b_ns2: float = 1.55e-5
    gravity_m_s2: float = 9.81
    omega_max_rad_s: float = 600.0

    def with_inertia(self, jx: float | None = None, jy: float | None = None, jz: float | None = None) -> "PlantParams":
        return replace(self, jx_kg_m2=self.jx_kg_m2 if jx is None else jx,
                       jy_kg_m2=self.jy_kg_m2 if jy is None else jy,
                       jz_kg_m2=self.jz_kg_m2 if jz is None else jz)


def virtual_inputs(omega: Sequence[float], p: PlantParams,
                   thrust_scale: Sequence[float] = (1.0, 1.0, 1.0, 1.0)) -> tuple[float, float, float, float, float]:
    """(u1, u2, u3, u4, g(u)) of rotor speeds [rad/s], eq. (7) and g(u) = w1 - w2 + w3 - w4.

    ``thrust_scale`` multiplies each rotor's omega^2 (a weak motor, e.g. 0.7);
    its effective speed, used in g(u), is omega * sqrt(scale).
    """
    b, d = p.thrust_b_ns2, p.drag_d_nms2
    w1, w2, w3, w4 = (w * w * k for w, k in zip(omega, thrust_scale))
    g_u = sum(s * (wsq ** 0.5) for s, wsq in zip((1.0, -1.0, 1.0, -1.0), (w1, w2, w3, w4)))
    return b * (w1 + w2 + w3 + w4), b * (w2 - w4), b * (w1 - w3), d * (w1 - w2 + w3 - w4), g_u


def derivative(x: Sequence[float], u: Sequence[float], p: PlantParams,
               torque_ext_nm: Sequence[float] = (0.0, 0.0, 0.0)) -> list[float]:
    """dx/dt of eq. (12) (errata 1-3) for virtual inputs u = (u1, u2, u3, u4, g(u)).

    ``torque_ext_nm`` is an external body-frame torque (disturbance), added to eq. (3)'s M.
    """
    vx, vy, vz, q0, q1, q2, q3, wx, wy, wz = x[:10]
    u1, u2, u3, u4, g_u = u
    jx, jy, jz, jr, L = p.jx_kg_m2, p.jy_kg_m2, p.jz_kg_m2, p.jr_kg_m2, p.arm_length_m
    tx, ty, tz = torque_ext_nm
    a = u1 / p.mass_kg
    return [
        -(2.0 * q1 * q3 + 2.0 * q0 * q2) * a,
        -(2.0 * q2 * q3 - 2.0 * q0 * q1) * a,
        p.gravity_m_s2 - (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) * a,
        0.5 * (-q1 * wx - q2 * wy - q3 * wz),
        0.5 * (q0 * wx - q3 * wy + q2 * wz),
        0.5 * (q3 * wx + q0 * wy - q1 * wz),
        0.5 * (-q2 * wx + q1 * wy + q0 * wz),
        wy * wz * (jy - jz) / jx - (jr / jx) * wy * g_u + (L * u2 + tx) / jx,   # errata 2
        wx * wz * (jz - jx) / jy + (jr / jy) * wx * g_u + (L * u3 + ty) / jy,   # errata 2
        wx * wy * (jx - jy) / jz + (u4 + tz) / jz,
        vx, vy, vz,
    ]
