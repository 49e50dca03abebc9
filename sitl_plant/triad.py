"""Three-axis sensor errors (gyroscope, accelerometer, magnetometer), as PX4's Gazebo sensor plugins.

Per axis, at every sample of period dt (PX4-SITL_gazebo-classic ``gazebo_imu_plugin.cpp``
``addNoise``, the same model in ``gazebo_magnetometer_plugin.cpp``):

    b[k]  = phi b[k-1] + sigma_bd w1        phi = exp(-dt / tau),
                                             sigma_bd = sigma_b sqrt(tau / 2 (1 - exp(-2 dt / tau)))
    m[k]  = clip(s true + b_on + step + b[k] + sigma_d w2, -range, range)     sigma_d = N / sqrt(dt)

with w1, w2 independent standard normal draws; N the white-noise density [unit/sqrt(Hz)] (so the
white noise's standard deviation is N sqrt(sample rate)); sigma_b the bias random walk
[unit/s/sqrt(Hz)] and tau its correlation time (a first-order Gauss-Markov bias, exactly
discretised [Maybeck 4-114]; tau = 0 here means no decay, a pure random walk: sigma_bd = sigma_b
sqrt(dt)); b_on the turn-on bias, one draw of standard deviation ``turn_on_bias_sigma`` per axis
at start; s the scale factor; step the sum of bias steps from scenario events; ``range`` the
full scale the reading saturates at. Pure scalar maths on plain floats (no I/O, no clocks).

Faults (:data:`FAULTS`, a sensor's ``*_fault`` event, or an injected failure): ``stuck`` repeats
the last reading; ``off`` the sensor delivers no reading (:attr:`Triad.off`: the HIL_SENSOR marks
its fields not updated; the value is the last one); ``none`` works again. A faulty sensor still
draws its row of noise every sample, so a fault does not shift the noise of later readings.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from sitl_plant.noise import NormalRows

FAULTS = ("none", "stuck", "off")

class TriadErrors(NamedTuple):
    noise_density: float                  # N [unit/sqrt(Hz)]
    random_walk: float                    # sigma_b [unit/s/sqrt(Hz)]
    bias_correlation_time_s: float        # tau [s]; 0: pure random walk
    turn_on_bias_sigma: float             # [unit]
    scale_factor: tuple[float, float, float]
    range: float                          # full scale [unit] (math.inf: none)


class Triad:
    """One three-axis sensor: call :meth:`measure` once per sample with the true vector."""

    def __init__(self, errors: TriadErrors, period_s: float, rows: NormalRows) -> None:
        if rows.width != 6:
            raise ValueError("a triad takes rows of 6 draws (3 bias steps, 3 white noise)")
        self._rows = rows
        self.sigma_white = errors.noise_density / math.sqrt(period_s)
        tau = errors.bias_correlation_time_s
        if tau > 0.0:
            self.phi = math.exp(-period_s / tau)
            self.sigma_bias_step = errors.random_walk * math.sqrt(tau / 2.0 * -math.expm1(-2.0 * period_s / tau))
        else:
            self.phi = 1.0
            self.sigma_bias_step = errors.random_walk * math.sqrt(period_s)
        self.scale = errors.scale_factor
        self.range = errors.range
        sigma_on = errors.turn_on_bias_sigma
        self.turn_on_bias = tuple(sigma_on * w for w in rows.draws(3))
        self.offset = list(self.turn_on_bias)          # turn-on bias plus the bias steps of events
        self.walk = [0.0, 0.0, 0.0]                    # the Gauss-Markov bias b[k]
        self.fault = "none"                            # one of FAULTS
        self.last: tuple[float, float, float] = (math.nan, math.nan, math.nan)   # the last reading delivered

    @property
    def off(self) -> bool:
        """No reading delivered (fault ``off``)."""
        return self.fault == "off"

    @property
    def bias(self) -> tuple[float, float, float]:
        """The total bias of the last sample (turn-on + steps + random walk), without the white noise."""
        o, b = self.offset, self.walk
        return (o[0] + b[0], o[1] + b[1], o[2] + b[2])

    def step_bias(self, step: tuple[float, float, float]) -> None:
        """Add a constant bias step (a fault event)."""
        for i in range(3):
            self.offset[i] += step[i]

    def measure(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """The reading of true vector (x, y, z): one sample (one row of draws)."""
        w = self._rows.next()
        b, o, s = self.walk, self.offset, self.scale
        phi, sb, sw, r = self.phi, self.sigma_bias_step, self.sigma_white, self.range
        b0 = b[0] = phi * b[0] + sb * w[0]
        b1 = b[1] = phi * b[1] + sb * w[1]
        b2 = b[2] = phi * b[2] + sb * w[2]
        mx = s[0] * x + o[0] + b0 + sw * w[3]
        my = s[1] * y + o[1] + b1 + sw * w[4]
        mz = s[2] * z + o[2] + b2 + sw * w[5]
        if self.fault != "none":              # stuck or off: the last reading delivered again
            return self.last
        self.last = (r if mx > r else -r if mx < -r else mx,
                     r if my > r else -r if my < -r else my,
                     r if mz > r else -r if mz < -r else mz)
        return self.last
