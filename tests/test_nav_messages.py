"""Navigation telemetry and time services (pure): what a ground station decodes from the wire.

Every message is packed with a pymavlink MAVLink instance and parsed back by another (as a GCS
receives it); fields are checked against computations made here, independently of the
builders. The SYS_STATUS tests name the bits MAVSDK's Telemetry.health() reads
(docs/telemetry.md) and apply MAVSDK's rules to the decoded message.
"""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.mavlink import nav_messages as nm
from fc_firmware.mavlink.time_services import ping_reply, timesync_reply
from fc_firmware.logger.records import CONTROL_FIELDS, NAV_FIELDS, ControlRecord, NavRecord
from simlink.geo import PX4_SITL_HOME, GeoPoint, to_global, to_local

M = mavlink2
UINT16_MAX = 65535
ERRORS = {"comm": 7, "count1": 1, "count2": 2, "count3": 3, "count4": 70000}

ORIGIN = PX4_SITL_HOME
HOME_NED = (2.0, -3.0, -0.5)            # home a little off the origin (armed elsewhere)
HOME = to_global(ORIGIN, *HOME_NED)
T_US = 12_345_678_901
OMEGA_MAX = 800.0
HOVER_N = 9.81


def control(**kw) -> ControlRecord:
    return ControlRecord(*[0.0] * len(CONTROL_FIELDS))._replace(**kw)


def nav(**kw) -> NavRecord:
    base = dict(north_m=40.0, east_m=-25.0, vn_m_s=3.0, ve_m_s=4.0, vd_m_s=-1.5, landed_state=2.0,
                battery_v=15.2, battery_a=12.34, battery_used_mah=400.0, battery_remaining=0.8)
    base.update(kw)
    return NavRecord(*[math.nan] * len(NAV_FIELDS))._replace(**base)


def view(**kw) -> nm.NavView:
    base = dict(time_us=T_US, armed=True, origin=ORIGIN, home=HOME, home_ned_m=HOME_NED,
                control=control(yaw_rad=math.radians(30.0), z_m=-10.0, u1_n=HOVER_N,
                                omega1_rad_s=OMEGA_MAX, omega2_rad_s=400.0, omega3_rad_s=0.0, omega4_rad_s=900.0),
                nav=nav(), omega_max_rad_s=OMEGA_MAX, hover_thrust_n=HOVER_N)
    base.update(kw)
    return nm.NavView(**base)


def wire(msg, src=(1, 1)):
    """``msg`` as a ground station decodes it: packed by the vehicle, parsed by another instance."""
    assert msg is not None
    tx = M.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    rx = M.MAVLink(None)
    rx.robust_parsing = False
    out = rx.parse_buffer(bytearray(msg.pack(tx)))
    assert out is not None and len(out) == 1, out
    assert out[0].get_type() == msg.get_type()
    return out[0]


# -- GLOBAL_POSITION_INT ------------------------------------------------------------------------
def test_global_position_int_matches_the_shared_projection():
    v = view()
    m = wire(nm.global_position_int(v))
    p = to_global(ORIGIN, 40.0, -25.0, -10.0)
    assert m.time_boot_ms == T_US // 1000
    assert m.lat == round(p.lat_deg * 1e7) and m.lon == round(p.lon_deg * 1e7)
    assert m.alt == round((488.0 + 10.0) * 1000)
    assert m.relative_alt == round((p.alt_m - HOME.alt_m) * 1000) == 9500      # home is 0.5 m up
    assert (m.vx, m.vy, m.vz) == (300, 400, -150)
    assert m.hdg == 3000


def test_global_position_int_relative_to_origin_before_home():
    m = wire(nm.global_position_int(view(home=None, home_ned_m=None, armed=False)))
    assert m.relative_alt == 10_000


@pytest.mark.parametrize("yaw_deg, hdg", [(0.0, 0), (-90.0, 27000), (-0.001, 0), (-0.01, 35999),
                                          (359.996, 0), (359.99, 35999), (180.0, 18000), (720.5, 50)])
def test_heading_wraps_into_0_to_35999(yaw_deg, hdg):
    m = wire(nm.global_position_int(view(control=control(yaw_rad=math.radians(yaw_deg)))))
    assert m.hdg == hdg and 0 <= m.hdg <= 35999


def test_heading_unknown_is_uint16_max():
    assert wire(nm.global_position_int(view(control=control(yaw_rad=math.nan)))).hdg == UINT16_MAX


def test_no_position_messages_before_the_origin():
    v = view(origin=None, home=None, home_ned_m=None, armed=False)
    assert nm.global_position_int(v) is None
    assert nm.local_position_ned(v) is None
    assert nm.vfr_hud(v) is None
    assert nm.home_position(v) is None


# -- GPS_RAW_INT --------------------------------------------------------------------------------
def test_gps_raw_int_3d_fix_once_the_origin_is_known():
    m = wire(nm.gps_raw_int(view()))
    p = to_global(ORIGIN, 40.0, -25.0, -10.0)
    assert m.fix_type == M.GPS_FIX_TYPE_3D_FIX and m.satellites_visible == 10
    assert m.time_usec == T_US
    assert (m.lat, m.lon, m.alt) == (round(p.lat_deg * 1e7), round(p.lon_deg * 1e7), 498_000)
    assert (m.eph, m.epv) == (80, 120)                       # HDOP 0.8, VDOP 1.2 (x100)
    assert m.vel == 500                                      # |(3, 4)| m/s
    assert m.cog == round(math.degrees(math.atan2(4.0, 3.0)) * 100)
    assert m.h_acc > 0 and m.v_acc > 0


def test_gps_raw_int_course_west_wraps():
    m = wire(nm.gps_raw_int(view(nav=nav(vn_m_s=0.0, ve_m_s=-2.0))))
    assert m.cog == 27000 and m.vel == 200


def test_gps_raw_int_no_fix_before_the_origin():
    m = wire(nm.gps_raw_int(view(origin=None, home=None, home_ned_m=None)))
    assert m.fix_type == M.GPS_FIX_TYPE_NO_FIX and m.satellites_visible == 0
    assert (m.lat, m.lon) == (0, 0)
    assert (m.eph, m.epv, m.vel, m.cog) == (UINT16_MAX,) * 4


# -- LOCAL_POSITION_NED, HOME_POSITION, EXTENDED_SYS_STATE ----------------------------------------
def test_local_position_ned_full_state():
    m = wire(nm.local_position_ned(view()))
    assert m.time_boot_ms == T_US // 1000
    assert (m.x, m.y, m.z) == (40.0, -25.0, -10.0)
    assert (m.vx, m.vy, m.vz) == (3.0, 4.0, -1.5)


def test_home_position():
    m = wire(nm.home_position(view()))
    assert (m.latitude, m.longitude) == (round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7))
    assert m.altitude == 488_500
    assert (m.x, m.y, m.z) == pytest.approx(HOME_NED)
    assert list(m.q) == [1.0, 0.0, 0.0, 0.0]
    assert (m.approach_x, m.approach_y, m.approach_z) == (0.0, 0.0, 0.0)
    assert m.time_usec == T_US


def test_home_position_local_from_the_projection_when_not_given():
    m = wire(nm.home_position(view(home_ned_m=None)))
    assert (m.x, m.y, m.z) == pytest.approx(to_local(ORIGIN, HOME), abs=1e-4)


def test_no_home_position_before_home():
    assert nm.home_position(view(home=None, home_ned_m=None)) is None


@pytest.mark.parametrize("landed, expected", [(1.0, M.MAV_LANDED_STATE_ON_GROUND), (2.0, M.MAV_LANDED_STATE_IN_AIR),
                                              (3.0, M.MAV_LANDED_STATE_TAKEOFF), (4.0, M.MAV_LANDED_STATE_LANDING),
                                              (math.nan, M.MAV_LANDED_STATE_UNDEFINED), (9.0, 0), (1.5, 0)])
def test_extended_sys_state(landed, expected):
    m = wire(nm.extended_sys_state(view(nav=nav(landed_state=landed))))
    assert m.vtol_state == M.MAV_VTOL_STATE_UNDEFINED and m.landed_state == expected


# -- VFR_HUD ------------------------------------------------------------------------------------
def test_vfr_hud():
    m = wire(nm.vfr_hud(view()))
    assert m.airspeed == pytest.approx(5.0) and m.groundspeed == pytest.approx(5.0)
    assert m.heading == 30
    assert m.throttle == 50                                  # hover thrust reads 50 %
    assert m.alt == pytest.approx(498.0)
    assert m.climb == pytest.approx(1.5)


@pytest.mark.parametrize("u1, armed, throttle", [(3 * HOVER_N, True, 100), (-1.0, True, 0), (0.5 * HOVER_N, True, 25),
                                                 (HOVER_N, False, 0), (math.nan, True, 0)])
def test_vfr_hud_throttle_clamped(u1, armed, throttle):
    m = wire(nm.vfr_hud(view(armed=armed, control=control(u1_n=u1))))
    assert m.throttle == throttle


def test_vfr_hud_heading_wraps():
    assert wire(nm.vfr_hud(view(control=control(yaw_rad=math.radians(-0.2))))).heading == 0
    assert wire(nm.vfr_hud(view(control=control(yaw_rad=math.radians(-1.0))))).heading == 359


# -- BATTERY_STATUS -----------------------------------------------------------------------------
def mavsdk_voltage_v(m) -> float:
    """MAVSDK's battery voltage: cells summed up to the first UINT16_MAX, plus voltages_ext > 1."""
    total = 0
    for cell in m.voltages:
        if cell == UINT16_MAX:
            break
        total += cell
    return (total + sum(c for c in m.voltages_ext if 1 < c < UINT16_MAX)) / 1000.0


def test_battery_status():
    m = wire(nm.battery_status(view()))
    assert (m.id, m.battery_function, m.type) == (0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO)
    assert m.temperature == 32767                            # INT16_MAX: unknown
    assert list(m.voltages) == [15200] + [UINT16_MAX] * 9
    assert mavsdk_voltage_v(m) == pytest.approx(15.2)
    assert list(m.voltages_ext) == [0, 0, 0, 0]
    assert m.current_battery == 1234 and m.current_consumed == 400 and m.energy_consumed == -1
    assert m.battery_remaining == 80
    capacity_mah = 400.0 / (1 - 0.8)
    assert m.time_remaining == round((capacity_mah - 400.0) / 12340.0 * 3600)
    assert m.charge_state == M.MAV_BATTERY_CHARGE_STATE_OK


def test_battery_cells_spill_above_uint16_max_minus_one():
    cells = nm.battery_cells_mv(140.0)
    assert cells[:3] == [65534, 65534, 140000 - 2 * 65534] and cells[3:] == [UINT16_MAX] * 7
    assert sum(c for c in cells if c != UINT16_MAX) == 140000


@pytest.mark.parametrize("remaining, state", [(0.5, M.MAV_BATTERY_CHARGE_STATE_OK),
                                              (0.15, M.MAV_BATTERY_CHARGE_STATE_LOW),
                                              (0.07, M.MAV_BATTERY_CHARGE_STATE_CRITICAL),
                                              (0.02, M.MAV_BATTERY_CHARGE_STATE_EMERGENCY),
                                              (math.nan, M.MAV_BATTERY_CHARGE_STATE_UNDEFINED)])
def test_battery_charge_state(remaining, state):
    assert wire(nm.battery_status(view(nav=nav(battery_remaining=remaining)))).charge_state == state


def test_battery_unknowns():
    m = wire(nm.battery_status(view(nav=nav(battery_v=math.nan, battery_a=math.nan, battery_used_mah=math.nan,
                                            battery_remaining=math.nan))))
    assert list(m.voltages) == [UINT16_MAX] * 10 and mavsdk_voltage_v(m) == 0.0
    assert (m.current_battery, m.current_consumed, m.battery_remaining, m.time_remaining) == (-1, -1, -1, 0)


def test_battery_remaining_rounds_up_and_full_has_no_time_estimate():
    m = wire(nm.battery_status(view(nav=nav(battery_remaining=0.801, battery_used_mah=0.0))))
    assert m.battery_remaining == 81 and m.time_remaining == 0


# -- SYS_STATUS ---------------------------------------------------------------------------------
#: the bits MAVSDK reads for Telemetry.health(), as docs/telemetry.md lists them
GYRO, ACCEL, MAG = M.MAV_SYS_STATUS_SENSOR_3D_GYRO, M.MAV_SYS_STATUS_SENSOR_3D_ACCEL, M.MAV_SYS_STATUS_SENSOR_3D_MAG
GPS, PREARM = M.MAV_SYS_STATUS_SENSOR_GPS, M.MAV_SYS_STATUS_PREARM_CHECK
HEALTH_BITS = {"is_gyrometer_calibration_ok": GYRO, "is_accelerometer_calibration_ok": ACCEL,
               "is_magnetometer_calibration_ok": MAG, "is_global_position_ok": GPS,
               "is_local_position_ok": GPS, "is_armable": PREARM}
BATTERY = nm.Battery(15.2, 12.34, 400.0, 0.8)


def mavsdk_health(s, home_received: bool) -> dict[str, bool]:
    """MAVSDK 3's Telemetry.health() from one decoded SYS_STATUS (PX4 autopilot), restated here:
    a sensor flag needs the bit present and healthy (enabled is not read); accel needs health only
    for PX4; local position is GPS, optical flow or vision; home is any HOME_POSITION received."""
    def ok(bit):
        return bool(s.onboard_control_sensors_present & bit and s.onboard_control_sensors_health & bit)
    gps = ok(GPS)
    return {"is_gyrometer_calibration_ok": ok(GYRO),
            "is_accelerometer_calibration_ok": bool(s.onboard_control_sensors_health & ACCEL),
            "is_magnetometer_calibration_ok": ok(MAG), "is_global_position_ok": gps,
            "is_local_position_ok": gps or ok(M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW)
            or ok(M.MAV_SYS_STATUS_SENSOR_VISION_POSITION),
            "is_home_position_ok": home_received,
            "is_armable": bool(s.onboard_control_sensors_health & PREARM)}


def ready(**kw):
    args = dict(plant_ok=True, fallback=False, errors=ERRORS, battery=BATTERY, position_ok=True, home_ok=True,
                armable=True)
    args.update(kw)
    return wire(nm.sys_status(**args))


def test_the_module_names_the_same_health_bits():
    assert nm.MAVSDK_HEALTH_BITS == HEALTH_BITS


def test_ready_vehicle_sets_every_bit_mavsdk_reads_in_present_enabled_and_health():
    s = ready()
    for flag, bit in HEALTH_BITS.items():
        assert s.onboard_control_sensors_present & bit, flag
        assert s.onboard_control_sensors_enabled & bit, flag
        assert s.onboard_control_sensors_health & bit, flag
    home = wire(nm.home_position(view()))
    health = mavsdk_health(s, home_received=home.get_type() == "HOME_POSITION")
    assert all(health.values()), health
    assert health["is_global_position_ok"] and health["is_home_position_ok"]    # what MAVSDK's examples wait for


def test_sys_status_battery_and_errors():
    s = ready()
    assert (s.voltage_battery, s.current_battery, s.battery_remaining) == (15200, 1234, 80)
    assert (s.errors_comm, s.errors_count1, s.errors_count2, s.errors_count3, s.errors_count4) == (7, 1, 2, 3, UINT16_MAX)
    assert s.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE     # MAVProxy: clear = breach
    assert s.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_BATTERY


def test_sys_status_battery_unknown():
    s = ready(battery=None)
    assert (s.voltage_battery, s.current_battery, s.battery_remaining) == (UINT16_MAX, -1, -1)
    assert not s.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_BATTERY


def test_without_plant_samples_gyro_accel_ahrs_and_position_are_unhealthy():
    s = ready(plant_ok=False)
    for bit in (GYRO, ACCEL, M.MAV_SYS_STATUS_AHRS, GPS):
        assert s.onboard_control_sensors_present & bit
        assert not s.onboard_control_sensors_health & bit
    health = mavsdk_health(s, home_received=False)
    assert not health["is_gyrometer_calibration_ok"] and not health["is_accelerometer_calibration_ok"]
    assert not health["is_global_position_ok"] and not health["is_local_position_ok"]
    assert health["is_magnetometer_calibration_ok"]


def test_without_position_the_position_flags_are_false():
    s = ready(position_ok=False)
    assert not s.onboard_control_sensors_health & GPS
    assert not s.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    health = mavsdk_health(s, home_received=True)
    assert not health["is_global_position_ok"] and not health["is_local_position_ok"]
    assert health["is_armable"] and health["is_gyrometer_calibration_ok"]


def test_not_armable_clears_prearm_check_only():
    ok, s = ready(), ready(armable=False)
    assert ok.onboard_control_sensors_health & ~s.onboard_control_sensors_health == PREARM
    assert not mavsdk_health(s, True)["is_armable"]


def test_fallback_clears_attitude_stabilization():
    s = ready(fallback=True)
    assert not s.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    assert s.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL


def test_home_ok_sets_no_bit():
    assert ready(home_ok=False).onboard_control_sensors_health == ready().onboard_control_sensors_health


# -- SERVO_OUTPUT_RAW, SYSTEM_TIME --------------------------------------------------------------
def test_servo_output_raw_pwm():
    m = wire(nm.servo_output_raw(view()))
    assert m.port == 0 and m.time_usec == T_US & 0xFFFFFFFF
    assert (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw) == (2000, 1500, 1000, 2000)   # 900 clamps
    assert (m.servo5_raw, m.servo8_raw) == (0, 0)


def test_servo_output_raw_disarmed_is_1000():
    m = wire(nm.servo_output_raw(view(armed=False)))
    assert (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw) == (1000,) * 4


def test_system_time_is_simulation_time():
    m = wire(nm.system_time(view()))
    assert m.time_boot_ms == T_US // 1000 and m.time_unix_usec == 0


def test_time_boot_ms_wraps_like_the_uint32_field():
    t = (2**32 + 5) * 1000
    assert wire(nm.system_time(view(time_us=t))).time_boot_ms == 5


# -- TIMESYNC, PING -----------------------------------------------------------------------------
def test_timesync_answers_a_request_with_simulation_time_in_ns():
    req = wire(M.MAVLink_timesync_message(0, 1_700_000_000_123_456_789), src=(255, 190))
    reply = wire(timesync_reply(req, 2_500_000))
    assert reply.tc1 == 2_500_000_000 and reply.ts1 == 1_700_000_000_123_456_789


def test_timesync_ignores_answers():
    assert timesync_reply(wire(M.MAVLink_timesync_message(5, 7)), 1_000) is None


def test_timesync_answer_at_time_zero_is_not_a_request():
    reply = timesync_reply(wire(M.MAVLink_timesync_message(0, 42)), 0)
    assert reply.tc1 > 0 and reply.ts1 == 42


def test_ping_answers_a_request_to_the_sender():
    req = wire(M.MAVLink_ping_message(123_456, 17, 0, 0), src=(255, 190))
    reply = wire(ping_reply(req, T_US, 1, 1), src=(1, 1))
    assert (reply.time_usec, reply.seq, reply.target_system, reply.target_component) == (123_456, 17, 255, 190)


@pytest.mark.parametrize("target", [(1, 1), (255, 0), (0, 190)])
def test_ping_ignores_answers(target):
    assert ping_reply(wire(M.MAVLink_ping_message(1, 2, *target), src=(255, 190)), T_US, 1, 1) is None


def test_ping_ignores_its_own_echo():
    assert ping_reply(wire(M.MAVLink_ping_message(1, 2, 0, 0), src=(1, 1)), T_US, 1, 1) is None


def test_numpy_scalars_are_numbers():
    np = pytest.importorskip("numpy")
    v = view(nav=nav(battery_v=np.float32(15.2), battery_remaining=np.float64(0.5)),
             control=control(yaw_rad=np.float32(math.pi / 2), u1_n=np.float32(HOVER_N)))
    assert wire(nm.battery_status(v)).voltages[0] == 15200
    assert wire(nm.global_position_int(v)).hdg == 9000
    assert wire(nm.vfr_hud(v)).throttle == 50


def test_origin_is_the_shared_geo_point():
    assert isinstance(view().origin, GeoPoint) and view().origin == ORIGIN
