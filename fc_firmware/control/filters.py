"""First-order discrete filters (pure): the PT1 prefilters and the PDT1 height controller."""
from __future__ import annotations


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
