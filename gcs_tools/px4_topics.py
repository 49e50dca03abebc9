"""PX4's standard uORB topics, made from the firmware's log columns for the ULog export (pure).

PX4 Flight Review, PlotJuggler's PX4 layouts and pyulog scripts read PX4's topics by PX4's
field names (``vehicle_attitude.q[0]``, ``vehicle_local_position.x``, ...). Each topic here has
every field of PX4's message definition (PX4-Autopilot ``msg/*.msg``, main branch: the names and
types of :data:`SCHEMAS`, in the definition's order), filled from the log where the log holds the
quantity, derived where it follows from it (the quaternion from the Euler angles, body rates from
the Euler-angle rates, accelerations by differencing), and otherwise left as PX4 initialises a
message it does not fill: 0 (false), or NaN / -1 where PX4's definition says that is "unknown".
docs/telemetry.md lists the fields filled and those that are not. One message per loop iteration,
at PX4's default logging interval of the topic (:data:`INTERVALS_MS`), stamped with the log's time.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from gcs_tools import ulog
from simlink.geo import EARTH_RADIUS_M, PX4_SITL_HOME

PX4_TYPES = {"float32": "<f4", "float64": "<f8", "bool": "bool", "int8": "i1", "uint8": "u1", "int16": "<i2",
             "uint16": "<u2", "int32": "<i4", "uint32": "<u4", "uint64": "<u8"}
GRAVITY_M_S2 = 9.80665

#: PX4's message definitions: ``type name`` or ``type[n] name``, ``timestamp`` (always first) left out
SCHEMAS: dict[str, str] = {
    "vehicle_attitude": "uint64 timestamp_sample; float32[4] q; float32[4] delta_q_reset; uint8 quat_reset_counter",
    "vehicle_attitude_setpoint": "float32 roll_body; float32 pitch_body; float32 yaw_body; float32 yaw_sp_move_rate; "
                                 "float32[4] q_d; float32[3] thrust_body; bool reset_integral; "
                                 "bool fw_control_yaw_wheel",
    "vehicle_rates_setpoint": "float32 roll; float32 pitch; float32 yaw; float32[3] thrust_body; bool reset_integral",
    "vehicle_angular_velocity": "uint64 timestamp_sample; float32[3] xyz; float32[3] xyz_derivative; "
                                "float32 dynamic_range",
    "vehicle_local_position": (
        "uint64 timestamp_sample; bool xy_valid; bool z_valid; bool v_xy_valid; bool v_z_valid; float32 x; float32 y; "
        "float32 z; float32[2] delta_xy; uint8 xy_reset_counter; float32 delta_z; uint8 z_reset_counter; float32 vx; "
        "float32 vy; float32 vz; float32 z_deriv; float32[2] delta_vxy; uint8 vxy_reset_counter; float32 delta_vz; "
        "uint8 vz_reset_counter; float32 ax; float32 ay; float32 az; float32 heading; float32 heading_var; "
        "float32 unaided_heading; float32 delta_heading; uint8 heading_reset_counter; bool heading_good_for_control; "
        "float32 tilt_var; bool xy_global; bool z_global; uint64 ref_timestamp; float64 ref_lat; float64 ref_lon; "
        "float32 ref_alt; float32 dist_bottom; float32 dist_bottom_var; bool dist_bottom_valid; "
        "uint8 dist_bottom_sensor_bitfield; float32 eph; float32 epv; float32 evh; float32 evv; bool dead_reckoning; "
        "float32 vxy_max; float32 vz_max; float32 hagl_min; float32 hagl_max"),
    "vehicle_local_position_setpoint": "float32 x; float32 y; float32 z; float32 yaw; float32 yawspeed; float32 vx; "
                                       "float32 vy; float32 vz; float32[3] acceleration; float32[3] jerk; "
                                       "float32[3] thrust",
    "vehicle_global_position": (
        "uint64 timestamp_sample; float64 lat; float64 lon; float32 alt; float32 alt_ellipsoid; bool lat_lon_valid; "
        "bool alt_valid; bool alt_ellipsoid_valid; float32 delta_alt; float32 delta_terrain; "
        "uint8 lat_lon_reset_counter; uint8 alt_reset_counter; uint8 terrain_reset_counter; float32 eph; "
        "float32 epv; float32 terrain_alt; bool terrain_alt_valid; bool dead_reckoning"),
    "actuator_motors": "uint64 timestamp_sample; uint16 reversible_flags; float32[12] control",
    "battery_status": (
        "bool connected; float32 voltage_v; float32 voltage_filtered_v; float32 current_a; float32 current_filtered_a; "
        "float32 current_average_a; float32 discharged_mah; float32 remaining; float32 scale; "
        "float32 time_remaining_s; float32 temperature; uint8 cell_count; uint8 source; uint8 priority; "
        "uint16 capacity; uint16 cycle_count; uint16 average_time_to_empty; uint16 serial_number; "
        "uint16 manufacture_date; uint16 state_of_health; uint16 max_error; uint8 id; uint16 interface_error; "
        "float32[14] voltage_cell_v; float32 max_cell_voltage_delta; bool is_powering_off; bool is_required; "
        "uint16 faults; uint32 custom_faults; uint8 warning; uint8 mode"),
    "vehicle_status": (
        "uint64 armed_time; uint64 takeoff_time; uint8 arming_state; uint8 latest_arming_reason; "
        "uint8 latest_disarming_reason; uint64 nav_state_timestamp; uint8 nav_state_user_intention; uint8 nav_state; "
        "uint8 executor_in_charge; uint32 valid_nav_states_mask; uint32 can_set_nav_states_mask; "
        "uint16 failure_detector_status; uint8 hil_state; uint8 vehicle_type; bool failsafe; "
        "bool failsafe_and_user_took_over; uint8 failsafe_defer_state; bool emergency_declared; "
        "bool gcs_connection_lost; uint8 gcs_connection_lost_counter; bool high_latency_data_link_lost; bool is_vtol; "
        "bool is_vtol_tailsitter; bool in_transition_mode; bool in_transition_to_fw; uint8 system_type; "
        "uint8 system_id; uint8 component_id; bool safety_button_available; bool safety_off; bool power_input_valid; "
        "bool usb_connected; bool open_drone_id_system_present; bool open_drone_id_system_healthy; "
        "bool parachute_system_present; bool parachute_system_healthy; bool avoidance_system_required; "
        "bool avoidance_system_valid; bool rc_calibration_in_progress; bool calibration_enabled; "
        "bool pre_flight_checks_pass"),
    "vehicle_land_detected": "bool freefall; bool ground_contact; bool maybe_landed; bool landed; "
                             "bool in_ground_effect; bool in_descend; bool has_low_throttle; bool vertical_movement; "
                             "bool horizontal_movement; bool close_to_ground_or_skipped_check",
    "sensor_combined": "float32[3] gyro_rad; uint32 gyro_integral_dt; int32 accelerometer_timestamp_relative; "
                       "float32[3] accelerometer_m_s2; uint32 accelerometer_integral_dt; uint8 accelerometer_clipping; "
                       "uint8 gyro_clipping; uint8 accel_calibration_count; uint8 gyro_calibration_count",
    "estimator_status": (
        "uint64 timestamp_sample; float32[3] output_tracking_error; uint16 gps_check_fail_flags; "
        "uint64 control_mode_flags; uint32 filter_fault_flags; float32 pos_horiz_accuracy; float32 pos_vert_accuracy; "
        "float32 hdg_test_ratio; float32 vel_test_ratio; float32 pos_test_ratio; float32 hgt_test_ratio; "
        "float32 tas_test_ratio; float32 hagl_test_ratio; float32 beta_test_ratio; uint16 solution_status_flags; "
        "uint8 reset_count_vel_ne; uint8 reset_count_vel_d; uint8 reset_count_pos_ne; uint8 reset_count_pod_d; "
        "uint8 reset_count_quat; float32 time_slip; bool pre_flt_fail_innov_heading; bool pre_flt_fail_innov_height; "
        "bool pre_flt_fail_innov_pos_horiz; bool pre_flt_fail_innov_vel_horiz; bool pre_flt_fail_innov_vel_vert; "
        "bool pre_flt_fail_mag_field_disturbed; uint32 accel_device_id; uint32 gyro_device_id; uint32 baro_device_id; "
        "uint32 mag_device_id; uint8 health_flags; uint8 timeout_flags; float32 mag_inclination_deg; "
        "float32 mag_inclination_ref_deg; float32 mag_strength_gs; float32 mag_strength_ref_gs"),
}

#: how often PX4's logger writes each topic by default [ms] (src/modules/logger/logged_topics.cpp; 0: every
#: sample). vehicle_status and vehicle_land_detected are logged on every publication there, which their
#: publishers make a few times a second and on a change: 200 ms here
INTERVALS_MS = {"vehicle_attitude": 50, "vehicle_attitude_setpoint": 50, "vehicle_rates_setpoint": 20,
                "vehicle_angular_velocity": 20, "vehicle_local_position": 100, "vehicle_local_position_setpoint": 100,
                "vehicle_global_position": 200, "actuator_motors": 100, "battery_status": 200, "vehicle_status": 200,
                "vehicle_land_detected": 200, "sensor_combined": 0, "estimator_status": 200}
assert set(INTERVALS_MS) == set(SCHEMAS)

#: the commander's mode key (main | sub << 8, PX4's custom mode) -> PX4's vehicle_status.nav_state
NAV_STATES = {7: 15, 2: 1, 3: 2, 6: 14, 1: 0, 5: 10, 4 | 2 << 8: 17, 4 | 3 << 8: 4, 4 | 4 << 8: 3, 4 | 5 << 8: 5,
              4 | 6 << 8: 18}
MAV_TYPE_QUADROTOR = 2
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_LANDING = 1, 2, 4
#: estimator_status.control_mode_flags bits (PX4's CS_*)
CS_TILT_ALIGN, CS_YAW_ALIGN, CS_GNSS_POS, CS_IN_AIR, CS_BARO_HGT, CS_GNSS_VEL = 0, 1, 2, 7, 9, 44


def fields(topic: str) -> list[tuple[str, str, int]]:
    """(name, numpy dtype, array length or 0) of a PX4 topic's fields after the timestamp."""
    out = []
    for item in SCHEMAS[topic].split(";"):
        kind, name = item.split()
        size = 0
        if "[" in kind:
            kind, n = kind.rstrip("]").split("[")
            size = int(n)
        out.append((name, PX4_TYPES[kind], size))
    return out


def logged_rows(stamps: np.ndarray, interval_ms: int) -> np.ndarray:
    """The rows PX4's logger would write at ``interval_ms``: the first of each interval (all for 0)."""
    if interval_ms <= 0 or not len(stamps):
        return np.ones(len(stamps), bool)
    bucket = stamps.astype(np.int64) // (interval_ms * 1000)
    return np.concatenate([[True], bucket[1:] != bucket[:-1]])


def topic(name: str, stamps: np.ndarray, values: Mapping[str, np.ndarray | float]) -> ulog.Topic:
    """The PX4 topic ``name``: every field of its definition, from ``values`` or 0 (PX4's initial value),
    at PX4's logging interval (:data:`INTERVALS_MS`)."""
    keep = logged_rows(stamps, INTERVALS_MS[name])
    values = {k: (np.asarray(v)[keep] if np.ndim(v) else v) for k, v in values.items()}
    stamps = stamps[keep]
    n = len(stamps)
    known = {f[0] for f in fields(name)}
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"{name}: no such PX4 fields {sorted(unknown)}")
    cols: dict[str, np.ndarray] = {}
    for field, dtype, size in fields(name):
        shape = (n, size) if size else (n,)
        col = np.zeros(shape, dtype)
        if field in values:
            col[...] = values[field]
        cols[field] = col
    return ulog.Topic(name, stamps, cols)


def euler_to_quaternion(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(rows, 4) Hamilton quaternions w, x, y, z, body FRD -> NED, of ZYX Euler angles."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def body_z_ned(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(rows, 3) the body z axis (down) in NED: the third column of the ZYX rotation."""
    return np.column_stack([np.cos(yaw) * np.sin(pitch) * np.cos(roll) + np.sin(yaw) * np.sin(roll),
                            np.sin(yaw) * np.sin(pitch) * np.cos(roll) - np.cos(yaw) * np.sin(roll),
                            np.cos(pitch) * np.cos(roll)])


def body_rates(roll, pitch, droll, dpitch, dyaw) -> np.ndarray:
    """(rows, 3) body rates p, q, r [rad/s] of ZYX Euler angles and their rates."""
    return np.column_stack([droll - dyaw * np.sin(pitch),
                            dpitch * np.cos(roll) + dyaw * np.sin(roll) * np.cos(pitch),
                            -dpitch * np.sin(roll) + dyaw * np.cos(roll) * np.cos(pitch)])


def ned_to_body(v: np.ndarray, roll, pitch, yaw) -> np.ndarray:
    """(rows, 3) NED vectors ``v`` in the body frame (R^T v for the ZYX rotation R)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    x = cp * cy * v[:, 0] + cp * sy * v[:, 1] - sp * v[:, 2]
    y = (sr * sp * cy - cr * sy) * v[:, 0] + (sr * sp * sy + cr * cy) * v[:, 1] + sr * cp * v[:, 2]
    z = (cr * sp * cy + sr * sy) * v[:, 0] + (cr * sp * sy - sr * cy) * v[:, 1] + cr * cp * v[:, 2]
    return np.column_stack([x, y, z])


def _derivative(t_s: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.gradient(x, t_s, axis=0) if len(t_s) > 1 else np.zeros_like(x)


def _first_times(stamps: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Per row, the timestamp of the latest row where ``start`` is true (0 before the first)."""
    idx = np.where(start, np.arange(len(stamps)), -1)
    idx = np.maximum.accumulate(idx) if len(idx) else idx
    return np.where(idx >= 0, stamps[np.maximum(idx, 0)], 0).astype(np.uint64)


def px4_topics(stamps: np.ndarray, cols: Mapping[str, np.ndarray], params: Mapping[str, float],
               origin: tuple[float, float, float] | None, system_id: int = 1) -> list[ulog.Topic]:
    """PX4's topics of a log: ``cols`` the log's columns by name (fc_control, fc_nav, fc_estimation),
    ``params`` the parameters in effect (MOT_OMEGA_MAX, HGT_U1_MAX, BAT_*)."""
    if "roll_rad" not in cols or not len(stamps):
        return []
    c = cols
    t_s = stamps.astype(np.float64) / 1e6
    roll, pitch, yaw = c["roll_rad"], c["pitch_rad"], c["yaw_rad"]
    armed = c["armed"] > 0.5
    q = euler_to_quaternion(roll, pitch, yaw)
    rates = body_rates(roll, pitch, c["roll_rate_rad_s"], c["pitch_rate_rad_s"], c["yaw_rate_rad_s"])
    u1_max = params.get("HGT_U1_MAX", math.nan)
    thrust = c["u1_n"] / u1_max
    yaw_sp = np.where(np.isnan(c["yaw_ref_rad"]), yaw, c["yaw_ref_rad"]) if "yaw_ref_rad" in c else yaw
    omega_max = params.get("MOT_OMEGA_MAX", math.nan)
    motors = np.full((len(stamps), 12), np.nan, np.float32)
    for i in range(4):
        motors[:, i] = np.where(armed, c[f"omega{i + 1}_rad_s"] / omega_max, np.nan)   # NaN: disarmed (PX4)
    out = [
        topic("vehicle_attitude", stamps, {"timestamp_sample": stamps, "q": q}),
        topic("vehicle_attitude_setpoint", stamps, {
            "roll_body": c["roll_ref_rad"], "pitch_body": c["pitch_ref_rad"], "yaw_body": yaw_sp,
            "yaw_sp_move_rate": c["yaw_rate_ref_rad_s"], "q_d": euler_to_quaternion(c["roll_ref_rad"],
                                                                                     c["pitch_ref_rad"], yaw_sp),
            "thrust_body": np.column_stack([0 * thrust, 0 * thrust, -thrust])}),
        topic("vehicle_rates_setpoint", stamps, {     # the tilt law has no rate loop: roll, pitch NaN
            "roll": math.nan, "pitch": math.nan, "yaw": c["yaw_rate_ref_rad_s"],
            "thrust_body": np.column_stack([0 * thrust, 0 * thrust, -thrust])}),
        topic("vehicle_angular_velocity", stamps, {"timestamp_sample": stamps, "xyz": rates,
                                                    "xyz_derivative": _derivative(t_s, rates)}),
        topic("actuator_motors", stamps, {"timestamp_sample": stamps, "control": motors}),
    ]
    if "north_m" not in c:
        return out
    est = "xy_valid" in c
    xy_ok = c["xy_valid"] > 0.5 if est else np.ones(len(stamps), bool)
    z_ok = c["z_valid"] > 0.5 if est else np.ones(len(stamps), bool)
    vel = np.column_stack([c["vn_m_s"], c["ve_m_s"], c["vd_m_s"]])
    acc = _derivative(t_s, vel)
    lat0, lon0, alt0 = origin if origin is not None else PX4_SITL_HOME
    north, east, down = c["north_m"], c["east_m"], c["z_m"]
    out += [
        topic("vehicle_local_position", stamps, {
            "timestamp_sample": stamps, "xy_valid": xy_ok, "z_valid": z_ok, "v_xy_valid": xy_ok, "v_z_valid": z_ok,
            "x": north, "y": east, "z": down, "vx": vel[:, 0], "vy": vel[:, 1], "vz": vel[:, 2], "z_deriv": vel[:, 2],
            "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2], "heading": yaw, "unaided_heading": math.nan,
            "heading_good_for_control": True, "xy_global": True, "z_global": True, "ref_lat": lat0, "ref_lon": lon0,
            "ref_alt": alt0, "dist_bottom": -down}),
        topic("vehicle_local_position_setpoint", stamps, {
            "x": c["north_ref_m"], "y": c["east_ref_m"], "z": c["down_ref_m"], "yaw": c["yaw_ref_rad"],
            "yawspeed": c["yaw_rate_ref_rad_s"], "vx": c["vn_ref_m_s"], "vy": c["ve_ref_m_s"], "vz": c["vd_ref_m_s"],
            "acceleration": math.nan, "jerk": math.nan,
            "thrust": -body_z_ned(c["roll_ref_rad"], c["pitch_ref_rad"], yaw_sp) * thrust[:, None]}),
        topic("vehicle_global_position", stamps, {
            "timestamp_sample": stamps, "lat": lat0 + np.degrees(north / EARTH_RADIUS_M),
            "lon": lon0 + np.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(lat0)))), "alt": alt0 - down,
            "lat_lon_valid": xy_ok, "alt_valid": z_ok, "terrain_alt": alt0}),
        _battery(stamps, c, params),
        _status(stamps, c, armed, system_id),
        topic("vehicle_land_detected", stamps, {
            "landed": c["landed_state"] == LANDED_ON_GROUND, "maybe_landed": c["landed_state"] == LANDED_ON_GROUND,
            "ground_contact": c["landed_state"] == LANDED_ON_GROUND, "in_descend": c["landed_state"] == LANDED_LANDING}),
    ]
    gyro = rates + np.column_stack([c["gyro_bias_x_rad_s"], c["gyro_bias_y_rad_s"], c["gyro_bias_z_rad_s"]]) \
        if est else rates                          # what the gyro measured: the estimate plus its bias
    dt = np.diff(stamps.astype(np.int64), prepend=stamps[0].astype(np.int64) - int(params.get("VEH_PERIOD_US", 0)))
    specific_force = acc - np.array([0.0, 0.0, GRAVITY_M_S2])
    out.append(topic("sensor_combined", stamps, {
        "gyro_rad": gyro, "gyro_integral_dt": dt, "accelerometer_integral_dt": dt,
        "accelerometer_m_s2": ned_to_body(specific_force, roll, pitch, yaw)}))
    if est:
        in_air = c["landed_state"] == LANDED_IN_AIR
        att_ok = c["att_valid"] > 0.5
        flags = ((att_ok.astype(np.uint64) << CS_TILT_ALIGN) | (att_ok.astype(np.uint64) << CS_YAW_ALIGN)
                 | (xy_ok.astype(np.uint64) << CS_GNSS_POS) | (in_air.astype(np.uint64) << CS_IN_AIR)
                 | (z_ok.astype(np.uint64) << CS_BARO_HGT) | (xy_ok.astype(np.uint64) << CS_GNSS_VEL))
        out.append(topic("estimator_status", stamps, {
            "timestamp_sample": stamps, "control_mode_flags": flags, "vel_test_ratio": c["gps_vel_test_ratio"],
            "pos_test_ratio": c["gps_pos_test_ratio"], "hgt_test_ratio": c["baro_test_ratio"],
            "solution_status_flags": c["est_flags"]}))     # MAVLink's ESTIMATOR_STATUS flags are PX4's bits
    return out


def _battery(stamps: np.ndarray, c: Mapping[str, np.ndarray], params: Mapping[str, float]) -> ulog.Topic:
    remaining = c["battery_remaining"]
    warning = np.zeros(len(stamps), np.uint8)
    for level, name in ((1, "BAT_LOW_THR"), (2, "BAT_CRIT_THR"), (3, "BAT_EMERGEN_THR")):
        if name in params:
            warning[remaining < params[name]] = level
    return topic("battery_status", stamps, {
        "connected": True, "voltage_v": c["battery_v"], "voltage_filtered_v": c["battery_v"],
        "current_a": c["battery_a"], "current_filtered_a": c["battery_a"], "current_average_a": -1.0,
        "discharged_mah": c["battery_used_mah"], "remaining": remaining, "scale": -1.0,
        "time_remaining_s": math.nan, "temperature": math.nan, "cell_count": params.get("BAT1_N_CELLS", 0),
        "capacity": params.get("BAT1_CAPACITY", 0), "id": 1, "warning": warning})


def _status(stamps: np.ndarray, c: Mapping[str, np.ndarray], armed: np.ndarray, system_id: int) -> ulog.Topic:
    nav = np.array([NAV_STATES.get(int(k), 0) for k in np.nan_to_num(c["nav_state"]).astype(np.int64)], np.uint8)
    prev_armed = np.concatenate([[False], armed[:-1]])
    in_air = c["landed_state"] == LANDED_IN_AIR
    prev_air = np.concatenate([[False], in_air[:-1]])
    changed = np.concatenate([[True], nav[1:] != nav[:-1]])
    mask = sum(1 << s for s in set(NAV_STATES.values()))
    return topic("vehicle_status", stamps, {
        "armed_time": np.where(armed, _first_times(stamps, armed & ~prev_armed), 0),
        "takeoff_time": np.where(armed, _first_times(stamps, in_air & ~prev_air & armed), 0),
        "arming_state": np.where(armed, 2, 1), "nav_state_timestamp": _first_times(stamps, changed),
        "nav_state_user_intention": nav, "nav_state": nav, "valid_nav_states_mask": mask,
        "can_set_nav_states_mask": mask, "vehicle_type": 1, "failsafe": c["failsafe"] > 0,
        "system_type": MAV_TYPE_QUADROTOR, "system_id": system_id, "component_id": 1, "safety_off": True,
        "power_input_valid": True})
