"""The stick modes' flight tasks: MANUAL_CONTROL sticks to trajectory setpoints (pure).

As PX4's manual flight tasks, the sticks (already scaled by :mod:`fc_firmware.setpoints.attitude_targets` into a
:class:`~fc_firmware.setpoints.attitude_targets.TiltSetpoint`: tilt, yaw rate, climb rate) command

* ALTCTL: the tilt and yaw rate directly, the climb rate through the vertical velocity loop;
  with the throttle stick centred the altitude is held where it was released;
* POSCTL: a horizontal velocity in the heading frame (full stick = MPC_VEL_MANUAL), the climb
  rate and the yaw rate; with a stick centred that axis holds the position where it was released.

* the paper's height loop's modes (STABILIZED, attitude OFFBOARD), while the height is not yet
  locked (:class:`fc_firmware.control.height.HeightLock`): the tilt and yaw rate directly, the
  climb rate through the vertical velocity loop (:func:`braking_task`).

Each task returns the trajectory setpoint, the hold point to keep for the next iteration, and the
tilt to fly (ALTCTL) or None (POSCTL: the position controller's).
"""
from __future__ import annotations

import math

from fc_firmware.control.position import Setpoint, State
from fc_firmware.parameters.params import Param, ParamGroup, ParamTable
from fc_firmware.setpoints.types import TiltSetpoint

PARAMS = ParamGroup("MPC", [
    Param("MPC_VEL_MANUAL", 5.0, 1.0, 20.0, "m/s", "horizontal speed at full stick in POSCTL"),
])

NAN = math.nan
CENTRE = 1e-3        # a stick value (as a fraction of full) below this counts as centred

Hold = tuple[float, float, float]


def _vertical(sticks: TiltSetpoint, s: State, hold: Hold) -> tuple[float, float, float]:
    """(position z, velocity z, new hold z): climb while the throttle is off centre, else hold."""
    if abs(sticks.climb_m_s) > CENTRE:
        return NAN, -sticks.climb_m_s, s.position_m[2]
    z = hold[2] if math.isfinite(hold[2]) else s.position_m[2]
    return z, NAN, z


def altitude_task(p: ParamTable, s: State, sticks: TiltSetpoint, hold: Hold
                  ) -> tuple[Setpoint, Hold, tuple[float, float] | None]:
    z, vz, hz = _vertical(sticks, s, hold)
    sp = Setpoint((NAN, NAN, z), (NAN, NAN, vz), (0.0, 0.0, NAN), NAN, sticks.yaw_rate_rad_s)
    return sp, (NAN, NAN, hz), (sticks.roll_rad, sticks.pitch_rad)


def position_task(p: ParamTable, s: State, sticks: TiltSetpoint, hold: Hold
                  ) -> tuple[Setpoint, Hold, tuple[float, float] | None]:
    z, vz, hz = _vertical(sticks, s, hold)
    tilt_full = math.radians(p["SP_MAN_TILT"])
    fwd = -sticks.pitch_rad / tilt_full * p["MPC_VEL_MANUAL"]       # stick forward = nose down = forward
    right = sticks.roll_rad / tilt_full * p["MPC_VEL_MANUAL"]
    if math.hypot(fwd, right) > CENTRE * p["MPC_VEL_MANUAL"]:
        c, sn = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
        vel = (c * fwd - sn * right, sn * fwd + c * right)
        sp = Setpoint((NAN, NAN, z), (vel[0], vel[1], vz), yaw_rate_rad_s=sticks.yaw_rate_rad_s)
        return sp, (s.position_m[0], s.position_m[1], hz), None
    hx, hy = (hold[0], hold[1]) if math.isfinite(hold[0]) and math.isfinite(hold[1]) else s.position_m[:2]
    sp = Setpoint((hx, hy, z), (NAN, NAN, vz), yaw_rate_rad_s=sticks.yaw_rate_rad_s)
    return sp, (hx, hy, hz), None


def braking_task(sp: TiltSetpoint) -> tuple[Setpoint, tuple[float, float]]:
    """The hand-over to the paper's height loop: the vertical velocity brought to ``sp``'s climb
    rate along the velocity reference's ramp (never a position target: no flying back to where
    the mode started), the tilt and yaw rate flown as given. Returns the setpoint and the tilt."""
    return (Setpoint((NAN, NAN, NAN), (NAN, NAN, -sp.climb_m_s), (0.0, 0.0, NAN), NAN, sp.yaw_rate_rad_s),
            (sp.roll_rad, sp.pitch_rad))
