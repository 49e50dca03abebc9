"""Height controller (paper footnote 2): PDT1 on the height error, PT1 prefilter, weight compensation.

z points down (errata 4), so the controller acts on e = z_s - z in NED and

    u1 = m g + G_z(z) e,    G_z(z) = -70 (z - 0.99) / (z - 0.7),    z_s filtered by V_z(z) = 0.02 z / (z - 0.98).

The negative gain is right: a reference below the vehicle (e > 0) lowers the thrust.

The loop holds a height, it does not stop a climb: taking over from the position loops while the
vehicle still moves vertically, its error grows at once and the PDT1's derivative cuts the thrust
(from a 1.7 m/s climb to 0.35 x hover). :class:`HeightLock` decides when it may take over.
"""
from __future__ import annotations

from fc_firmware.control.filters import pdt1, pt1_prefilter
from fc_firmware.parameters.params import Param, ParamGroup

PARAMS = ParamGroup("HGT", [
    Param("HGT_GAIN", -70.0, -1000.0, 0.0, "N/m", "PDT1 gain of G_z (negative with z down)"),
    Param("HGT_ZERO", 0.99, 0.0, 0.9999, "", "PDT1 zero of G_z"),
    Param("HGT_POLE", 0.7, 0.0, 0.9999, "", "PDT1 pole of G_z"),
    Param("HGT_PF_POLE", 0.98, 0.0, 0.9999, "", "pole of the PT1 height prefilter V_z"),
    Param("HGT_U1_MIN", 1.0, 0.0, 50.0, "N", "lower limit of u1 (footnote 2: 1 N)"),
    Param("HGT_U1_MAX", 15.0, 0.0, 50.0, "N", "upper limit of u1 (footnote 2: 15 N)"),
    Param("HGT_SP_M", 0.0, -1000.0, 1000.0, "m", "height setpoint above the start point (up positive)"),
])


LOCK_SPEED_M_S = 0.1     # the paper's loop takes over once the vertical motion is this slow


class HeightLock:
    """Who flies the height in the modes of the paper's height loop (STABILIZED, attitude OFFBOARD):
    the loop itself once the height is *locked*, else the vertical velocity loop, which brings the
    vertical speed to the commanded climb rate along its jerk-limited ramp (deceleration within
    MPC_ACC_DOWN_MAX / MPC_ACC_UP_MAX). As PX4's altitude flight task locks the altitude only where
    its velocity smoothing has come to rest, so a hand-over from any mode is bumpless in height.
    Locked at the start (the paper's flights); released while the position loops fly (pure)."""

    def __init__(self) -> None:
        self.locked = True

    def release(self) -> None:
        """The position loops command the thrust: the next paper-loop mode starts by braking."""
        self.locked = False

    def update(self, reference_vz_m_s: float, vehicle_vz_m_s: float, climb_m_s: float, can_brake: bool) -> bool:
        """Locked now? Once the sticks ask no climb and both the velocity reference and the vehicle
        move vertically slower than LOCK_SPEED_M_S, or at once when braking is not possible
        (``can_brake`` False: no height estimate, or on the ground)."""
        if not self.locked:
            at_rest = (abs(climb_m_s) <= 1e-3 and abs(reference_vz_m_s) < LOCK_SPEED_M_S
                       and abs(vehicle_vz_m_s) < LOCK_SPEED_M_S)
            self.locked = at_rest or not can_brake
        return self.locked


class HeightController:
    """PDT1 height control with prefilter and weight force compensation; output u1 [N], clamped."""

    def __init__(self, gain: float, zero: float, pole: float, prefilter_pole: float,
                 weight_n: float, u1_min_n: float, u1_max_n: float) -> None:
        self.controller = pdt1(gain, zero, pole)
        self.prefilter = pt1_prefilter(prefilter_pole)
        self.weight_n = weight_n
        self.u1_min_n, self.u1_max_n = u1_min_n, u1_max_n

    def take_state(self, other: "HeightController") -> None:
        self.controller.take_state(other.controller)
        self.prefilter.take_state(other.prefilter)

    def start_at(self, z_m: float) -> None:
        """Bumpless start at height ``z_m`` (NED): the prefiltered reference starts there (and glides
        to the reference from there) and the PDT1 at zero error, so the next :meth:`update` commands
        the weight (hover thrust) with no derivative kick, whatever the reference."""
        self.prefilter.reset(z_m)
        self.controller.reset(0.0)

    def update(self, z_ref_m: float, z_m: float) -> float:
        """u1 [N] for NED height reference and measurement (both z, down positive)."""
        z_s = self.prefilter.update(z_ref_m)
        u1 = self.weight_n + self.controller.update(z_s - z_m)
        return min(max(u1, self.u1_min_n), self.u1_max_n)
