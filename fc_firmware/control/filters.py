"""Discrete filters (pure): the PT1 prefilters, the PDT1 height controller, the INDI low-pass."""
from __future__ import annotations

import math


class FirstOrderFilter:
    """y(k) = pole*y(k-1) + b0*x(k) + b1*x(k-1), i.e. F(z) = (b0 z + b1) / (z - pole)."""

    def __init__(self, b0: float, b1: float, pole: float) -> None:
        self.b0, self.b1, self.pole = b0, b1, pole
        self.x_prev = 0.0
        self.y = 0.0

    def reset(self, value: float = 0.0) -> None:
        """Set the filter to its steady state for a constant input ``value``."""
        self.x_prev = value
        dc = (self.b0 + self.b1) / (1.0 - self.pole)
        self.y = dc * value

    def take_state(self, other: "FirstOrderFilter") -> None:
        """Continue from ``other``'s state with this filter's coefficients (retuning in flight)."""
        self.x_prev, self.y = other.x_prev, other.y

    def update(self, x: float) -> float:
        self.y = self.pole * self.y + self.b0 * x + self.b1 * self.x_prev
        self.x_prev = x
        return self.y


def pt1_prefilter(pole: float) -> FirstOrderFilter:
    """Unit-gain PT1 prefilter V(z) = (1 - pole) z / (z - pole); footnote 2 uses 0.02 z / (z - 0.98)."""
    return FirstOrderFilter(1.0 - pole, 0.0, pole)


def pdt1(gain: float, zero: float, pole: float) -> FirstOrderFilter:
    """PDT1 G(z) = gain (z - zero) / (z - pole); footnote 2 height: -70 (z - 0.99) / (z - 0.7)."""
    return FirstOrderFilter(gain, -gain * zero, pole)


class SecondOrderLowPass:
    """Second-order Butterworth low-pass (bilinear transform, cutoff pre-warped), unit DC gain;
    cutoff 0: passes its input through. Direct form II transposed."""

    def __init__(self, cutoff_hz: float, period_s: float) -> None:
        self.passthrough = cutoff_hz <= 0.0
        if self.passthrough:
            self.b, self.a = (1.0, 0.0, 0.0), (0.0, 0.0)
        else:
            k = math.tan(math.pi * cutoff_hz * period_s)      # pre-warped analogue cutoff, times T/2
            q = math.sqrt(2.0)
            norm = 1.0 / (1.0 + q * k + k * k)
            b0 = k * k * norm
            self.b = (b0, 2.0 * b0, b0)
            self.a = (2.0 * (k * k - 1.0) * norm, (1.0 - q * k + k * k) * norm)
        self.s1 = self.s2 = 0.0

    def reset(self, value: float) -> None:
        """The steady state for a constant input ``value``."""
        b0, b1, b2 = self.b
        a1, a2 = self.a
        self.s1 = value * (1.0 - b0)
        self.s2 = value * (b2 - a2)

    def update(self, x: float) -> float:
        b0, b1, b2 = self.b
        a1, a2 = self.a
        y = b0 * x + self.s1
        self.s1 = b1 * x - a1 * y + self.s2
        self.s2 = b2 * x - a2 * y
        return y
