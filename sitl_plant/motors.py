"""First-order rotor-speed dynamics (pure, plain floats).

    tau d(omega_i)/dt = omega_cmd_i - omega_i

With the command held over a sub-step of length h the solution is exact,
omega(h) = c + (omega(0) - c) e^(-h/tau); the body integration (RK4 over the same sub-step) sees
the sub-step's exact mean thrust (mean of omega^2) and, for the gyroscopic term, mean speed:

    mean omega   = c + delta m1,                      m1 = tau/h (1 - e^(-h/tau))
    mean omega^2 = c^2 + 2 c delta m1 + delta^2 m2,   m2 = tau/(2h) (1 - e^(-2h/tau)),  delta = omega(0) - c

so a step of the command gives the closed form omega(t) = c (1 - e^(-t/tau)) at every sub-step
boundary, whatever the sub-step count. The reaction torque of a rotor's angular acceleration
(J_r d(omega)/dt about its axis) is not modelled (the paper and RotorPy neglect it too).
"""
from __future__ import annotations

import math
from typing import Sequence


class Motors:
    """Four rotors' speeds [rad/s] behind a first-order lag of time constant ``tau_s`` > 0."""

    def __init__(self, tau_s: float, substep_s: float) -> None:
        if not tau_s > 0.0:
            raise ValueError(f"motor time constant {tau_s!r}: expected > 0 (0 means no motor model)")
        h = substep_s
        e = math.exp(-h / tau_s)
        self.decay = e
        self.m1 = tau_s / h * (1.0 - e)
        self.m2 = tau_s / (2.0 * h) * (1.0 - e * e)
        self.omega = [0.0, 0.0, 0.0, 0.0]

    def substep(self, cmd: Sequence[float]) -> tuple[list[float], list[float]]:
        """Advance one sub-step with ``cmd`` held: (mean omega^2, mean omega) over it, per rotor."""
        e, m1, m2 = self.decay, self.m1, self.m2
        mean_sq, mean = [], []
        for i, c in enumerate(cmd):
            delta = self.omega[i] - c
            mean.append(c + delta * m1)
            mean_sq.append(c * c + 2.0 * c * delta * m1 + delta * delta * m2)
            self.omega[i] = c + delta * e
        return mean_sq, mean
