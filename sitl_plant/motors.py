"""First-order rotor-speed dynamics (pure, plain floats).

    tau d(omega_i)/dt = omega_cmd_i - omega_i

With the command held over a sub-step of length h the solution is exact,
omega(s) = c + (omega(0) - c) e^(-s/tau), so a step of the command gives the closed form
omega(t) = c (1 - e^(-t/tau)) at every sub-step boundary, whatever the sub-step count. The body's
RK4 step takes the rotors' speeds at its stage times (s = 0, h/2, h) from that solution, so the
inputs vary within the step as the rotors do (RK4's order is kept). The reaction torque of a
rotor's angular acceleration (J_r d(omega)/dt about its axis) is not modelled (the paper and
RotorPy neglect it too).
"""
from __future__ import annotations

import math
from typing import Sequence


class Motors:
    """Four rotors' speeds [rad/s] behind a first-order lag of time constant ``tau_s`` > 0."""

    def __init__(self, tau_s: float, substep_s: float) -> None:
        if not tau_s > 0.0:
            raise ValueError(f"motor time constant {tau_s!r}: expected > 0 (0 means no motor model)")
        self.decay_half = math.exp(-0.5 * substep_s / tau_s)
        self.decay = self.decay_half * self.decay_half
        self.omega = [0.0, 0.0, 0.0, 0.0]

    def substep(self, cmd: Sequence[float]) -> tuple[list[float], list[float], list[float]]:
        """Advance one sub-step with ``cmd`` held: the speeds at its start, middle and end."""
        start = list(self.omega)
        mid = [c + (w - c) * self.decay_half for w, c in zip(start, cmd)]
        end = [c + (w - c) * self.decay for w, c in zip(start, cmd)]
        self.omega = end
        return start, mid, end
