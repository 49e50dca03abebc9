"""Quaternion rigid-body model of the quadrotor, eq. (12) with the errata (pure, plain floats).

State x (13): (vx, vy, vz, q0, q1, q2, q3, wx, wy, wz, x, y, z), NED inertial frame
with z down (errata 3, 4), body rates in the body frame.

The rotor geometry comes from an airframe (:mod:`simlink.airframe`) as per-rotor coefficients of
eq. (7): u1 = b sum(omega_i^2), u2 = b sum(-y_i/L omega_i^2), u3 = b sum(x_i/L omega_i^2),
u4 = d sum(spin_i omega_i^2), g(u) = sum(gyro_i omega_i). Terms with a zero coefficient are left
out, so the paper's '+' gives exactly eq. (7)'s sums (u2 = b (w2 - w4), ...), bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

from simlink.airframe import Airframe
from simlink.rotor_rows import row_sum as _row, terms as _terms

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
    motor_tau_s: float = 0.0        # first-order rotor-speed lag (0: the rotors follow the command at once)
    # eq. (7)'s rows as (rotor index, coefficient) over the nonzero coefficients, PX4 motor order;
    # the paper's '+' by default (simlink.airframe.PAPER_PLUS)
    roll_terms: tuple[tuple[int, float], ...] = ((1, 1.0), (3, -1.0))     # -y_i / L
    pitch_terms: tuple[tuple[int, float], ...] = ((0, 1.0), (2, -1.0))    # x_i / L
    yaw_terms: tuple[tuple[int, float], ...] = ((0, 1.0), (1, -1.0), (2, 1.0), (3, -1.0))   # spin_i (+1: CCW)
    gyro: tuple[float, ...] = (1.0, -1.0, 1.0, -1.0)          # g(u) coefficients (Airframe.gyro_signs)

    @classmethod
    def from_airframe(cls, af: Airframe) -> "PlantParams":
        """The plant of airframe ``af`` (L = its lever; the rotor positions relative to it)."""
        L = af.lever_m
        return cls(mass_kg=af.mass_kg, arm_length_m=L, jx_kg_m2=af.jx_kg_m2, jy_kg_m2=af.jy_kg_m2,
                   jz_kg_m2=af.jz_kg_m2, jr_kg_m2=af.jr_kg_m2, drag_d_nms2=af.drag_d_nms2,
                   thrust_b_ns2=af.thrust_b_ns2, omega_max_rad_s=af.omega_max_rad_s, motor_tau_s=af.motor_tau_s,
                   roll_terms=_terms([-r.y_m / L for r in af.rotors]), pitch_terms=_terms([r.x_m / L for r in af.rotors]),
                   yaw_terms=_terms([float(r.spin) for r in af.rotors]), gyro=af.gyro_signs)

    def with_inertia(self, jx: float | None = None, jy: float | None = None, jz: float | None = None) -> "PlantParams":
        return replace(self, jx_kg_m2=self.jx_kg_m2 if jx is None else jx,
                       jy_kg_m2=self.jy_kg_m2 if jy is None else jy,
                       jz_kg_m2=self.jz_kg_m2 if jz is None else jz)


def _inputs(w: Sequence[float], g_u: float, p: PlantParams) -> tuple[float, float, float, float, float]:
    b = p.thrust_b_ns2
    return (b * (w[0] + w[1] + w[2] + w[3]), b * _row(p.roll_terms, w), b * _row(p.pitch_terms, w),
            p.drag_d_nms2 * _row(p.yaw_terms, w), g_u)


def virtual_inputs(omega: Sequence[float], p: PlantParams,
                   thrust_scale: Sequence[float] = (1.0, 1.0, 1.0, 1.0)) -> tuple[float, float, float, float, float]:
    """(u1, u2, u3, u4, g(u)) of rotor speeds [rad/s], eq. (7) and g(u) (paper: w1 - w2 + w3 - w4).

    ``thrust_scale`` multiplies each rotor's omega^2 (a weak motor, e.g. 0.7);
    its effective speed, used in g(u), is omega * sqrt(scale).
    """
    wsq = [w * w * k for w, k in zip(omega, thrust_scale)]
    return _inputs(wsq, sum(s * (v ** 0.5) for s, v in zip(p.gyro, wsq)), p)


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
