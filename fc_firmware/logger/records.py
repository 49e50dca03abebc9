"""The firmware's per-iteration records: named tuples whose fields are the log columns (pure).

One :class:`ControlRecord` and one :class:`AxisTelemetry` per tilt axis come out of every loop
iteration (:class:`fc_firmware.vehicle.inner_loop.StepOutput`). The onboard log writes their
values in field order (:mod:`fc_firmware.logger.flightlog`), the telemetry streams read them by name,
and the log reader (``gcs_tools.logread``) names the columns from the same field lists, so a
column is declared once, here. Units are in the names.
"""
from __future__ import annotations

from typing import NamedTuple


class ControlRecord(NamedTuple):
    """The control loop's state, references, virtual inputs and rotor speeds (log array 1)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_rad_s: float           # Euler-angle rates, eq. (6)
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float
    roll_ref_rad: float
    pitch_ref_rad: float
    yaw_rate_ref_rad_s: float
    z_m: float                       # NED down, relative to the start point
    z_ref_m: float
    u1_n: float                      # commanded virtual inputs, eq. (7)
    u2_n: float
    u3_n: float
    u4_nm: float
    u1_ach_n: float                  # achieved by the saturating mixer
    u2_ach_n: float
    u3_ach_n: float
    u4_ach_nm: float
    omega1_rad_s: float
    omega2_rad_s: float
    omega3_rad_s: float
    omega4_rad_s: float
    lim_u1: float                    # mixer limit flags: -1 lower, 0 none, +1 upper
    lim_u2: float
    lim_u3: float
    lim_u4: float
    armed: float                     # 1.0 armed
    fallback: float                  # 1.0 the supervisor fell back to the fixed law


class AxisTelemetry(NamedTuple):
    """One tilt axis's estimator and adaptive-law state (log array 2, prefixed roll_ / pitch_)."""

    j_hat: float                     # inertia estimate [kg m^2]
    b1: float                        # RLS parameters
    b2: float
    p_trace: float                   # RLS covariance trace
    est_updated: float               # 1.0 the estimator took this sample
    xg_angle: float                  # MRAC reference-model state
    xg_rate: float
    mrac_e_angle: float              # MRAC model-following error
    mrac_e_rate: float
    mrac_k_angle: float              # MRAC adaptive gains
    mrac_k_rate: float
    mrac_v: float
    mrac_d: float
    mode: float                      # control law: 0 fixed, 1 MIAC, 2 MRAC, 3 PX4 cascade, 4 INDI
    k_angle: float                   # integral state controller gains in use
    k_rate: float
    k_i: float
    xi: float                        # its integrator state


class NavRecord(NamedTuple):
    """Position, velocity, their references, flight phase, battery and home (log array 3).

    NED metres from the local origin (the first plant sample's position; z is ControlRecord.z_m).
    A reference that is not controlled in the current mode is NaN (PX4's convention)."""

    north_m: float
    east_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    north_ref_m: float
    east_ref_m: float
    down_ref_m: float
    vn_ref_m_s: float
    ve_ref_m_s: float
    vd_ref_m_s: float
    yaw_ref_rad: float
    nav_state: float                 # the commander's mode key (fc_firmware.commander.commander: main | sub << 8)
    landed_state: float              # MAV_LANDED_STATE: 1 on ground, 2 in air, 3 taking off, 4 landing
    failsafe: float                  # 0 none, else the failsafe in effect (fc_firmware.commander.commander.FAILSAFES)
    battery_v: float
    battery_a: float
    battery_used_mah: float
    battery_remaining: float         # 0..1
    home_north_m: float              # NaN until home is set (at arming)
    home_east_m: float
    home_down_m: float


class EstimationRecord(NamedTuple):
    """The onboard estimate beside the plant's truth (log array 4; written only with EST_SOURCE 1).

    Estimates from :mod:`fc_firmware.estimation`, truth from the plant's HIL_STATE_QUATERNION
    (NaN if the plant sends none), both in the firmware's local NED frame."""

    roll_est_rad: float
    pitch_est_rad: float
    yaw_est_rad: float
    roll_true_rad: float
    pitch_true_rad: float
    yaw_true_rad: float
    p_est_rad_s: float               # body rates: gyro minus the estimated bias
    q_est_rad_s: float
    r_est_rad_s: float
    p_true_rad_s: float
    q_true_rad_s: float
    r_true_rad_s: float
    gyro_bias_x_rad_s: float         # estimated gyro bias
    gyro_bias_y_rad_s: float
    gyro_bias_z_rad_s: float
    north_est_m: float
    east_est_m: float
    down_est_m: float
    north_true_m: float
    east_true_m: float
    down_true_m: float
    vn_est_m_s: float
    ve_est_m_s: float
    vd_est_m_s: float
    vn_true_m_s: float
    ve_true_m_s: float
    vd_true_m_s: float
    accel_bias_n_m_s2: float         # estimated accelerometer error, NED
    accel_bias_e_m_s2: float
    accel_bias_d_m_s2: float
    att_valid: float                 # 1.0 usable
    xy_valid: float
    z_valid: float
    gps_pos_test_ratio: float        # innovation / gate (> 1: rejected)
    gps_vel_test_ratio: float
    baro_test_ratio: float
    est_flags: float                 # ESTIMATOR_STATUS flags
    sensor_rejects: float            # HIL_SENSOR / HIL_GPS samples refused so far


CONTROL_FIELDS: tuple[str, ...] = ControlRecord._fields
NAV_FIELDS: tuple[str, ...] = NavRecord._fields
ESTIMATION_FIELDS: tuple[str, ...] = EstimationRecord._fields
AXES = ("roll", "pitch")
ADAPT_FIELDS: tuple[str, ...] = tuple(f"{axis}_{name}" for axis in AXES for name in AxisTelemetry._fields)


def nav_record(position_m: tuple[float, float, float], velocity_m_s: tuple[float, float, float],
               position_ref_m: tuple[float, float, float], velocity_ref_m_s: tuple[float, float, float],
               yaw_ref_rad: float, mode: int, landed_state: int, failsafe: int, battery_v: float,
               battery_a: float, battery_used_mah: float, battery_remaining: float,
               home_m: tuple[float, float, float]) -> NavRecord:
    """The log's nav record of one iteration (a reference not controlled: NaN)."""
    return NavRecord(position_m[0], position_m[1], *velocity_m_s, *position_ref_m, *velocity_ref_m_s, yaw_ref_rad,
                     float(mode), float(landed_state), float(failsafe), battery_v, battery_a, battery_used_mah,
                     battery_remaining, *home_m)
