"""Onboard reference generator: steps, square waves and sine sweeps on roll and pitch.

A pure function of simulation time (integer us), so lockstep runs are exactly
reproducible. Started and stopped by parameter (REF_MODE) or command.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from fc_firmware.parameters.params import Param, ParamGroup

OFF, STEP, SQUARE, SWEEP = 0, 1, 2, 3
AXIS_ROLL, AXIS_PITCH = 1, 2

PARAMS = ParamGroup("REF", [
    Param("REF_MODE", 0, 0, 3, "", "onboard reference: 0 off, 1 step, 2 square wave, 3 sine sweep", integer=True),
    Param("REF_AXES", 3, 1, 3, "", "axes the reference drives: bit 0 roll, bit 1 pitch", integer=True),
    Param("REF_AMP_DEG", 5.0, -45.0, 45.0, "deg", "amplitude of step, square wave and sweep"),
    Param("REF_PERIOD_S", 2.0, 0.02, 100.0, "s", "square-wave period (half up, half down)"),
    Param("REF_START_S", 0.0, 0.0, 1e6, "s", "simulation time the reference starts at"),
    Param("REF_F0_HZ", 0.1, 0.001, 50.0, "Hz", "sweep start frequency"),
    Param("REF_F1_HZ", 5.0, 0.001, 50.0, "Hz", "sweep end frequency"),
    Param("REF_SWEEP_S", 20.0, 0.1, 1e4, "s", "sweep duration (linear chirp, then stops)"),
])


@dataclass(frozen=True)
class ReferenceGenerator:
    mode: int = OFF
    axes: int = AXIS_ROLL | AXIS_PITCH
    amplitude_rad: float = math.radians(5.0)
    period_us: int = 2_000_000
    start_us: int = 0
    f0_hz: float = 0.1
    f1_hz: float = 5.0
    sweep_us: int = 20_000_000

    @classmethod
    def from_params(cls, p) -> "ReferenceGenerator":
        return cls(mode=int(p["REF_MODE"]), axes=int(p["REF_AXES"]),
                   amplitude_rad=math.radians(p["REF_AMP_DEG"]),
                   period_us=round(p["REF_PERIOD_S"] * 1e6), start_us=round(p["REF_START_S"] * 1e6),
                   f0_hz=p["REF_F0_HZ"], f1_hz=p["REF_F1_HZ"], sweep_us=round(p["REF_SWEEP_S"] * 1e6))

    def value(self, time_us: int) -> float:
        """Scalar reference [rad] at ``time_us``; 0 before the start and when off."""
        dt_us = time_us - self.start_us
        if self.mode == OFF or dt_us < 0:
            return 0.0
        if self.mode == STEP:
            return self.amplitude_rad
        if self.mode == SQUARE:   # first half period up, second half down (integer arithmetic)
            return self.amplitude_rad if (2 * (dt_us % self.period_us)) < self.period_us else -self.amplitude_rad
        if dt_us >= self.sweep_us:
            return 0.0
        t = dt_us * 1e-6         # linear chirp: phase = 2 pi (f0 t + (f1 - f0) t^2 / 2 T)
        rate = (self.f1_hz - self.f0_hz) / (self.sweep_us * 1e-6)
        return self.amplitude_rad * math.sin(2.0 * math.pi * (self.f0_hz * t + 0.5 * rate * t * t))

    def roll_pitch(self, time_us: int) -> tuple[float, float]:
        r = self.value(time_us)
        return (r if self.axes & AXIS_ROLL else 0.0, r if self.axes & AXIS_PITCH else 0.0)
