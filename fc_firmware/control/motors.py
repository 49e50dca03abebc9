"""The rotors as the firmware models them: a first-order lag behind the commanded speeds (pure).

    tau d(omega_i)/dt = omega_cmd_i - omega_i        (MOT_TAU_S; 0: the rotors follow at once)

An open-loop model of the commands the loop sent (the plant's motors, ``sitl_plant/motors.py``,
RotorPy's and PX4 SIH's behave so). MIAC's regression (``miac.py``) needs what the rotors
actually delivered over each sample interval: for a double integrator

    phi(k) - 2 phi(k-1) + phi(k-2) = (L/J) [ integral over (k-1, k) of (t_k - t) u(t) dt
                                           + integral over (k-2, k-1) of (t - t_{k-2}) u(t) dt ]

so each interval contributes two weighted means of u(t): ``head`` = 2/T^2 integral (T - s) u(s) ds
and ``tail`` = 2/T^2 integral s u(s) ds (s from the interval's start). A held u gives head = tail
= u (the paper's regression). With the lag, omega(s) = c + delta e^(-s/tau) (delta = omega(0) - c)
and omega^2 = c^2 + 2 c delta e^(-s/tau) + delta^2 e^(-2s/tau), so both means are exact, closed
form, also for the nonlinear omega^2; u follows from them through the allocation's eq. (7).
"""
from __future__ import annotations

import math
from typing import Sequence

from fc_firmware.parameters.params import Param, ParamGroup

PARAMS = ParamGroup("MOT", [
    Param("MOT_TAU_S", 0.0, 0.0, 1.0, "s", "motor time constant (first-order lag) MIAC's regression models; "
          "0: none (the paper)"),
])


def _weights(rate: float, period_s: float) -> tuple[float, float]:
    """(head, tail) means of e^(-rate s) over [0, T]: 2/T^2 integral (T - s) e^(-rate s) ds, 2/T^2 integral s ..."""
    T = period_s
    x = rate * T
    e = math.exp(-x)
    i0 = -math.expm1(-x) / rate                       # integral of e^(-rate s)
    i1 = (-math.expm1(-x) - x * e) / (rate * rate)    # integral of s e^(-rate s)
    k = 2.0 / (T * T)
    return k * (T * i0 - i1), k * i1


class MotorModel:
    """Four rotor speeds [rad/s] behind the lag ``tau_s`` > 0; one :meth:`interval` per loop iteration."""

    def __init__(self, tau_s: float, period_s: float) -> None:
        if not tau_s > 0.0:
            raise ValueError(f"motor time constant {tau_s!r}: expected > 0")
        self.tau_s, self.period_s = tau_s, period_s
        self.decay = math.exp(-period_s / tau_s)
        self.head1, self.tail1 = _weights(1.0 / tau_s, period_s)
        self.head2, self.tail2 = _weights(2.0 / tau_s, period_s)
        self.omega = [0.0, 0.0, 0.0, 0.0]
        self.cmd = [0.0, 0.0, 0.0, 0.0]      # the last interval's command

    def take_state(self, other: "MotorModel") -> None:
        self.omega = list(other.omega)
        self.cmd = list(other.cmd)

    def interval(self, cmd: Sequence[float]) -> tuple[list[float], list[float]]:
        """The rotors' (head, tail) means of omega^2 over the interval ``cmd`` is held for; advances the model."""
        head, tail = [], []
        for i, c in enumerate(cmd):
            dl = self.omega[i] - c
            cc, cd, dd = c * c, 2.0 * c * dl, dl * dl
            head.append(cc + cd * self.head1 + dd * self.head2)
            tail.append(cc + cd * self.tail1 + dd * self.tail2)
            self.omega[i] = c + dl * self.decay
        self.cmd = list(cmd)
        return head, tail

    def keep_command(self, intervals: int) -> None:
        """The last command kept for ``intervals`` more intervals (samples the loop did not run on:
        the rotors kept it): advances the model without an interval's means."""
        fade = self.decay ** intervals
        for i, c in enumerate(self.cmd):
            self.omega[i] = c + (self.omega[i] - c) * fade
