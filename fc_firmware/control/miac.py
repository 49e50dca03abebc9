"""MIAC inertia estimation for one tilt axis (paper Sec. IV-A, eqs. 18-21, errata 9).

The ZOH model (21) of the double integrator, with the known denominator
a1 = -2, a2 = 1 moved to the left:

    y(k) = phi(k) - 2 phi(k-1) + phi(k-2) = b1 u(k-1) + b2 u(k-2),    b1 = b2 = T^2 L / (2 J)

is estimated by RLS (eq. 19) and J_hat = T^2 L / (b1_hat + b2_hat) (eq. 21). With a motor lag
(MOT_TAU_S) the regressors are the modelled input's head and tail means over the intervals
instead of the held u (``fc_firmware.control.motors``), which keeps the regression exact. The
controller is then re-synthesised by Ackermann's formula for J_hat every iteration
(:func:`fc_firmware.control.attitude.tilt_gains`).

Safeguards beyond the paper: updates are skipped while the regressor carries no
information (the mean |u| over the last MIAC_EXC_S below MIAC_U_MIN: hover without
excitation, where the input is driven by sensor noise alone and an update would fit the
noise) or the regressor's energy across its own direction over that window (the mean of
(u(k-1) - u(k-2))^2, MIAC_PE_N2) is below the persistent-excitation threshold: a regressor
psi = (u(k-1), u(k-2)) with u(k-1) ~ u(k-2) excites only b1 + b2, and forgetting then winds the
covariance up along b1 - b2, whose gain lets noise and an unmodelled transport delay drift the
estimate), while the input was limited (the model does not hold then), and while the
estimator is frozen; (b1 + b2) is projected so J_hat stays in [J_MIN, J_MAX];
the RLS covariance trace is bounded. After samples the loop did not run on (a stall, samples queued
and caught up) the difference y(k) and the regressors would span the gap as if it were one period,
a wrong regression: the history restarts (:meth:`InertiaEstimator.restart`), so the next update
is two samples later, from samples one period apart again; the estimate and its covariance are kept.
"""
from __future__ import annotations

import math

from fc_firmware.parameters.params import Param, ParamGroup
from fc_firmware.control.rls import RecursiveLeastSquares2

PARAMS = ParamGroup("MIAC", [
    Param("MIAC_B0", 1.25e-2, 1e-7, 1.0, "rad/N", "initial b1 = b2 (paper: 1.25e-2 = 10 % of the true inertia)"),
    Param("MIAC_LAMBDA", 0.99, 0.5, 1.0, "", "RLS forgetting factor lambda"),
    Param("MIAC_P0", 100.0, 1e-6, 1e6, "", "initial covariance P(0) = P0 * I"),
    Param("MIAC_P_MAX", 1000.0, 1e-6, 1e8, "", "upper bound of the covariance trace (anti wind-up)"),
    Param("MIAC_U_MIN", 0.01, 0.0, 10.0, "N", "excitation gate: update only while the mean |u| exceeds this"),
    Param("MIAC_EXC_S", 0.2, 0.0, 10.0, "s", "time constant of the mean |u| the excitation gate uses"),
    Param("MIAC_PE_N2", 1e-8, 0.0, 100.0, "N^2",
          "persistent-excitation gate: update only while the mean of (u(k-1) - u(k-2))^2 over MIAC_EXC_S "
          "exceeds this (0: off)"),
    Param("MIAC_J_MIN", 1e-3, 1e-5, 10.0, "kg m^2", "lower bound of the inertia estimate"),
    Param("MIAC_J_MAX", 1.0, 1e-5, 10.0, "kg m^2", "upper bound of the inertia estimate"),
    Param("MIAC_FREEZE", 0, 0, 1, "", "1: estimator frozen (self-tuning then fixed)", integer=True),
])


class InertiaEstimator:
    """Estimates one axis inertia from (u, phi) samples; pure, one call per loop iteration."""

    def __init__(self, period_s: float, lever_m: float, b0: float, p0: float, lam: float, trace_max: float,
                 u_min_n: float, excitation_s: float, j_min: float, j_max: float, pe_min_n2: float = 0.0) -> None:
        self.c = period_s * period_s * lever_m           # T^2 L
        self.rls = RecursiveLeastSquares2((b0, b0), p0, lam, trace_max)
        self.u_min_n = u_min_n
        self.exc_alpha = 1.0 if excitation_s <= 0.0 else 1.0 - math.exp(-period_s / excitation_s)
        self.excitation_n = 0.0      # exponential mean of |u| [N]
        self.pe_min_n2 = pe_min_n2
        self.energy_n2 = 0.0         # exponential mean of (u(k-1) - u(k-2))^2 [N^2]
        self.j_min, self.j_max = j_min, j_max
        self.frozen = False
        self._phi = [0.0, 0.0]       # phi(k-1), phi(k-2)
        self._u = [0.0, 0.0]         # u(k-1), u(k-2) (with lag: head(k-1), tail(k-2))
        self._tail = 0.0             # tail mean of the last interval's input (= its u when held)
        self._lim = [0, 0]           # input limit flags of u(k-1), u(k-2)
        self._samples = 0
        self._run = 0                # samples one period apart in the history (since the start or a restart)
        self.skipped = 0
        self.restarts = 0
        self.raw_inertia = self._inertia_of(self.rls.theta)

    def _inertia_of(self, theta) -> float:
        s = theta[0] + theta[1]
        return self.c / s if s > 0.0 else math.inf

    @property
    def inertia(self) -> float:
        """J_hat [kg m^2], projected into [J_MIN, J_MAX]."""
        return min(max(self.raw_inertia, self.j_min), self.j_max)

    @property
    def theta(self) -> tuple[float, float]:
        return self.rls.theta[0], self.rls.theta[1]

    @property
    def samples(self) -> int:
        """Samples seen so far."""
        return self._samples

    def update(self, phi_rad: float, u_prev_n: float, limited_prev: int, hold: bool = False,
               u_prev_tail_n: float | None = None) -> bool:
        """Take phi(k) and the input u(k-1) that produced it; return True if the estimate was updated.

        ``hold``: the sample does not follow the free rigid body (e.g. the vehicle touches the
        ground): the history moves on, the estimate is not updated. With lagging motors the input
        is not held over the interval: ``u_prev_n`` and ``u_prev_tail_n`` are then its head and tail
        means (``fc_firmware.control.motors``), regressors psi1 = head(k-1), psi2 = tail(k-2); None:
        held (head = tail = u(k-1)), the paper's regression."""
        self._u = [u_prev_n, self._tail]
        self._tail = u_prev_n if u_prev_tail_n is None else u_prev_tail_n
        self._lim = [limited_prev, self._lim[0]]
        self.excitation_n += self.exc_alpha * (abs(u_prev_n) - self.excitation_n)
        y = phi_rad - 2.0 * self._phi[0] + self._phi[1]
        enough_history = self._run >= 2
        self._phi = [phi_rad, self._phi[0]]
        self._samples += 1
        self._run += 1
        u1, u2 = self._u
        self.energy_n2 += self.exc_alpha * ((u1 - u2) * (u1 - u2) - self.energy_n2)
        if not enough_history or self.frozen or hold:
            return False
        if (self.excitation_n < self.u_min_n or self.energy_n2 < self.pe_min_n2 or self._lim[0]
                or self._lim[1]):
            self.skipped += 1
            return False
        self.rls.update(u1, u2, y)
        self._project()
        return True

    def restart(self) -> None:
        """The next sample does not follow the last one by one period (samples were skipped, or the
        estimator did not run on them): the regression restarts with it (no update until two more
        samples); estimate and covariance kept. ``restarts`` counts the restarts of a history."""
        if self._run:
            self.restarts += 1
        self._run = 0

    def _project(self) -> None:
        """Keep b1 + b2 within [T^2 L / J_MAX, T^2 L / J_MIN], shifting both equally."""
        th = self.rls.theta
        s = th[0] + th[1]
        self.raw_inertia = self._inertia_of(th)
        lo, hi = self.c / self.j_max, self.c / self.j_min
        if s < lo or s > hi:
            shift = 0.5 * ((lo if s < lo else hi) - s)
            th[0] += shift
            th[1] += shift
