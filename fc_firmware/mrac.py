"""MRAC for one tilt axis (paper Sec. IV-B, eqs. 22-25 and Appendix, errata 10).

Reference model (25), corrected:  x_g' = A_g x_g + b_g r,  A_g = [[0, 1], [-100, -20]], b_g = [0, 100].
Controller (22):                  u = -k^T x + v r,       x = (phi, phi_dot)
Adaptive laws (23), sgn(l) = +1:  k' = gamma (b_g^T P e) x,   v' = -gamma (b_g^T P e) r,   e = x - x_g
with P from the Lyapunov equation (24) P A_g + A_g^T P = -Q, Q = diag(150, 150),
solved once at configuration (:func:`lyapunov_p`). The firmware integrates the laws
at the loop rate (forward Euler) and the reference model exactly (ZOH of r).

Safeguards beyond the paper (Ioannou & Sun, Robust Adaptive Control, Sec. 8.5):
parameter projection onto boxes derived from [J_MIN, J_MAX] and an optional
sigma-modification (leakage towards the nominal gains) so disturbances and noise
cannot make the gains drift.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm, solve_continuous_lyapunov

from .params import Param, ParamGroup

PARAMS = ParamGroup("MRAC", [
    Param("MRAC_OMEGA", 10.0, 0.1, 100.0, "rad/s", "reference-model double pole -omega (paper: -10)"),
    Param("MRAC_Q", 150.0, 1e-3, 1e6, "", "Q = MRAC_Q * I in the Lyapunov equation (24)"),
    Param("MRAC_GAMMA", 1.0, 0.0, 1000.0, "", "adaptation gain (paper: 1)"),
    Param("MRAC_SIGMA", 0.0, 0.0, 100.0, "1/s", "sigma-modification leakage towards the nominal gains"),
    Param("MRAC_PROJ", 1, 0, 1, "", "1: project the gains onto the bounds from [MIAC_J_MIN, MIAC_J_MAX]",
          integer=True),
])


def reference_model(omega_rad_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_g, b_g) of eq. (25) with both eigenvalues at -omega (paper: omega = 10)."""
    w = omega_rad_s
    return np.array([[0.0, 1.0], [-w * w, -2.0 * w]]), np.array([0.0, w * w])


def lyapunov_p(a_g: np.ndarray, q: float) -> np.ndarray:
    """P solving P A_g + A_g^T P = -Q with Q = q I, eq. (24)."""
    return solve_continuous_lyapunov(a_g.T, -q * np.eye(2))


class MracController:
    """Model reference adaptive tilt control of one axis; pure, one call per loop iteration."""

    def __init__(self, period_s: float, lever_m: float, omega_rad_s: float, q: float, gamma: float,
                 sigma: float, project: bool, j_max: float, j_nominal: float) -> None:
        a_g, b_g = reference_model(omega_rad_s)
        P = lyapunov_p(a_g, q)
        self.bgP = tuple(float(c) for c in b_g @ P)          # row b_g^T P
        # exact ZOH discretisation of the reference model (r held over a period)
        M = expm(np.block([[a_g, b_g.reshape(2, 1)], [np.zeros((1, 3))]]) * period_s)
        self.ad = M[:2, :2].tolist()
        self.bd = M[:2, 2].tolist()
        self.T = period_s
        self.gamma, self.sigma, self.project = gamma, sigma, project
        w2, two_w = omega_rad_s * omega_rad_s, 2.0 * omega_rad_s
        # ideal gains k_o = (J/L) (w^2, 2w), v_o = (J/L) w^2: bounds and leakage target
        self.k_hi = (j_max / lever_m * w2, j_max / lever_m * two_w, j_max / lever_m * w2)
        self.nominal = (j_nominal / lever_m * w2, j_nominal / lever_m * two_w, j_nominal / lever_m * w2)
        self.k = [0.0, 0.0]      # paper: k(0) = 0
        self.v = 0.0
        self.xg = [0.0, 0.0]
        self._e = (0.0, 0.0)

    def reset(self, angle_rad: float = 0.0, rate_rad_s: float = 0.0) -> None:
        self.xg = [angle_rad, rate_rad_s]

    @property
    def error(self) -> tuple[float, float]:
        return self._e

    def update(self, ref_rad: float, angle_rad: float, rate_rad_s: float) -> float:
        """u [N] for this sample (22); then advance the reference model and the adaptive laws (23)."""
        x1, x2 = angle_rad, rate_rad_s
        e1, e2 = x1 - self.xg[0], x2 - self.xg[1]
        self._e = (e1, e2)
        u = -self.k[0] * x1 - self.k[1] * x2 + self.v * ref_rad
        s = self.bgP[0] * e1 + self.bgP[1] * e2
        gT, sig = self.gamma * self.T, self.sigma * self.T
        nom = self.nominal
        k0 = self.k[0] + gT * s * x1 - sig * (self.k[0] - nom[0])
        k1 = self.k[1] + gT * s * x2 - sig * (self.k[1] - nom[1])
        v = self.v - gT * s * ref_rad - sig * (self.v - nom[2])
        if self.project:
            hi = self.k_hi   # gains of a positive inertia up to J_MAX; the paper starts at 0
            k0, k1, v = min(max(k0, 0.0), hi[0]), min(max(k1, 0.0), hi[1]), min(max(v, 0.0), hi[2])
        self.k = [k0, k1]
        self.v = v
        ad, bd, xg = self.ad, self.bd, self.xg
        self.xg = [ad[0][0] * xg[0] + ad[0][1] * xg[1] + bd[0] * ref_rad,
                   ad[1][0] * xg[0] + ad[1][1] * xg[1] + bd[1] * ref_rad]
        return u
