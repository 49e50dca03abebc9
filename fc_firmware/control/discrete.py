"""Discrete design values stated for one loop period, used at another (pure).

The paper states its loops as discrete poles and zeros for T = 10 ms (ATT_POLE 0.9, the height
loop's PDT1 and prefilter, the yaw prefilter) and MIAC's forgetting factor per sample. Flown at
another loop period T (``VEH_PERIOD_US``, e.g. 4000 us: 250 Hz, Gazebo's usual) the same numbers
per sample would be different loops (faster poles, shorter memory, larger gains). With
``VEH_DESIGN_T_US`` = T_d the values are taken as stated for T_d and mapped to the same
continuous-time ones:

    pole, zero, lambda:   p_T = p ** (T / T_d)                 (s = ln(p) / T_d kept)
    PDT1 gain:            k_T = k (1 - z)(1 - p_T) / ((1 - p)(1 - z_T))   (the DC gain kept)
    MIAC b0 = T^2 L/2J:   b0_T = b0 (T / T_d)^2                 (the same initial inertia)

``VEH_DESIGN_T_US`` = 0 (the default) takes every value per loop period as stated (ratio 1).
"""
from __future__ import annotations

from typing import Mapping

from fc_firmware.parameters.params import Param, ParamGroup

PARAMS = ParamGroup("VEH", [
    Param("VEH_DESIGN_T_US", 0, 0, 100000, "us", "period the discrete poles and zeros (ATT_POLE, HGT_*, YAW_PF_POLE) "
          "and MIAC_LAMBDA, MIAC_B0 are stated for, mapped to VEH_PERIOD_US (docs/control.md); 0: per loop period",
          integer=True),
])


def period_ratio(p: Mapping[str, float]) -> float:
    """T / T_d (1.0 when VEH_DESIGN_T_US is 0)."""
    design = p["VEH_DESIGN_T_US"]
    return 1.0 if design == 0 or design == p["VEH_PERIOD_US"] else p["VEH_PERIOD_US"] / design


def pole_at(pole: float, ratio: float) -> float:
    """A discrete pole (zero, forgetting factor) stated for T_d, at T = ratio * T_d."""
    return pole if ratio == 1.0 else pole ** ratio


def pdt1_gain_at(gain: float, zero: float, pole: float, ratio: float) -> float:
    """The gain of k (z - zero)/(z - pole) at T = ratio * T_d with its DC gain kept."""
    if ratio == 1.0:
        return gain
    return gain * (1.0 - zero) * (1.0 - pole_at(pole, ratio)) / ((1.0 - pole) * (1.0 - pole_at(zero, ratio)))
