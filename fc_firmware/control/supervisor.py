"""Supervisor of the adaptive tilt control: falls back to the fixed controller and says why (pure).

Trips, per axis, when
  * a gain or the output is not finite (at once),
  * the raw inertia estimate lies outside [MIAC_J_MIN, MIAC_J_MAX] (MIAC), or projection holds an
    adaptive gain at its bound (MRAC), for longer than SUP_TRIP_S,
  * the tracking error |ref - angle| (MIAC) or model-following error |angle - angle_g| (MRAC)
    exceeds SUP_ERR_DEG for longer than SUP_TRIP_S, net: each sample over the limit counts up,
    each sample within it counts down (to 0), so a growing oscillation, whose error crosses
    back under the limit every half period, trips once it spends more time over the limit than
    under it (amplitude ~1.4 SUP_ERR_DEG), long before the tilt reaches its limit; a counter
    restarted at every crossing would let it grow on.
A trip latches until the mode is set again (ATT_MODE).
"""
from __future__ import annotations

import math

from fc_firmware.parameters.params import Param, ParamGroup

PARAMS = ParamGroup("SUP", [
    Param("SUP_ENABLE", 1, 0, 1, "", "1: fall back to the fixed controller when adaptation misbehaves", integer=True),
    Param("SUP_ERR_DEG", 10.0, 0.1, 180.0, "deg", "tracking-error limit of the adaptive modes"),
    Param("SUP_TRIP_S", 0.2, 0.0, 10.0, "s", "how long a limit must be exceeded before the fallback"),
])


class Supervisor:
    def __init__(self, enabled: bool, err_max_rad: float, trip_samples: int) -> None:
        self._err_count = 0
        self._est_count = 0
        self.configure(enabled, err_max_rad, trip_samples)

    def configure(self, enabled: bool, err_max_rad: float, trip_samples: int) -> None:
        """New limits; the trip counters run on (a retune must not restart the trip time)."""
        self.enabled = enabled
        self.err_max_rad = err_max_rad
        self.trip_samples = trip_samples

    def reset(self) -> None:
        self._err_count = self._est_count = 0

    def check(self, error_rad: float, estimate_in_bounds: bool, finite: bool,
              bound_text: str = "inertia estimate outside [MIAC_J_MIN, MIAC_J_MAX]") -> str | None:
        """One iteration's verdict: None, or the reason to fall back."""
        if not self.enabled:
            return None
        if not finite:
            return "non-finite gains or output"
        self._err_count = self._err_count + 1 if abs(error_rad) > self.err_max_rad else max(self._err_count - 1, 0)
        self._est_count = 0 if estimate_in_bounds else self._est_count + 1
        if self._err_count > self.trip_samples:
            return f"tracking error {math.degrees(abs(error_rad)):.1f} deg > {math.degrees(self.err_max_rad):.1f} deg"
        if self._est_count > self.trip_samples:
            return bound_text
        return None
