"""PX4's cascaded tilt control for one axis (ATT_MODE 3): a P law on the angle error into a rate PID.

Follows the behaviour of PX4's ``mc_att_control`` (AttitudeControl: the rate setpoint is the
attitude error times MC_ROLL_P, limited to MC_ROLLRATE_MAX) and ``mc_rate_control``
(RateControl: P on the rate error, the integral, D on the *measured* angular acceleration, a
feed-forward of the rate setpoint, and an integrator that holds in the direction the output is
saturated, is attenuated for large rate errors and is limited to MC_RR_INT_LIM):

    rate_sp = clamp(MC_ROLL_P (ref - angle), +-MC_ROLLRATE_MAX)
    e       = rate_sp - rate
    u       = u_max K (P e + x_I - D d(rate)/dt) + u_max FF rate_sp,        |u| <= ATT_U_MAX
    x_I    += (1 - (e / 400 deg/s)^2)+ I e T     unless saturated in the direction of e,  |x_I| <= INT_LIM

PX4's output is a torque normalised to [-1, 1]; here it is u2/u3 in newtons, the normalised
value times ATT_U_MAX, so the gains keep PX4's units (per rad/s of rate error, as a fraction of
full torque). ATT_U_MAX scales with J/L for the shipped airframes, so the same normalised gains
give the same loop on each. Per axis: one :class:`CascadeAxisParams` names a set of parameters
(roll's, pitch's), one :class:`CascadeController` class flies either axis.

The defaults come from pole placement on the linearised loop (:func:`cascade_design`,
docs/control.md): the double integrator J phi'' = L u held over T, the 4-state cascade
(angle, rate, last rate, integral) with its closed-loop poles at 0.85 (x2), 0.97 (the slow
integral pole) and -0.1 (the D term's), the paper's vehicle, T = 10 ms.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from fc_firmware.parameters.params import Param, ParamGroup

#: PX4 RateControl attenuates integration for rate errors approaching this (400 deg/s)
I_ATTENUATION_RAD_S = math.radians(400.0)
#: the closed-loop poles the defaults are placed at (docs/control.md "PX4 cascade")
DESIGN_POLES = (0.85, 0.85, 0.97, -0.1)


class CascadeAxisParams(NamedTuple):
    """The parameter names of one axis (PX4's)."""

    angle_p: str
    rate_p: str
    rate_i: str
    rate_d: str
    rate_ff: str
    rate_k: str
    int_lim: str
    rate_max: str


ROLL = CascadeAxisParams("MC_ROLL_P", "MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D", "MC_ROLLRATE_FF",
                         "MC_ROLLRATE_K", "MC_RR_INT_LIM", "MC_ROLLRATE_MAX")
PITCH = CascadeAxisParams("MC_PITCH_P", "MC_PITCHRATE_P", "MC_PITCHRATE_I", "MC_PITCHRATE_D", "MC_PITCHRATE_FF",
                          "MC_PITCHRATE_K", "MC_PR_INT_LIM", "MC_PITCHRATE_MAX")
AXIS_PARAMS = {"roll": ROLL, "pitch": PITCH}


def _axis_params(names: CascadeAxisParams, axis: str) -> list[Param]:
    return [
        Param(names.angle_p, 6.579, 0.0, 100.0, "1/s", f"{axis} angle gain: rate setpoint per rad of error (ATT_MODE 3)"),
        Param(names.rate_p, 0.6969, 0.0, 100.0, "s/rad", f"{axis}-rate P, torque (fraction of ATT_U_MAX) per rad/s"),
        Param(names.rate_i, 2.257, 0.0, 1000.0, "1/rad", f"{axis}-rate I, torque fraction per rad of integrated rate error"),
        Param(names.rate_d, 0.001402, 0.0, 10.0, "s^2/rad", f"{axis}-rate D on the measured angular acceleration"),
        Param(names.rate_ff, 0.0, 0.0, 10.0, "s/rad", f"{axis}-rate feed-forward of the rate setpoint"),
        Param(names.rate_k, 1.0, 0.0, 10.0, "", f"{axis}-rate controller gain K (scales P, I and D)"),
        Param(names.int_lim, 0.30, 0.0, 1.0, "", f"{axis}-rate integrator limit, fraction of ATT_U_MAX"),
        Param(names.rate_max, 220.0, 1.0, 2000.0, "deg/s", f"{axis}-rate setpoint limit"),
    ]


PARAMS = ParamGroup("MC", _axis_params(ROLL, "roll") + _axis_params(PITCH, "pitch"))


class CascadeGains(NamedTuple):
    """One axis's cascade in physical units: u [N] per rad/s, rad, rad/s^2."""

    angle_p: float        # 1/s
    rate_p: float         # N s/rad
    rate_i: float         # N/rad (per second of integrated rate error)
    rate_d: float         # N s^2/rad
    rate_ff: float        # N s/rad
    int_lim_n: float      # N
    rate_max_rad_s: float

    @classmethod
    def from_params(cls, p, names: CascadeAxisParams, u_max_n: float) -> "CascadeGains":
        k = p[names.rate_k] * u_max_n
        return cls(p[names.angle_p], k * p[names.rate_p], k * p[names.rate_i], k * p[names.rate_d],
                   u_max_n * p[names.rate_ff], u_max_n * p[names.int_lim], math.radians(p[names.rate_max]))


class CascadeController:
    """PX4's attitude P + rate PID cascade for one tilt axis; pure, one call per loop iteration."""

    def __init__(self, gains: CascadeGains, period_s: float, u_max_n: float) -> None:
        self.gains = gains
        self.T = period_s
        self.u_max_n = u_max_n
        self.x_i = 0.0                    # the rate integrator [N]
        self.rate_prev: float | None = None
        self.rate_sp = 0.0                # the last rate setpoint [rad/s]

    def reset(self) -> None:
        self.x_i = 0.0
        self.rate_prev = None

    def _terms(self, ref_rad: float, angle_rad: float, rate_rad_s: float) -> tuple[float, float, float]:
        """(rate setpoint, rate error, u without the integrator)."""
        g = self.gains
        rate_sp = min(max(g.angle_p * (ref_rad - angle_rad), -g.rate_max_rad_s), g.rate_max_rad_s)
        error = rate_sp - rate_rad_s
        accel = 0.0 if self.rate_prev is None else (rate_rad_s - self.rate_prev) / self.T
        return rate_sp, error, g.rate_p * error - g.rate_d * accel + g.rate_ff * rate_sp

    def hand_over(self, u_n: float, ref_rad: float, angle_rad: float, rate_rad_s: float) -> None:
        """Start from another law's output ``u_n`` without a bump (the integrator takes the difference,
        within its limit)."""
        self.rate_prev = None
        _, _, u_rest = self._terms(ref_rad, angle_rad, rate_rad_s)
        lim = self.gains.int_lim_n
        self.x_i = min(max(u_n - u_rest, -lim), lim)

    def update(self, ref_rad: float, angle_rad: float, rate_rad_s: float, saturated: int = 0) -> float:
        """u [N] for this sample; ``saturated``: the mixer's limit flag of the last output (+1/-1)."""
        rate_sp, error, u_rest = self._terms(ref_rad, angle_rad, rate_rad_s)
        self.rate_sp = rate_sp
        self.rate_prev = rate_rad_s
        u_unclamped = u_rest + self.x_i
        u = min(max(u_unclamped, -self.u_max_n), self.u_max_n)
        if u_unclamped > self.u_max_n:
            saturated = 1
        elif u_unclamped < -self.u_max_n:
            saturated = -1
        e_i = min(error, 0.0) if saturated > 0 else max(error, 0.0) if saturated < 0 else error
        attenuation = max(0.0, 1.0 - (e_i / I_ATTENUATION_RAD_S) ** 2)
        x_i = self.x_i + attenuation * self.gains.rate_i * e_i * self.T
        if math.isfinite(x_i):
            lim = self.gains.int_lim_n
            self.x_i = min(max(x_i, -lim), lim)
        return u


def cascade_design(period_s: float, lever_m: float, inertia_kg_m2: float,
                   poles: Sequence[float] = DESIGN_POLES) -> tuple[float, float, float, float]:
    """(angle P [1/s], rate P [N s/rad], rate I [N/rad], rate D [N s^2/rad]) placing the four poles of
    the linearised cascade (no feed-forward, K = 1; the larger angle gain of the two solutions).

    Closed loop, x = (angle, rate, last rate, integral), g = L/J, the double integrator held over T:
    the characteristic polynomial z^4 + a1 z^3 + a2 z^2 + a3 z + a4 has a4 = -D g and a1..a3
    linear in (Kp P, P, I Kp, I); D follows from a4, the three linear equations leave a line, on
    which (Kp P) I = P (I Kp) is a quadratic. Not every pole set is reachable (then ValueError):
    the cascade's angle gain Kp P + I must be at least 2 sqrt(P I Kp)."""
    T, g = period_s, lever_m / inertia_kg_m2
    a1, a2, a3, a4 = np.poly(list(poles))[1:].real
    d = -a4 / g
    m = np.array([[T * T * g / 2, T * g, 0.0, 0.0],
                  [0.0, -2 * T * g, T ** 3 * g / 2, T * T * g],
                  [-T * T * g / 2, T * g, T ** 3 * g / 2, -T * T * g]])
    rhs = np.array([a1 - d * g + 3.0, a2 + 3.0 * d * g - 3.0, a3 - 3.0 * d * g + 1.0])
    x0 = np.linalg.lstsq(m, rhs, rcond=None)[0]
    n = np.linalg.svd(m)[2][-1]
    quad = [n[0] * n[3] - n[1] * n[2], x0[0] * n[3] + x0[3] * n[0] - x0[1] * n[2] - x0[2] * n[1],
            x0[0] * x0[3] - x0[1] * x0[2]]
    best: tuple[float, float, float, float] | None = None
    for t in np.roots(quad):
        if abs(t.imag) > 1e-9:
            continue
        s = x0 + t.real * n
        kp, rate_p, rate_i = s[0] / s[1], s[1], s[3]
        if min(kp, rate_p, rate_i, d) >= 0.0 and (best is None or kp > best[0]):
            best = (float(kp), float(rate_p), float(rate_i), float(d))
    if best is None:
        raise ValueError(f"poles {tuple(poles)} are not reachable by the cascade with non-negative gains")
    return best
