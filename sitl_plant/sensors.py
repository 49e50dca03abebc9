"""Sensor models: body-frame gyro, accelerometer (specific force), magnetometer, and the measured
attitude and position sent in HIL_STATE_QUATERNION. Optional seeded Gaussian noise and bias.
The barometer (pressure, pressure altitude, temperature) follows from the measured position's altitude
above sea level (``hil_link.sample_messages``, ISA model in ``atmosphere``).
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from simlink.rotation import rotation_matrix

from sitl_plant.model import PX, PZ, Q0, Q3, VX, VZ, WX, WZ

#: Earth field in NED [gauss] (roughly central Europe)
MAG_NED_GAUSS = (0.21, 0.015, 0.43)


class Measurement(NamedTuple):       # one per sample: a light immutable tuple
    gyro_rad_s: tuple[float, ...]          # body (x, y, z)
    accel_m_s2: tuple[float, ...]          # specific force, body
    mag_gauss: tuple[float, ...]           # body
    q: tuple[float, ...]                   # attitude quaternion (q0 scalar), body -> NED
    position_ned_m: tuple[float, ...]
    velocity_ned_m_s: tuple[float, ...]
    accel_ned_m_s2: tuple[float, ...]


def _body(R, v):
    """R^T v: inertial vector into the body frame."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    x, y, z = v
    return (r00 * x + r10 * y + r20 * z, r01 * x + r11 * y + r21 * z, r02 * x + r12 * y + r22 * z)


def _quat_mul(a, b):
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3, a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1, a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


class Sensors:
    """Measures the true state; noise from a seeded generator, so runs are reproducible."""

    def __init__(self, config: dict, seed: int) -> None:
        self.gyro_noise = float(config.get("gyro_noise_rad_s", 0.0))
        self.gyro_bias = tuple(float(c) for c in config.get("gyro_bias_rad_s", (0.0, 0.0, 0.0)))
        self.accel_noise = float(config.get("accel_noise_m_s2", 0.0))
        self.accel_bias = tuple(float(c) for c in config.get("accel_bias_m_s2", (0.0, 0.0, 0.0)))
        self.att_noise = float(config.get("attitude_noise_rad", 0.0))
        self.pos_noise = float(config.get("position_noise_m", 0.0))
        self.noisy = any((self.gyro_noise, self.accel_noise, self.att_noise, self.pos_noise))
        self._rng = np.random.default_rng(seed)

    def _noise(self, std: float, n: int) -> Sequence[float]:
        if std == 0.0:
            return (0.0,) * n
        return self._rng.normal(0.0, std, n).tolist()

    def measure(self, x: Sequence[float], xdot: Sequence[float], gravity_m_s2: float) -> Measurement:
        q = tuple(x[Q0:Q3 + 1])
        R = rotation_matrix(*q)
        acc_ned = tuple(xdot[VX:VZ + 1])
        specific = _body(R, (acc_ned[0], acc_ned[1], acc_ned[2] - gravity_m_s2))
        gn = self._noise(self.gyro_noise, 3)
        an = self._noise(self.accel_noise, 3)
        gyro = tuple(w + b + n for w, b, n in zip(x[WX:WZ + 1], self.gyro_bias, gn))
        accel = tuple(f + b + n for f, b, n in zip(specific, self.accel_bias, an))
        if self.att_noise:
            rx, ry, rz = self._noise(self.att_noise, 3)  # small body rotation, first order
            dq = (1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
            qm = _quat_mul(q, dq)
            n = math.sqrt(sum(c * c for c in qm))
            q = tuple(c / n for c in qm)
        pos = tuple(p + n for p, n in zip(x[PX:PZ + 1], self._noise(self.pos_noise, 3)))
        return Measurement(gyro_rad_s=gyro, accel_m_s2=accel, mag_gauss=_body(R, MAG_NED_GAUSS),
                           q=q, position_ned_m=pos, velocity_ned_m_s=tuple(x[VX:VZ + 1]), accel_ned_m_s2=acc_ned)
