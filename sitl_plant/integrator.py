"""Fixed-step integration of the model: classic RK4 with sub-steps, quaternion renormalised."""
from __future__ import annotations

import math
from typing import Sequence

from sitl_plant.model import Q0, Q3, PlantParams, derivative


def rk4_step(x: list[float], h: float, u: Sequence[float], p: PlantParams, torque: Sequence[float]) -> list[float]:
    """One classic Runge-Kutta step of length ``h`` [s] with inputs held (zero-order hold)."""
    k1 = derivative(x, u, p, torque)
    k2 = derivative([xi + 0.5 * h * ki for xi, ki in zip(x, k1)], u, p, torque)
    k3 = derivative([xi + 0.5 * h * ki for xi, ki in zip(x, k2)], u, p, torque)
    k4 = derivative([xi + h * ki for xi, ki in zip(x, k3)], u, p, torque)
    h6 = h / 6.0
    return [xi + h6 * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]


def rk4_step_varying(x: list[float], h: float, u0: Sequence[float], u_mid: Sequence[float], u1: Sequence[float],
                     p: PlantParams, torque: Sequence[float]) -> list[float]:
    """One classic Runge-Kutta step with the inputs known at the stage times t, t + h/2, t + h
    (lagging motors: the inputs change within the step)."""
    k1 = derivative(x, u0, p, torque)
    k2 = derivative([xi + 0.5 * h * ki for xi, ki in zip(x, k1)], u_mid, p, torque)
    k3 = derivative([xi + 0.5 * h * ki for xi, ki in zip(x, k2)], u_mid, p, torque)
    k4 = derivative([xi + h * ki for xi, ki in zip(x, k3)], u1, p, torque)
    h6 = h / 6.0
    return [xi + h6 * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]


def normalise_quaternion(x: list[float]) -> None:
    """Renormalise the quaternion part of the state in place (errata 4)."""
    n = math.sqrt(sum(v * v for v in x[Q0:Q3 + 1]))
    for i in range(Q0, Q3 + 1):
        x[i] /= n


def integrate(x: list[float], period_s: float, substeps: int, u: Sequence[float], p: PlantParams,
              torque: Sequence[float] = (0.0, 0.0, 0.0)) -> list[float]:
    """Advance the state by one sample period in ``substeps`` RK4 steps, renormalising after each."""
    h = period_s / substeps
    for _ in range(substeps):
        x = rk4_step(x, h, u, p, torque)
        normalise_quaternion(x)
    return x
