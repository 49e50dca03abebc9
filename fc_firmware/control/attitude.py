"""Integral state controller for one tilt axis (paper Sec. III, Fig. 3, eq. 17).

Roll and pitch are two instances of :class:`IntegralStateController`.
The gains come from :func:`tilt_gains`, Ackermann's formula on the discrete
double integrator (17) augmented by the integrator F_I(z) = k_I / (z - 1).
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from fc_firmware.parameters.params import Param, ParamGroup

PARAMS = ParamGroup("ATT", [
    Param("ATT_POLE", 0.9, 0.0, 0.999, "", "discrete closed-loop pole (triple) of the tilt loops"),
    Param("ATT_J_X", 0.01, 1e-4, 1.0, "kg m^2", "roll inertia the fixed gains are designed for"),
    Param("ATT_J_Y", 0.01, 1e-4, 1.0, "kg m^2", "pitch inertia the fixed gains are designed for"),
    Param("ATT_U_MAX", 2.0, 0.1, 10.0, "N", "limit of u2 and u3 (footnote 2: 2 N)"),
    Param("ATT_MODE", 0, 0, 4, "", "tilt control law: 0 fixed (Sec. III), 1 MIAC (IV-A), 2 MRAC (IV-B), "
          "3 PX4 cascade, 4 INDI", integer=True),
    Param("ATT_BLEND_S", 0.1, 0.0, 10.0, "s", "time constant of the bumpless-transfer offset into MRAC"),
])


class TiltGains(NamedTuple):     # immutable; built every MIAC iteration, so a light tuple
    """u = -k_angle*angle - k_rate*rate + k_i*x_i   [N, with angle in rad]."""

    k_angle: float  # N/rad
    k_rate: float   # N s/rad
    k_i: float      # N/(rad sample)


def tilt_gains(period_s: float, lever_m: float, inertia_kg_m2: float,
               poles: Sequence[float]) -> TiltGains:
    """Gains placing the three closed-loop poles of the integral tilt loop.

    Ackermann's formula K = e3^T C^-1 p(A) for the augmented model

        [phi, phi_dot, x_I](k+1) = A [phi, phi_dot, x_I](k) + b u(k) + [0, 0, 1] r(k),
        A = [[1, T, 0], [0, 1, 0], [-1, 0, 1]],  b = [T^2 L / 2J, T L / J, 0]   (eq. 17),

    evaluated in closed form. With the desired polynomial
    z^3 - s1 z^2 + s2 z - s3 (s1, s2, s3 the elementary symmetric functions of
    the poles) and g = J / (L T^2):

        k_angle = g (5 - 3 s1 + s2 + s3) / 2
        k_rate  = g T (7 - s1 - s2 - s3) / 4
        k_i     = g (1 - p1)(1 - p2)(1 - p3)

    Parameters
    ----------
    period_s : float
        Sample period T [s].
    lever_m : float
        Lever length L [m].
    inertia_kg_m2 : float
        Axis inertia J [kg m^2] the gains are designed for.
    poles : sequence of 3 floats
        Desired closed-loop poles (real, in the z plane).

    Returns
    -------
    TiltGains

    References
    ----------
    J. Ackermann, Abtastregelung (1988); paper Sec. III.
    """
    p1, p2, p3 = poles
    s1 = p1 + p2 + p3
    s2 = p1 * p2 + p1 * p3 + p2 * p3
    s3 = p1 * p2 * p3
    g = inertia_kg_m2 / (lever_m * period_s * period_s)
    return TiltGains(k_angle=g * (5.0 - 3.0 * s1 + s2 + s3) / 2.0,
                     k_rate=g * period_s * (7.0 - s1 - s2 - s3) / 4.0,
                     k_i=g * (1.0 - p1) * (1.0 - p2) * (1.0 - p3))


def augmented_model(period_s: float, lever_m: float, inertia_kg_m2: float):
    """(A, b) of the integrator-augmented discrete tilt model, eq. (17) + F_I (for analysis and tests)."""
    T, L, J = period_s, lever_m, inertia_kg_m2
    A = [[1.0, T, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 1.0]]
    b = [T * T * L / (2.0 * J), T * L / J, 0.0]
    return A, b


class IntegralStateController:
    """Discrete integral state controller for one tilt axis (paper Sec. III, Fig. 3).

    u(k) = -k_angle*x1(k) - k_rate*x2(k) + k_i*x_I(k),   x_I(k+1) = x_I(k) + (r(k) - x1(k))

    with x = (angle, Euler rate) (errata 7). Anti-windup by conditional
    integration: the integrator holds while the output is limited, here or
    downstream in the mixer (``saturated`` = +1 upper, -1 lower), in the
    direction the error would push it. The integrator also carries the
    reference feed-forward (at rest k_i*x_I = k_angle*r), so its contribution
    is bounded by the output limit plus k_angle * 90 deg, not by the output
    limit alone.
    """

    def __init__(self, gains: TiltGains, u_max_n: float) -> None:
        self.gains = gains
        self.u_max_n = u_max_n
        self.x_i = 0.0          # integrator state [rad * samples]
        self.saturated = 0      # +1 / -1 when the last output was limited, else 0

    def reset(self) -> None:
        self.x_i = 0.0
        self.saturated = 0

    def update(self, ref_rad: float, angle_rad: float, rate_rad_s: float, saturated: int = 0) -> float:
        """One iteration: return u [N] for this sample and advance the integrator.

        ``saturated`` is the downstream (mixer) limit flag of the previous output.
        """
        g = self.gains
        u_unclamped = -g.k_angle * angle_rad - g.k_rate * rate_rad_s + g.k_i * self.x_i
        u = min(max(u_unclamped, -self.u_max_n), self.u_max_n)
        if u_unclamped > self.u_max_n:
            saturated = 1
        elif u_unclamped < -self.u_max_n:
            saturated = -1
        self.saturated = saturated
        error = ref_rad - angle_rad
        if not ((saturated > 0 and error > 0.0) or (saturated < 0 and error < 0.0)):
            self.x_i += error
            if g.k_i > 0.0:
                x_lim = (self.u_max_n + g.k_angle * 0.5 * math.pi) / g.k_i
                self.x_i = min(max(self.x_i, -x_lim), x_lim)
        return u


def is_finite_gains(g: TiltGains) -> bool:
    return math.isfinite(g.k_angle) and math.isfinite(g.k_rate) and math.isfinite(g.k_i)
