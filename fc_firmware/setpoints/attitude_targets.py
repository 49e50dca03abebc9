"""Ground-station setpoints: validation, type_mask, proof-of-life timeout (pure, simulation time).

SET_ATTITUDE_TARGET (offboard): the quaternion gives the roll and pitch references (eq. 13; yaw
is rate-controlled, so the quaternion's yaw is not used), ``body_yaw_rate`` the yaw-rate reference,
``thrust`` in [0, 1] a climb command for the paper's height controller: 0.5 holds the height,
1 climbs and 0 sinks at SP_CLIMB_MAX (SP_THR_MODE 0), or, with SP_THR_MODE 1, PX4's meaning:
normalised collective thrust, u1 = thrust x HGT_U1_MAX (the height loop is not used). type_mask: bit 2 (yaw rate ignore) -> 0 rad/s, bit 6
(throttle ignore) -> hold height, bit 7 (attitude ignore) -> keep the last tilt references;
roll/pitch rate fields are not used (the tilt loops are attitude loops).

MANUAL_CONTROL (sticks, -1000..1000): x -> pitch (forward stick = nose down), y -> roll,
r -> yaw rate, z (0..1000, 500 centre) -> climb, scaled by SP_MAN_TILT, SP_YAWR_MAX, SP_CLIMB_MAX.

A setpoint that is not finite or out of range is rejected whole with a reason; nothing of it
reaches the controller. A stream that stops for SP_LOSS_T triggers the failsafe: level (zero
tilt references), hold height, zero yaw rate.
"""
from __future__ import annotations

import math
from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.setpoints.types import SetpointRejected, TiltSetpoint
from fc_firmware.parameters.params import Param, ParamGroup
from simlink.rotation import quat_to_euler

PARAMS = ParamGroup("SP", [
    Param("SP_LOSS_T", 1.0, 0.05, 60.0, "s", "setpoint stream timeout before the failsafe (as COM_OF_LOSS_T)"),
    Param("SP_TILT_MAX", 35.0, 1.0, 80.0, "deg", "largest roll/pitch setpoint accepted"),
    Param("SP_MAN_TILT", 25.0, 1.0, 80.0, "deg", "tilt reference at full MANUAL_CONTROL stick"),
    Param("SP_YAWR_MAX", 90.0, 1.0, 1000.0, "deg/s", "largest yaw-rate setpoint accepted / at full stick"),
    Param("SP_CLIMB_MAX", 1.0, 0.0, 10.0, "m/s", "climb rate at thrust 1 (sink at 0); 0.5 holds height"),
    Param("SP_THR_MODE", 0, 0, 1, "", "SET_ATTITUDE_TARGET thrust: 0 climb command for the paper's height loop "
          "(0.5 holds), 1 PX4's normalised collective thrust (u1 = thrust x HGT_U1_MAX)", integer=True),
])

YAW_RATE_IGNORE = mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
THROTTLE_IGNORE = mavlink2.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
ATTITUDE_IGNORE = mavlink2.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


def _finite(*values) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


def from_attitude_target(m, last: TiltSetpoint, p) -> TiltSetpoint:
    """A validated TiltSetpoint from SET_ATTITUDE_TARGET, or SetpointRejected."""
    mask = m.type_mask
    roll, pitch = last.roll_rad, last.pitch_rad
    if not mask & ATTITUDE_IGNORE:
        q = tuple(m.q)
        if not _finite(*q):
            raise SetpointRejected("attitude setpoint: quaternion not finite")
        n = math.sqrt(sum(c * c for c in q))
        if abs(n - 1.0) > 1e-3:
            raise SetpointRejected(f"attitude setpoint: quaternion norm {n:.4g} is not 1")
        roll, pitch, _ = quat_to_euler(*(c / n for c in q))
        tilt_max = math.radians(p["SP_TILT_MAX"])
        if abs(roll) > tilt_max or abs(pitch) > tilt_max:
            raise SetpointRejected(f"attitude setpoint: tilt ({math.degrees(roll):.1f}, {math.degrees(pitch):.1f}) deg "
                                   f"beyond SP_TILT_MAX {p['SP_TILT_MAX']:g} deg")
    yaw_rate = 0.0
    if not mask & YAW_RATE_IGNORE:
        if not _finite(m.body_yaw_rate):
            raise SetpointRejected("attitude setpoint: yaw rate not finite")
        if abs(m.body_yaw_rate) > math.radians(p["SP_YAWR_MAX"]):
            raise SetpointRejected(f"attitude setpoint: yaw rate {math.degrees(m.body_yaw_rate):.1f} deg/s "
                                   f"beyond SP_YAWR_MAX {p['SP_YAWR_MAX']:g}")
        yaw_rate = m.body_yaw_rate
    climb, thrust_n = 0.0, None
    if not mask & THROTTLE_IGNORE:
        if not _finite(m.thrust) or not 0.0 <= m.thrust <= 1.0:
            raise SetpointRejected(f"attitude setpoint: thrust {m.thrust!r} outside [0, 1]")
        if p["SP_THR_MODE"] == 1:
            thrust_n = m.thrust * p["HGT_U1_MAX"]
        else:
            climb = (m.thrust - 0.5) * 2.0 * p["SP_CLIMB_MAX"]
    return TiltSetpoint(roll, pitch, yaw_rate, climb, thrust_n)


def from_manual_control(m, p) -> TiltSetpoint:
    """A validated TiltSetpoint from MANUAL_CONTROL sticks, or SetpointRejected."""
    for name, lo, hi in (("x", -1000, 1000), ("y", -1000, 1000), ("r", -1000, 1000), ("z", 0, 1000)):
        v = getattr(m, name)
        if not lo <= v <= hi:
            raise SetpointRejected(f"manual control: {name} = {v} outside [{lo}, {hi}]")
    tilt = math.radians(p["SP_MAN_TILT"])
    return TiltSetpoint(roll_rad=m.y / 1000.0 * tilt, pitch_rad=-m.x / 1000.0 * tilt,
                        yaw_rate_rad_s=m.r / 1000.0 * math.radians(p["SP_YAWR_MAX"]),
                        climb_m_s=(m.z - 500) / 500.0 * p["SP_CLIMB_MAX"])
