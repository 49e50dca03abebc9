"""MAVLink messages built from the firmware's state (pure): what a ground station reads.

The vehicle presents itself as a PX4 quadrotor (MAV_AUTOPILOT_PX4), so stock clients use PX4's
conventions (custom_mode encoding, bytewise parameters). Attitude streams come from the last
iteration's :class:`~fc_firmware.logger.records.ControlRecord`, by column name.
"""
from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.commander.commander import MODE_OFFBOARD, px4_custom_mode
from fc_firmware.logger.records import ControlRecord
from simlink.rotation import euler_to_quat

M = mavlink2
FW_VERSION = (0, 1, 0)
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS)
SENSORS_FROM_PLANT = M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_AHRS


def heartbeat(armed: bool, nav_mode: int, critical: bool) -> Any:
    base = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
            | (M.MAV_MODE_FLAG_GUIDED_ENABLED if nav_mode == MODE_OFFBOARD else 0))
    state = M.MAV_STATE_CRITICAL if critical else M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                       px4_custom_mode(nav_mode), state, 3)


def autopilot_version(system_id: int) -> Any:
    major, minor, patch = FW_VERSION
    version = (major << 24) | (minor << 16) | (patch << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
    return M.MAVLink_autopilot_version_message(CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                               0, 0, system_id, [0] * 18)


def attitude(ms: int, c: ControlRecord) -> Any:
    return M.MAVLink_attitude_message(ms, c.roll_rad, c.pitch_rad, c.yaw_rad, c.roll_rate_rad_s,
                                      c.pitch_rate_rad_s, c.yaw_rate_rad_s)


def attitude_quaternion(ms: int, c: ControlRecord) -> Any:
    q = euler_to_quat(c.roll_rad, c.pitch_rad, c.yaw_rad)
    return M.MAVLink_attitude_quaternion_message(ms, *q, c.roll_rate_rad_s, c.pitch_rate_rad_s,
                                                 c.yaw_rate_rad_s, [0.0] * 4)


def attitude_target(ms: int, c: ControlRecord, u1_max_n: float) -> Any:
    q = euler_to_quat(c.roll_ref_rad, c.pitch_ref_rad, c.yaw_rad)
    thrust = min(max(c.u1_n / u1_max_n, 0.0), 1.0)
    return M.MAVLink_attitude_target_message(ms, M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                                             | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE, list(q),
                                             0.0, 0.0, c.yaw_rate_ref_rad_s, thrust)


def actuator_output_status(time_us: int, c: ControlRecord) -> Any:
    w = [c.omega1_rad_s, c.omega2_rad_s, c.omega3_rad_s, c.omega4_rad_s]
    return M.MAVLink_actuator_output_status_message(time_us, 0b1111, w + [0.0] * 28)


def message_interval(msg_id: int, interval_us: int) -> Any:
    return M.MAVLink_message_interval_message(msg_id, interval_us)
