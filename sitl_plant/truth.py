"""The state sent in HIL_STATE_QUATERNION: the ground truth, plus the optional legacy noise of
the truth mode (the firmware's control input today, and the paper's figures).

The flat ``[sensors]`` keys ``gyro_noise_rad_s``, ``gyro_bias_rad_s``, ``accel_noise_m_s2``,
``accel_bias_m_s2``, ``attitude_noise_rad`` and ``position_noise_m`` act on this state only
(body rates; NED accelerations xacc..zacc; attitude; position), drawn from the generator
``default_rng(seed)`` in this fixed order per sample: gyro (3), accelerometer (3), attitude (3),
position (3), each only when its standard deviation is not zero. Their values and their draws
are those of every earlier version, so logs of existing scenarios stay byte-identical; the
realistic sensor models (HIL_SENSOR, HIL_GPS) draw from streams of their own
(:mod:`sitl_plant.noise`). All six default to 0: the exact truth.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple, Sequence

import numpy as np

from sitl_plant.model import PX, PY, PZ, Q0, Q1, Q2, Q3, VX, VY, VZ, WX, WY, WZ
from sitl_plant.schema import Key

KEYS: list[Key] = [Key("gyro_noise_rad_s", float, 0, 10, unit="rad/s", desc="HIL_STATE_QUATERNION body rates: white noise std"),
        Key("gyro_bias_rad_s", float, -10, 10, length=3, unit="rad/s", desc="HIL_STATE_QUATERNION body rates: bias"),
        Key("accel_noise_m_s2", float, 0, 100, unit="m/s^2", desc="HIL_STATE_QUATERNION xacc..zacc: white noise std"),
        Key("accel_bias_m_s2", float, -100, 100, length=3, unit="m/s^2", desc="HIL_STATE_QUATERNION xacc..zacc: bias"),
        Key("attitude_noise_rad", float, 0, 1, unit="rad", desc="HIL_STATE_QUATERNION attitude: small-rotation noise std"),
        Key("position_noise_m", float, 0, 100, unit="m", desc="HIL_STATE_QUATERNION lat/lon/alt: NED noise std")]


_ZEROS = (0.0, 0.0, 0.0)


class TruthState(NamedTuple):       # one per sample: a light immutable tuple
    q: tuple[float, ...]                   # attitude quaternion (q0 scalar), body -> NED
    rates_rad_s: tuple[float, ...]         # body (x, y, z)
    position_ned_m: tuple[float, ...]
    velocity_ned_m_s: tuple[float, ...]
    accel_ned_m_s2: tuple[float, ...]


def _quat_mul(a, b):
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3, a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1, a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


class TruthNoise:
    """The true state with the legacy noise; seeded, so runs are reproducible."""

    def __init__(self, config: dict[str, Any], seed: int) -> None:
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
            return _ZEROS
        return self._rng.normal(0.0, std, n).tolist()

    def measure(self, x: Sequence[float], xdot: Sequence[float]) -> TruthState:
        # scalar arithmetic in the order of every earlier version (w + b + n): the same float results
        gn = self._noise(self.gyro_noise, 3)
        an = self._noise(self.accel_noise, 3)
        gb, ab = self.gyro_bias, self.accel_bias
        rates = (x[WX] + gb[0] + gn[0], x[WY] + gb[1] + gn[1], x[WZ] + gb[2] + gn[2])
        acc = (xdot[VX] + ab[0] + an[0], xdot[VY] + ab[1] + an[1], xdot[VZ] + ab[2] + an[2])
        q = (x[Q0], x[Q1], x[Q2], x[Q3])
        if self.att_noise:
            rx, ry, rz = self._noise(self.att_noise, 3)  # small body rotation, first order
            dq = (1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
            qm = _quat_mul(q, dq)
            n = math.sqrt(sum(c * c for c in qm))
            q = tuple(c / n for c in qm)
        pn = self._noise(self.pos_noise, 3)
        return TruthState(q, rates, (x[PX] + pn[0], x[PY] + pn[1], x[PZ] + pn[2]), (x[VX], x[VY], x[VZ]), acc)
