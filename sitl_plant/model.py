"""Quaternion rigid-body model of the quadrotor, eq. (12) with the errata (pure, plain floats).

State x (13): (vx, vy, vz, q0, q1, q2, q3, wx, wy, wz, x, y, z), NED inertial frame
with z down (errata 3, 4), body rates in the body frame.

The rotor geometry comes from an airframe (:mod:`simlink.airframe`) as per-rotor coefficients of
eq. (7): u1 = b sum(omega_i^2), u2 = b sum(-y_i/L omega_i^2), u3 = b sum(x_i/L omega_i^2),
u4 = d sum(spin_i omega_i^2), g(u) = sum(gyro_i omega_i). Terms with a zero coefficient are left
out, so the paper's '+' gives exactly eq. (7)'s sums (u2 = b (w2 - w4), ...), bit for bit.

Aerodynamics beyond the paper, RotorPy's (``rotorpy.vehicles.multirotor``, after Kaufmann et al.),
off by default (every coefficient 0: the paper's model, bit for bit), with the body airspeed
v_b = R^T v (no wind):
  body drag   D = -(|v_b| C_q + C_l) v_b, per-axis diagonal C_q [N/(m/s)^2] (RotorPy's c_Dx..c_Dz)
              and C_l [N/(m/s)]
  rotor drag  H = -(sum omega_i) diag(k_d, k_d, k_z) v_b [N] (RotorPy's k_d, k_z: the H force,
              opposite the in-plane airspeed, growing with the rotor speeds), taken at the centre
              of mass: RotorPy's hub moments of H and its w x r airspeed terms are left out.
Both act in the body frame and are turned into NED by R.
"""
from __future__ import annotations

import math

from dataclasses import dataclass, field, replace
from typing import Sequence

from simlink.airframe import Airframe
from simlink.rotation import rotation_matrix
from simlink.rotor_rows import row_sum as _row, terms as _terms
from simlink.gravity import GRAVITY_M_S2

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
    gravity_m_s2: float = GRAVITY_M_S2
    omega_max_rad_s: float = 600.0
    motor_tau_s: float = 0.0        # first-order rotor-speed lag (0: the rotors follow the command at once)
    # eq. (7)'s rows as (rotor index, coefficient) over the nonzero coefficients, PX4 motor order;
    # the paper's '+' by default (simlink.airframe.PAPER_PLUS)
    roll_terms: tuple[tuple[int, float], ...] = ((1, 1.0), (3, -1.0))     # -y_i / L
    pitch_terms: tuple[tuple[int, float], ...] = ((0, 1.0), (2, -1.0))    # x_i / L
    yaw_terms: tuple[tuple[int, float], ...] = ((0, 1.0), (1, -1.0), (2, 1.0), (3, -1.0))   # spin_i (+1: CCW)
    gyro: tuple[float, ...] = (1.0, -1.0, 1.0, -1.0)          # g(u) coefficients (Airframe.gyro_signs)
    # RotorPy-like aerodynamics (module docstring), body axes x, y, z; all 0: none
    body_drag_quad_n_s2_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)   # C_q, RotorPy's c_Dx, c_Dy, c_Dz
    body_drag_lin_n_s_m: tuple[float, float, float] = (0.0, 0.0, 0.0)      # C_l
    rotor_drag_kd_n_s2_m: float = 0.0      # RotorPy's k_d [N/((rad/s)(m/s))], in-plane
    rotor_drag_kz_n_s2_m: float = 0.0      # RotorPy's k_z, along the rotor axis
    aero: bool = field(init=False, repr=False, compare=False)   # any coefficient above nonzero

    def __post_init__(self) -> None:
        object.__setattr__(self, "aero", any((*self.body_drag_quad_n_s2_m2, *self.body_drag_lin_n_s_m,
                                              self.rotor_drag_kd_n_s2_m, self.rotor_drag_kz_n_s2_m)))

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


Inputs = tuple[float, float, float, float, float, float]


def _inputs(w: Sequence[float], g_u: float, w_sum: float, p: PlantParams) -> Inputs:
    b = p.thrust_b_ns2
    return (b * (w[0] + w[1] + w[2] + w[3]), b * _row(p.roll_terms, w), b * _row(p.pitch_terms, w),
            p.drag_d_nms2 * _row(p.yaw_terms, w), g_u, w_sum)


def virtual_inputs(omega: Sequence[float], p: PlantParams,
                   thrust_scale: Sequence[float] = (1.0, 1.0, 1.0, 1.0)) -> Inputs:
    """(u1, u2, u3, u4, g(u), sum omega) of rotor speeds [rad/s], eq. (7), g(u) (paper: w1 - w2 + w3 - w4)
    and the speeds' sum (the rotor drag's; 0 without aerodynamics).

    ``thrust_scale`` multiplies each rotor's omega^2 (a weak motor, e.g. 0.7);
    its effective speed, used in g(u) and the sum, is omega * sqrt(scale).
    """
    wsq = [w * w * k for w, k in zip(omega, thrust_scale)]
    speeds = [v ** 0.5 for v in wsq]
    return _inputs(wsq, sum(s * w for s, w in zip(p.gyro, speeds)), sum(speeds) if p.aero else 0.0, p)


def derivative(x: Sequence[float], u: Sequence[float], p: PlantParams,
               torque_ext_nm: Sequence[float] = (0.0, 0.0, 0.0)) -> list[float]:
    """dx/dt of eq. (12) (errata 1-3) for virtual inputs u = (u1, u2, u3, u4, g(u)[, sum omega]).

    ``torque_ext_nm`` is an external body-frame torque (disturbance), added to eq. (3)'s M.
    With aerodynamics (``p.aero``) the drag forces of the module docstring are added.
    """
    vx, vy, vz, q0, q1, q2, q3, wx, wy, wz = x[:10]
    u1, u2, u3, u4, g_u = u[:5]
    jx, jy, jz, jr, L = p.jx_kg_m2, p.jy_kg_m2, p.jz_kg_m2, p.jr_kg_m2, p.arm_length_m
    tx, ty, tz = torque_ext_nm
    a = u1 / p.mass_kg
    ax = -(2.0 * q1 * q3 + 2.0 * q0 * q2) * a
    ay = -(2.0 * q2 * q3 - 2.0 * q0 * q1) * a
    az = p.gravity_m_s2 - (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) * a
    if p.aero:
        dx, dy, dz = drag_accel_ned(x, u[5] if len(u) > 5 else 0.0, p)
        ax, ay, az = ax + dx, ay + dy, az + dz
    return [
        ax, ay, az,
        0.5 * (-q1 * wx - q2 * wy - q3 * wz),
        0.5 * (q0 * wx - q3 * wy + q2 * wz),
        0.5 * (q3 * wx + q0 * wy - q1 * wz),
        0.5 * (-q2 * wx + q1 * wy + q0 * wz),
        wy * wz * (jy - jz) / jx - (jr / jx) * wy * g_u + (L * u2 + tx) / jx,   # errata 2
        wx * wz * (jz - jx) / jy + (jr / jy) * wx * g_u + (L * u3 + ty) / jy,   # errata 2
        wx * wy * (jx - jy) / jz + (u4 + tz) / jz,
        vx, vy, vz,
    ]


def drag_accel_ned(x: Sequence[float], omega_sum_rad_s: float, p: PlantParams) -> tuple[float, float, float]:
    """The acceleration [m/s^2 NED] of the body and rotor drag (module docstring) in state ``x`` with
    the rotors' speeds summing to ``omega_sum_rad_s``."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation_matrix(*x[Q0:Q3 + 1])
    vn, ve, vd = x[VX], x[VY], x[VZ]
    bx, by, bz = (r00 * vn + r10 * ve + r20 * vd, r01 * vn + r11 * ve + r21 * vd, r02 * vn + r12 * ve + r22 * vd)
    speed = math.sqrt(bx * bx + by * by + bz * bz)
    (qx, qy, qz), (lx, ly, lz) = p.body_drag_quad_n_s2_m2, p.body_drag_lin_n_s_m
    kd, kz = p.rotor_drag_kd_n_s2_m * omega_sum_rad_s, p.rotor_drag_kz_n_s2_m * omega_sum_rad_s
    m = p.mass_kg
    fx = -(speed * qx + lx + kd) * bx / m
    fy = -(speed * qy + ly + kd) * by / m
    fz = -(speed * qz + lz + kz) * bz / m
    return (r00 * fx + r01 * fy + r02 * fz, r10 * fx + r11 * fy + r12 * fz, r20 * fx + r21 * fy + r22 * fz)
