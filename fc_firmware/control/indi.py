"""INDI tilt control for one axis (ATT_MODE 4): incremental nonlinear dynamic inversion.

Smeur, Chu and de Croon, "Adaptive incremental nonlinear dynamic inversion for attitude control of
micro air vehicles", JGCD 39(3), 2016; the behaviour of Paparazzi's ``stabilization_indi_simple``.
Rather than inverting a model of the whole plant, the law measures the angular acceleration and
commands only the increment of the input that changes it by what the outer loop asks for:

    nu      = INDI_ATT_K (ref - angle) - INDI_RATE_K rate          (angular-acceleration reference)
    u       = u_f + (nu - rate_dot_f) / G,                          |u| <= ATT_U_MAX

with G = L / J (J: ATT_J_X / ATT_J_Y, the design inertia) the control effectiveness, rate_dot_f
the derivative of the low-pass-filtered rate and u_f the *modelled actuator state*, filtered by
the same low-pass so the two are synchronised: over each sample interval the actuators deliver a
first-order lag (INDI_ACT_TAU_S) of the input the mixer achieved, and the rate's change over the
interval is T G times that interval's mean. With G right and a linear plant the filter cancels
(u = nu / G exactly); with a wrong G (another inertia) the increment still drives the measured
acceleration to nu, through a loop whose speed the filter and the actuators set: the law is
insensitive to the inertia without estimating it. The achieved input (after the mixer's limits)
feeds the actuator model, so a saturated axis does not wind up.

The defaults place the outer loop's double pole at 0.9 (T = 10 ms) on the inverted plant
(the double integrator in angular acceleration): INDI_ATT_K = (1 - p)^2 / T^2, INDI_RATE_K =
(1 - p)(3 + p) / (2 T) (docs/control.md).
"""
from __future__ import annotations

import math
from typing import NamedTuple

from fc_firmware.control.filters import SecondOrderLowPass
from fc_firmware.parameters.params import Param, ParamGroup

PARAMS = ParamGroup("INDI", [
    Param("INDI_ATT_K", 100.0, 0.0, 1e5, "1/s^2", "angular-acceleration reference per rad of tilt error (ATT_MODE 4)"),
    Param("INDI_RATE_K", 19.5, 0.0, 1e3, "1/s", "angular-acceleration reference per rad/s of tilt rate"),
    Param("INDI_ACT_TAU_S", 0.0, 0.0, 1.0, "s", "time constant of the first-order actuator model (0: instantaneous)"),
    Param("INDI_FILT_HZ", 20.0, 0.0, 1e4, "Hz", "cutoff of the 2nd-order Butterworth on the rate and the actuator "
          "state (0: none)"),
])


def outer_gains(period_s: float, pole: float) -> tuple[float, float]:
    """(INDI_ATT_K, INDI_RATE_K) placing both poles of the inverted loop (the discrete double integrator
    in angular acceleration, held over T) at ``pole``."""
    T, c = period_s, 1.0 - pole
    return c * c / (T * T), c * (3.0 + pole) / (2.0 * T)


class IndiConfig(NamedTuple):
    period_s: float
    effectiveness: float      # G = L / J [rad/s^2 per N]
    att_k: float              # 1/s^2
    rate_k: float             # 1/s
    act_tau_s: float
    filter_hz: float
    u_max_n: float


class IndiController:
    """INDI for one tilt axis; pure, one call per loop iteration."""

    def __init__(self, cfg: IndiConfig) -> None:
        self.cfg = cfg
        self._act_decay = math.exp(-cfg.period_s / cfg.act_tau_s) if cfg.act_tau_s > 0.0 else 0.0
        self._rate_filter = SecondOrderLowPass(cfg.filter_hz, cfg.period_s)
        self._act_filter = SecondOrderLowPass(cfg.filter_hz, cfg.period_s)
        self.actuator_n = 0.0     # the modelled actuator state at the sample [N]
        self._act_filter_out = 0.0
        self._rate_f_prev: float | None = None
        self.rate_dot_f = 0.0     # the filtered angular acceleration [rad/s^2]
        self.nu = 0.0             # the angular-acceleration reference [rad/s^2]

    def reset(self, u_n: float = 0.0, rate_rad_s: float | None = None) -> None:
        """Actuators and filters at rest at ``u_n`` (and the rate, if given: no derivative kick)."""
        self.actuator_n = self._act_filter_out = u_n
        self._act_filter.reset(u_n)
        if rate_rad_s is None:
            self._rate_f_prev = None
        else:
            self._rate_filter.reset(rate_rad_s)
            self._rate_f_prev = rate_rad_s

    def take_state(self, other: "IndiController") -> None:
        """Continue from ``other``'s actuator state and filter outputs (retuning in flight)."""
        self.actuator_n = other.actuator_n
        self._act_filter.reset(other._act_filter_out)
        self._act_filter_out = other._act_filter_out
        self._rate_f_prev = other._rate_f_prev
        if other._rate_f_prev is not None:
            self._rate_filter.reset(other._rate_f_prev)

    def _actuator_mean(self, u_cmd_n: float) -> float:
        """Advance the actuator model over one interval with ``u_cmd_n`` held; its mean over the interval."""
        a, c, tau = self._act_decay, u_cmd_n, self.cfg.act_tau_s
        start = self.actuator_n
        self.actuator_n = c + (start - c) * a
        if tau <= 0.0:
            return c
        return c + (start - c) * (tau / self.cfg.period_s) * (1.0 - a)

    def update(self, ref_rad: float, angle_rad: float, rate_rad_s: float, u_achieved_prev_n: float) -> float:
        """u [N] for this sample; ``u_achieved_prev_n``: what the mixer achieved of the last output."""
        cfg = self.cfg
        u_f = self._act_filter_out = self._act_filter.update(self._actuator_mean(u_achieved_prev_n))
        if self._rate_f_prev is None:
            self._rate_filter.reset(rate_rad_s)
            self._rate_f_prev = rate_rad_s
        rate_f = self._rate_filter.update(rate_rad_s)
        self.rate_dot_f = (rate_f - self._rate_f_prev) / cfg.period_s
        self._rate_f_prev = rate_f
        self.nu = cfg.att_k * (ref_rad - angle_rad) - cfg.rate_k * rate_rad_s
        u = u_f + (self.nu - self.rate_dot_f) / cfg.effectiveness
        return min(max(u, -cfg.u_max_n), cfg.u_max_n)
