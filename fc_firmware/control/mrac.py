"""MRAC for one tilt axis (paper Sec. IV-B, eqs. 22-25 and Appendix, errata 10).

Reference model (25), corrected:  x_g' = A_g x_g + b_g r,  A_g = [[0, 1], [-100, -20]], b_g = [0, 100].
Controller (22):                  u = -k^T x + v r,       x = (phi, phi_dot)
Adaptive laws (23), sgn(l) = +1:  k' = gamma (b_g^T P e) x,   v' = -gamma (b_g^T P e) r,   e = x - x_g
with P from the Lyapunov equation (24) P A_g + A_g^T P = -Q, Q = diag(150, 150),
solved once at configuration (:func:`lyapunov_p`). The firmware integrates the laws
at the loop rate (forward Euler); the reference model is (25) in the discrete form the
sampled loop can match (:func:`matched_reference_model`).

Beyond the paper, an adaptive bias d (regressor 1, law d' = -gamma (b_g^T P e), as v with r = 1)
makes the law u = -k^T x + v r + d reject constant input disturbances (a weak motor, blade
flapping), which the integrator gives the fixed controller (Sec. III); it starts at 0 and is
bounded by the output limit. Off by default (MRAC_BIAS): it is not the paper's law, and with
the square-wave excitation alone it slows the self-tuning of k and v.

Safeguards beyond the paper (Ioannou & Sun, Robust Adaptive Control, Sec. 8.5):
parameter projection onto boxes derived from [J_MIN, J_MAX] and an optional
sigma-modification (leakage towards the nominal gains) so disturbances and noise
cannot make the gains drift.
"""
from __future__ import annotations

import numpy as np

from fc_firmware.parameters.params import Param, ParamGroup

PARAMS = ParamGroup("MRAC", [
    Param("MRAC_OMEGA", 10.0, 0.1, 100.0, "rad/s", "reference-model double pole -omega (paper: -10)"),
    Param("MRAC_Q", 150.0, 1e-3, 1e6, "", "Q = MRAC_Q * I in the Lyapunov equation (24)"),
    Param("MRAC_GAMMA", 1.0, 0.0, 1000.0, "", "adaptation gain (paper: 1)"),
    Param("MRAC_SIGMA", 0.05, 0.0, 100.0, "1/s", "sigma-modification leakage towards the nominal gains"),
    Param("MRAC_PROJ", 1, 0, 1, "", "1: project the gains onto the bounds from [MIAC_J_MIN, MIAC_J_MAX]",
          integer=True),
    Param("MRAC_BIAS", 0, 0, 1, "", "1: adapt an input bias too (rejects constant disturbances; not in the paper)",
          integer=True),
])


def reference_model(omega_rad_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_g, b_g) of eq. (25) with both eigenvalues at -omega (paper: omega = 10)."""
    w = omega_rad_s
    return np.array([[0.0, 1.0], [-w * w, -2.0 * w]]), np.array([0.0, w * w])


def lyapunov_p(a_g: np.ndarray, q: float) -> np.ndarray:
    """P solving P A_g + A_g^T P = -Q with Q = q I, eq. (24)."""
    from scipy.linalg import solve_continuous_lyapunov   # here: importing scipy costs every command 0.2 s

    return solve_continuous_lyapunov(a_g.T, -q * np.eye(2))


def matched_reference_model(period_s: float, omega_rad_s: float) -> tuple[list, list]:
    """Discrete reference model that the sampled loop can follow exactly.

    The continuous model (25) cannot be matched by a controller whose output is held
    over a sample (ZOH): with the ideal gains the loop still deviates by ~2 % of a
    step. The paper relates (25) to the discrete poles e^(-omega T) (~0.9 at T = 0.01 s);
    this is that discrete model in the structure of the ZOH loop:
    A_gd = A_d - b_d k_o^T with both poles at e^(-omega T), b_gd = b_d k_o1 (unit DC gain),
    where (A_d, b_d) is eq. (17). A_gd and b_gd do not depend on J.
    """
    T = period_s
    p = float(np.exp(-omega_rad_s * T))
    beta1, beta2 = T * T / 2.0, T             # b_d of (17) for L/J = 1
    A_d = np.array([[1.0, T], [0.0, 1.0]])
    b_d = np.array([beta1, beta2])
    C = np.column_stack([b_d, A_d @ b_d])     # Ackermann, 2nd order
    pA = (A_d - p * np.eye(2)) @ (A_d - p * np.eye(2))
    k = np.linalg.solve(C.T, np.array([0.0, 1.0])) @ pA
    a_gd = A_d - np.outer(b_d, k)
    return a_gd.tolist(), (b_d * k[0]).tolist()


class MracController:
    """Model reference adaptive tilt control of one axis; pure, one call per loop iteration."""

    def __init__(self, period_s: float, lever_m: float, omega_rad_s: float, q: float, gamma: float,
                 sigma: float, project: bool, j_max: float, j_nominal: float, u_max_n: float = 2.0,
                 bias: bool = False) -> None:
        a_g, b_g = reference_model(omega_rad_s)
        P = lyapunov_p(a_g, q)
        self.bgP = tuple(float(c) for c in b_g @ P)          # row b_g^T P
        self.ad, self.bd = matched_reference_model(period_s, omega_rad_s)
        self.T = period_s
        self.gamma, self.sigma, self.project = gamma, sigma, project
        w2, two_w = omega_rad_s * omega_rad_s, 2.0 * omega_rad_s
        # ideal gains k_o = (J/L) (w^2, 2w), v_o = (J/L) w^2: bounds and leakage target
        self.k_hi = (j_max / lever_m * w2, j_max / lever_m * two_w, j_max / lever_m * w2)
        self.nominal = (j_nominal / lever_m * w2, j_nominal / lever_m * two_w, j_nominal / lever_m * w2)
        self.k = [0.0, 0.0]      # paper: k(0) = 0
        self.v = 0.0
        self.d = 0.0             # adaptive input bias [N]
        self.d_max = u_max_n if bias else 0.0
        self.xg = [0.0, 0.0]          # reference-model state for the next sample
        self.xg_k = (0.0, 0.0)        # reference-model state at the current sample (what the error used)
        self._e = (0.0, 0.0)

    @property
    def at_bound(self) -> bool:
        """True while projection holds a gain at its upper bound (adaptation asks for more than J_MAX)."""
        hi = self.k_hi
        return self.project and (self.k[0] >= hi[0] or self.k[1] >= hi[1] or self.v >= hi[2])

    def reset(self, angle_rad: float = 0.0, rate_rad_s: float = 0.0) -> None:
        self.xg = [angle_rad, rate_rad_s]

    @property
    def error(self) -> tuple[float, float]:
        return self._e

    def update(self, ref_rad: float, angle_rad: float, rate_rad_s: float) -> float:
        """Advance the adaptive laws (23) with this sample's error, then return u [N] of (22).

        The gains are updated before u is computed, so u(k) uses k(t_k) as the continuous
        law does; computing u first adds a sample of delay to the adaptation loop, which
        halves the adaptation gain it tolerates.
        """
        x1, x2 = angle_rad, rate_rad_s
        self.xg_k = (self.xg[0], self.xg[1])
        e1, e2 = x1 - self.xg[0], x2 - self.xg[1]
        self._e = (e1, e2)
        s = self.bgP[0] * e1 + self.bgP[1] * e2
        gT, sig = self.gamma * self.T, self.sigma * self.T
        nom = self.nominal
        k0 = self.k[0] + gT * s * x1 - sig * (self.k[0] - nom[0])
        k1 = self.k[1] + gT * s * x2 - sig * (self.k[1] - nom[1])
        v = self.v - gT * s * ref_rad - sig * (self.v - nom[2])
        d = self.d - gT * s - sig * self.d
        d = min(max(d, -self.d_max), self.d_max)
        if self.project:
            hi = self.k_hi   # gains of a positive inertia up to J_MAX; the paper starts at 0
            k0, k1, v = min(max(k0, 0.0), hi[0]), min(max(k1, 0.0), hi[1]), min(max(v, 0.0), hi[2])
        self.k = [k0, k1]
        self.v, self.d = v, d
        u = -k0 * x1 - k1 * x2 + v * ref_rad + d
        ad, bd, xg = self.ad, self.bd, self.xg
        self.xg = [ad[0][0] * xg[0] + ad[0][1] * xg[1] + bd[0] * ref_rad,
                   ad[1][0] * xg[0] + ad[1][1] * xg[1] + bd[1] * ref_rad]
        return u
