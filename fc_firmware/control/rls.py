"""Recursive least squares with exponential forgetting, eq. (19) (pure, plain floats, 2 parameters).

    theta(k+1) = theta(k) + gamma(k) (y(k+1) - psi^T(k+1) theta(k))
    gamma(k)   = P(k) psi(k+1) / (psi^T(k+1) P(k) psi(k+1) + lambda)
    P(k+1)     = (I - gamma(k) psi^T(k+1)) P(k) / lambda

Safeguard beyond the paper: the covariance trace is kept at or below ``trace_max``
(rescaling P), so forgetting without excitation cannot wind it up.
"""
from __future__ import annotations


class RecursiveLeastSquares2:
    """RLS for y = psi1*theta1 + psi2*theta2 with forgetting factor ``lam``."""

    def __init__(self, theta0: tuple[float, float], p0: float, lam: float, trace_max: float) -> None:
        self.theta = list(theta0)
        self.P = [[p0, 0.0], [0.0, p0]]
        self.lam = lam
        self.trace_max = trace_max
        self.updates = 0

    @property
    def trace(self) -> float:
        return self.P[0][0] + self.P[1][1]

    def prediction_error(self, psi1: float, psi2: float, y: float) -> float:
        return y - (psi1 * self.theta[0] + psi2 * self.theta[1])

    def update(self, psi1: float, psi2: float, y: float) -> float:
        """One step of eq. (19); returns the a-priori prediction error."""
        P, lam = self.P, self.lam
        Pp1 = P[0][0] * psi1 + P[0][1] * psi2
        Pp2 = P[1][0] * psi1 + P[1][1] * psi2
        denom = psi1 * Pp1 + psi2 * Pp2 + lam
        g1, g2 = Pp1 / denom, Pp2 / denom
        e = self.prediction_error(psi1, psi2, y)
        self.theta[0] += g1 * e
        self.theta[1] += g2 * e
        # P <- (P - g (psi^T P)) / lam; psi^T P = (Pp1, Pp2) since P is symmetric
        p00 = (P[0][0] - g1 * Pp1) / lam
        p01 = (P[0][1] - g1 * Pp2) / lam
        p11 = (P[1][1] - g2 * Pp2) / lam
        tr = p00 + p11
        if tr > self.trace_max:
            s = self.trace_max / tr
            p00, p01, p11 = p00 * s, p01 * s, p11 * s
        self.P = [[p00, p01], [p01, p11]]
        self.updates += 1
        return e
