"""DESCEND: the landing without a height estimate (pure, simulation time).

As PX4's Descend flight task (``FlightTaskDescend``), flown when the height estimate is invalid in
the air (the commander's failsafe, :mod:`fc_firmware.commander.transitions`), the horizontal
position uncontrolled and the attitude level (or the operator's tilt while sticks come in), the
heading kept; the invalid height is never used:

* with a vertical velocity estimate: the vertical velocity loop descends at MPC_LAND_SPEED (the
  land detector's usual stages, the touchdown thrust of AUTO.LAND);
* without one (the height and the vertical speed come from the same barometer-aided axis here, so
  this is the usual case): a constant thrust slightly below hover, the one PX4 commands through
  its constant downward acceleration of DESCEND_ACC_M_S2 (0.3 m/s^2: thrust = hover x (1 - 0.3 / g),
  0.97 of hover; PX4 has no parameter for it), so the vehicle sinks ever faster (PX4's "crash
  landing", 1.7 m/s after 5 m) but never drops: the thrust stays far above half the hover thrust.

Touchdown without a vertical speed (PX4's land detector has none: its "accelerometer based check
for vertical movement" is a TODO): the ground is what stops the commanded acceleration. The
vertical acceleration measured by the accelerometer (NED, gravity removed, the estimator's bias
removed), low-passed over ACC_FILTER_S, reads about DESCEND_ACC_M_S2 while the vehicle sinks and 0
(after the impact's deceleration) once the ground holds it. Once the descent was seen (the
measured acceleration at least REST_FRACTION of the commanded one), a measured acceleration below
that for REST_CONFIRM_US is a touchdown: the thrust goes to the touchdown level (``touchdown_ratio``
of hover, as AUTO.LAND's at ground contact), and back to the descent at once if the vehicle then
accelerates downward (it was not the ground). The land detector then confirms the landing from
the minimal thrust and no rotation, for the longer time PX4 takes without a vertical speed
(:mod:`fc_firmware.land_detector.land_detector`), and the commander disarms after COM_DISARM_LAND.
Limits: drag slows the acceleration too, so a blind descent long enough to reach the drag's
terminal speed (tens of metres with RotorPy-like drag) would be taken for a touchdown.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from fc_firmware.control.position import Setpoint
from fc_firmware.setpoints.types import TiltSetpoint
from simlink.gravity import GRAVITY_M_S2

NAN = math.nan
DESCEND_ACC_M_S2 = 0.3        # PX4 FlightTaskDescend without a vertical velocity: this downward acceleration
ACC_FILTER_S = 0.1            # time constant of the measured vertical acceleration's low-pass filter
REST_FRACTION = 0.5           # measured below this fraction of DESCEND_ACC_M_S2: not sinking as commanded
REST_CONFIRM_US = 300_000     # ... for this long: the ground holds the vehicle


def descent_thrust_ratio() -> float:
    """The blind descent's thrust as a fraction of hover (PX4's acceleration setpoint as a thrust)."""
    return 1.0 - DESCEND_ACC_M_S2 / GRAVITY_M_S2


class DescendCommand(NamedTuple):
    """One iteration of DESCEND: a vertical velocity setpoint for the position loops (``velocity``
    set, flown with ``tilt``) or a thrust for the inner loop (``attitude``)."""

    velocity: Setpoint | None
    tilt: tuple[float, float]
    attitude: TiltSetpoint | None
    touched_down: bool                 # the blind descent's touchdown (the thrust at the touchdown level)


class Descend:
    """The DESCEND task; :meth:`reset` when the mode is entered, :meth:`update` once per iteration."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._acc_m_s2 = NAN           # the filtered measured vertical acceleration (NED, down positive)
        self._sinking = False          # the commanded acceleration was seen
        self._rest_since_us: int | None = None
        self.touched_down = False

    def update(self, now_us: int, dt: float, land_speed_m_s: float, vz_valid: bool, accel_down_m_s2: float,
               sticks: TiltSetpoint, hover_n: float, touchdown_ratio: float) -> DescendCommand:
        """The command at ``now_us``: ``vz_valid`` whether a vertical velocity is known,
        ``accel_down_m_s2`` the measured vertical acceleration (NaN: unknown), ``sticks`` the
        operator's tilt and yaw rate (level and 0 without sticks), ``hover_n`` the hover thrust."""
        tilt = (sticks.roll_rad, sticks.pitch_rad)
        if vz_valid:
            self.reset()
            sp = Setpoint((NAN, NAN, NAN), (NAN, NAN, land_speed_m_s), (0.0, 0.0, NAN), NAN, sticks.yaw_rate_rad_s)
            return DescendCommand(sp, tilt, None, False)
        self._watch(now_us, dt, accel_down_m_s2)
        ratio = touchdown_ratio if self.touched_down else descent_thrust_ratio()
        sp_att = TiltSetpoint(sticks.roll_rad, sticks.pitch_rad, sticks.yaw_rate_rad_s, 0.0, ratio * hover_n)
        return DescendCommand(None, tilt, sp_att, self.touched_down)

    def _watch(self, now_us: int, dt: float, accel_down_m_s2: float) -> None:
        """Follow the measured acceleration: sinking as commanded, or held by the ground."""
        if not math.isfinite(accel_down_m_s2):
            self._rest_since_us, self.touched_down = None, False     # unknown: keep descending
            return
        a = self._acc_m_s2
        self._acc_m_s2 = accel_down_m_s2 if not math.isfinite(a) else a + (accel_down_m_s2 - a) * dt / (ACC_FILTER_S + dt)
        sinking = self._acc_m_s2 >= REST_FRACTION * DESCEND_ACC_M_S2
        if sinking:
            self._sinking = True
            self._rest_since_us, self.touched_down = None, False
        elif self._sinking:
            if self._rest_since_us is None:
                self._rest_since_us = now_us
            self.touched_down = now_us - self._rest_since_us >= REST_CONFIRM_US
