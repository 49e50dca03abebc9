"""Yaw-rate controller (paper footnote 2): gain k_p = 0.1 on the prefiltered yaw-rate error; output u4 [N m]."""
from __future__ import annotations

from fc_firmware.control.filters import pt1_prefilter
from fc_firmware.parameters.params import Param, ParamGroup

PARAMS = ParamGroup("YAW", [
    Param("YAW_KP", 0.1, 0.0, 10.0, "N m s/rad", "yaw-rate gain k_p"),
    Param("YAW_PF_POLE", 0.98, 0.0, 0.9999, "", "pole of the PT1 yaw-rate prefilter"),
    Param("YAW_U4_MAX", 0.05, 0.001, 1.0, "N m", "limit of u4 (footnote 2: 0.05 N m)"),
])


class YawRateController:
    def __init__(self, kp: float, prefilter_pole: float, u4_max_nm: float) -> None:
        self.kp = kp
        self.prefilter = pt1_prefilter(prefilter_pole)
        self.u4_max_nm = u4_max_nm

    def take_state(self, other: "YawRateController") -> None:
        self.prefilter.take_state(other.prefilter)

    def update(self, rate_ref_rad_s: float, rate_rad_s: float) -> float:
        """u4 [N m] from the yaw-rate reference and the Euler yaw rate psi_dot (eq. 6)."""
        u4 = self.kp * (self.prefilter.update(rate_ref_rad_s) - rate_rad_s)
        return min(max(u4, -self.u4_max_nm), self.u4_max_nm)
