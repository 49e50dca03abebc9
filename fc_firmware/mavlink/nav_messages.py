"""Navigation, battery and status telemetry a stock ground station expects (pure builders).

Each builder takes a :class:`NavView` (what the firmware knows at one instant of simulation
time) and returns one pymavlink message, or ``None`` where the message would carry nothing
true (no local origin yet, no home yet). No sockets, no clocks: ``time_boot_ms`` is
``time_us // 1000`` of the simulation time everywhere.

What MAVSDK (and so ``mavsdk.telemetry``) derives from each message and SYS_STATUS bit is listed
in docs/telemetry.md. In short: the health flags come from SYS_STATUS (GPS present + healthy for
the global and local position flags, PREARM_CHECK healthy for "armable", gyro / accel / mag
health for the calibration flags) and from receiving HOME_POSITION at all (home).

Wire conventions: integers out of a field's range are clamped; a value that is not finite is
sent as the field's "unknown" marker where MAVLink defines one (UINT16_MAX, -1, ...).
"""
from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.mavlink.messages import SENSORS, SENSORS_FROM_PLANT
from fc_firmware.logger.records import ControlRecord, NavRecord
from fc_firmware.setpoints.follow import CAP_VELOCITY, TargetFix
from fc_firmware.setpoints.orbit import OrbitPlan
from simlink.geo import GeoPoint, to_global, to_local

M = mavlink2
UINT8_MAX, UINT16_MAX, INT16_MAX, INT32_MAX = 255, 65535, 32767, 2**31 - 1
UINT32_MASK = 0xFFFFFFFF

#: what the simulated GPS receiver reports once the origin is known (a good open-sky fix)
GPS_SATELLITES = 10
GPS_HDOP, GPS_VDOP = 0.8, 1.2              # dilution of precision (unitless; the wire carries x100)
GPS_H_ACC_MM, GPS_V_ACC_MM, GPS_VEL_ACC_MM_S = 300, 500, 100
#: battery charge-state thresholds on the remaining fraction (PX4's BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR)
BAT_LOW, BAT_CRITICAL, BAT_EMERGENCY = 0.15, 0.07, 0.05
BATTERY_CELLS = 10                          # BATTERY_STATUS.voltages length

#: SYS_STATUS bits this module adds to the attitude firmware's set (messages.SENSORS)
NAV_SENSORS = (M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
               | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK)
PRESENT = SENSORS | NAV_SENSORS
#: the bits MAVSDK's Telemetry.health() reads (docs/telemetry.md): present, enabled and healthy when ready
MAVSDK_HEALTH_BITS = {
    "is_gyrometer_calibration_ok": M.MAV_SYS_STATUS_SENSOR_3D_GYRO,
    "is_accelerometer_calibration_ok": M.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
    "is_magnetometer_calibration_ok": M.MAV_SYS_STATUS_SENSOR_3D_MAG,
    "is_global_position_ok": M.MAV_SYS_STATUS_SENSOR_GPS,
    "is_local_position_ok": M.MAV_SYS_STATUS_SENSOR_GPS,
    "is_armable": M.MAV_SYS_STATUS_PREARM_CHECK,
}


class NavView(NamedTuple):
    """What the telemetry builders read about the vehicle at one instant."""
    time_us: int                       # simulation time
    armed: bool
    origin: GeoPoint | None            # the local NED origin (first plant sample), None before it
    home: GeoPoint | None              # the first position, set again at arming (PX4); None before
    home_ned_m: tuple[float, float, float] | None
    control: ControlRecord             # attitude, rates, z_m (NED down from origin), u1_n, omega1..4_rad_s
    nav: NavRecord                     # north_m, east_m, vn/ve/vd_m_s, landed_state, battery_*, ...
    omega_max_rad_s: float             # rotor speed at full command (for PWM / throttle)
    hover_thrust_n: float              # for VFR_HUD throttle


class Battery(NamedTuple):
    """The battery as SYS_STATUS reports it (a NaN field is sent as "not measured")."""

    voltage_v: float
    current_a: float
    used_mah: float
    remaining: float                   # 0..1


def battery_of(nav: NavRecord) -> Battery:
    return Battery(nav.battery_v, nav.battery_a, nav.battery_used_mah, nav.battery_remaining)


# -- wire helpers ------------------------------------------------------------------------------
def _finite(x: float) -> bool:
    try:
        return math.isfinite(x)             # numpy scalars too
    except TypeError:
        return False


def _int(x: float, lo: int, hi: int, unknown: int) -> int:
    """``x`` rounded and clamped to ``lo..hi``; ``unknown`` if it is not finite."""
    return min(max(int(round(x)), lo), hi) if _finite(x) else unknown


def _cdeg(rad: float) -> int:
    """An angle as centidegrees 0..35999 (north 0, clockwise), UINT16_MAX if unknown."""
    if not _finite(rad):
        return UINT16_MAX
    return int(round(math.degrees(rad) * 100.0)) % 36000


def _ms(v: NavView) -> int:
    return (v.time_us // 1000) & UINT32_MASK


def _down_m(v: NavView) -> float:
    return v.control.z_m


def _position(v: NavView) -> GeoPoint | None:
    """The vehicle's geographic position, None before the origin is known."""
    if v.origin is None:
        return None
    return to_global(v.origin, v.nav.north_m, v.nav.east_m, _down_m(v))


def _ground_speed(v: NavView) -> float:
    return math.hypot(v.nav.vn_m_s, v.nav.ve_m_s)


def _lat_lon_alt(p: GeoPoint) -> tuple[int, int, int]:
    return (_int(p.lat_deg * 1e7, -900000000, 900000000, 0), _int(p.lon_deg * 1e7, -1800000000, 1800000000, 0),
            _int(p.alt_m * 1000.0, -INT32_MAX, INT32_MAX, 0))


# -- position ----------------------------------------------------------------------------------
def global_position_int(v: NavView) -> Any:
    """GLOBAL_POSITION_INT (MAVSDK position(), velocity_ned(), heading()); None before the origin."""
    p = _position(v)
    if p is None:
        return None
    lat, lon, alt = _lat_lon_alt(p)
    ref = v.home if v.home is not None else v.origin     # above home, or above the origin before home
    assert ref is not None
    ref_alt_m = ref.alt_m
    relative = _int((p.alt_m - ref_alt_m) * 1000.0, -INT32_MAX, INT32_MAX, 0)
    n = v.nav
    vx, vy, vz = (_int(x * 100.0, -INT16_MAX, INT16_MAX, 0) for x in (n.vn_m_s, n.ve_m_s, n.vd_m_s))
    return M.MAVLink_global_position_int_message(_ms(v), lat, lon, alt, relative, vx, vy, vz,
                                                 _cdeg(v.control.yaw_rad))


def gps_raw_int(v: NavView) -> Any:
    """GPS_RAW_INT (MAVSDK gps_info(), raw_gps()): a 3D fix once the origin is known, else NO_FIX."""
    p = _position(v)
    if p is None:
        return M.MAVLink_gps_raw_int_message(v.time_us, M.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, UINT16_MAX, UINT16_MAX,
                                             UINT16_MAX, UINT16_MAX, 0)
    lat, lon, alt = _lat_lon_alt(p)
    speed = _ground_speed(v)
    cog = _cdeg(math.atan2(v.nav.ve_m_s, v.nav.vn_m_s)) if _finite(speed) else UINT16_MAX
    return M.MAVLink_gps_raw_int_message(
        v.time_us, M.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, int(GPS_HDOP * 100), int(GPS_VDOP * 100),
        _int(speed * 100.0, 0, UINT16_MAX - 1, UINT16_MAX), cog, GPS_SATELLITES,
        alt,                      # alt_ellipsoid: the simulated world has no geoid (MSL = ellipsoid)
        GPS_H_ACC_MM, GPS_V_ACC_MM, GPS_VEL_ACC_MM_S, 0, 0)


def local_position_ned(v: NavView) -> Any:
    """LOCAL_POSITION_NED (MAVSDK position_velocity_ned()): metres and m/s from the origin; None before it."""
    if v.origin is None:
        return None
    n = v.nav
    return M.MAVLink_local_position_ned_message(_ms(v), n.north_m, n.east_m, _down_m(v), n.vn_m_s, n.ve_m_s,
                                                n.vd_m_s)


def home_position(v: NavView) -> Any:
    """HOME_POSITION (MAVSDK home(), and is_home_position_ok once any arrives); None without a home."""
    if v.home is None:
        return None
    lat, lon, alt = _lat_lon_alt(v.home)
    if v.home_ned_m is not None:
        x, y, z = v.home_ned_m
    elif v.origin is not None:
        x, y, z = to_local(v.origin, v.home)
    else:
        x = y = z = 0.0
    return M.MAVLink_home_position_message(lat, lon, alt, x, y, z, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, v.time_us)


# -- state -------------------------------------------------------------------------------------
def extended_sys_state(v: NavView) -> Any:
    """EXTENDED_SYS_STATE (MAVSDK landed_state(), in_air()): not a VTOL; the navigator's landed state."""
    landed = v.nav.landed_state
    valid = _finite(landed) and landed == int(landed) and 0 <= landed <= M.MAV_LANDED_STATE_LANDING
    state = int(landed) if valid else M.MAV_LANDED_STATE_UNDEFINED
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, state)


def throttle_percent(v: NavView) -> int:
    """Collective thrust command as a throttle: 50 % at hover (u1 / (2 hover thrust)), 0 disarmed."""
    if not v.armed or not _finite(v.hover_thrust_n) or v.hover_thrust_n <= 0.0:
        return 0
    return _int(100.0 * v.control.u1_n / (2.0 * v.hover_thrust_n), 0, 100, 0)


def vfr_hud(v: NavView) -> Any:
    """VFR_HUD (MAVSDK fixedwing_metrics(); QGC's and MAVProxy's HUD); None before the origin."""
    p = _position(v)
    if p is None:
        return None
    speed = _ground_speed(v)
    heading = _cdeg(v.control.yaw_rad)
    heading_deg = 0 if heading == UINT16_MAX else int(round(heading / 100.0)) % 360
    return M.MAVLink_vfr_hud_message(speed, speed, heading_deg, throttle_percent(v), p.alt_m, -v.nav.vd_m_s)


def _charge_state(remaining: float) -> int:
    if not _finite(remaining):
        return M.MAV_BATTERY_CHARGE_STATE_UNDEFINED
    if remaining <= BAT_EMERGENCY:
        return M.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    if remaining <= BAT_CRITICAL:
        return M.MAV_BATTERY_CHARGE_STATE_CRITICAL
    if remaining <= BAT_LOW:
        return M.MAV_BATTERY_CHARGE_STATE_LOW
    return M.MAV_BATTERY_CHARGE_STATE_OK


def battery_cells_mv(voltage_v: float) -> list[int]:
    """BATTERY_STATUS.voltages without per-cell measurement: the total in cell 0, the rest UINT16_MAX;
    above UINT16_MAX - 1 mV, cell 0 holds UINT16_MAX - 1 and the remainder spills into cell 1, ..."""
    cells = [UINT16_MAX] * BATTERY_CELLS
    if not _finite(voltage_v):
        return cells
    left = max(int(round(voltage_v * 1000.0)), 0)
    for i in range(BATTERY_CELLS):
        cells[i] = min(left, UINT16_MAX - 1)
        left -= cells[i]
        if left <= 0:
            break
    return cells


def _percent(remaining: float) -> int:
    """Remaining fraction as MAVLink's int8 percent (rounded up, as PX4), -1 unknown."""
    return min(max(math.ceil(remaining * 100.0), 0), 100) if _finite(remaining) else -1


def time_remaining_s(b: Battery) -> int:
    """Seconds to empty at the present current (capacity inferred from used / (1 - remaining)), 0 unknown."""
    if not all(_finite(x) for x in b) or b.current_a <= 0.0 or b.used_mah <= 0.0 or not 0.0 < b.remaining < 1.0:
        return 0
    left_mah = b.used_mah * b.remaining / (1.0 - b.remaining)
    return _int(left_mah / (b.current_a * 1000.0) * 3600.0, 0, INT32_MAX, 0)


def battery_status(v: NavView) -> Any:
    """BATTERY_STATUS (MAVSDK battery(): it sums the cells up to the first UINT16_MAX)."""
    b = battery_of(v.nav)
    return M.MAVLink_battery_status_message(
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, INT16_MAX, battery_cells_mv(b.voltage_v),
        _int(b.current_a * 100.0, 0, INT16_MAX, -1), _int(b.used_mah, 0, INT32_MAX, -1), -1,
        _percent(b.remaining), time_remaining_s(b), _charge_state(b.remaining), [0, 0, 0, 0], 0, 0)


def sys_status(plant_ok: bool, fallback: bool, errors: dict[str, int], battery: Battery | None,
               position_ok: bool, home_ok: bool, armable: bool, sensors: tuple[int, int] | None = None) -> Any:
    """SYS_STATUS: sensor bits, battery and the error counters (``errors``: comm, count1..4).

    ``plant_ok``: plant samples arrive (gyro, accel, AHRS healthy); ``fallback``: the supervisor
    fell back to the fixed law (attitude stabilisation unhealthy); ``position_ok``: the position
    is known (GPS and XY position control healthy: MAVSDK's global and local position flags);
    ``armable``: the pre-arm checks pass, and the caller passes True while armed (MAVLink:
    PREARM_CHECK is always healthy when armed). ``home_ok`` sets no bit: MAVLink has no home bit
    and MAVSDK's home flag comes from HOME_POSITION itself; it is taken so the caller states all
    five readiness inputs in one place. ``sensors``: with the onboard estimator (EST_SOURCE 1), the
    (bits covered, bits healthy) of its sensors and AHRS (:meth:`SensorHealth.bits`); the bits
    covered but not healthy are cleared.
    """
    del home_ok
    health = PRESENT if plant_ok else PRESENT & ~SENSORS_FROM_PLANT
    if sensors is not None:
        covered, healthy = sensors
        health &= ~(covered & ~healthy)
    if fallback:
        health &= ~M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    if not (position_ok and plant_ok):
        health &= ~(M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
    if not armable:
        health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
    if battery is None or _charge_state(battery.remaining) not in (M.MAV_BATTERY_CHARGE_STATE_OK,
                                                                   M.MAV_BATTERY_CHARGE_STATE_LOW):
        health &= ~M.MAV_SYS_STATUS_SENSOR_BATTERY
    health |= M.MAV_SYS_STATUS_GEOFENCE     # absent, so not failing (MAVProxy reads a clear bit as a breach)
    if battery is None:
        mv, ca, pct = UINT16_MAX, -1, -1
    else:
        mv = _int(battery.voltage_v * 1000.0, 0, UINT16_MAX - 1, UINT16_MAX)
        ca = _int(battery.current_a * 100.0, 0, INT16_MAX, -1)
        pct = _percent(battery.remaining)
    c = {k: min(int(v), UINT16_MAX) for k, v in errors.items()}
    return M.MAVLink_sys_status_message(PRESENT, PRESENT, health, 0, mv, ca, pct, 0, c["comm"], c["count1"],
                                        c["count2"], c["count3"], c["count4"], 0, 0, 0)


def servo_output_raw(v: NavView) -> Any:
    """SERVO_OUTPUT_RAW, port 0 (MAIN): rotor i as PWM 1000 + 1000 omega_i / omega_max, 1000 disarmed."""
    c = v.control
    omegas = (c.omega1_rad_s, c.omega2_rad_s, c.omega3_rad_s, c.omega4_rad_s)
    if v.armed and _finite(v.omega_max_rad_s) and v.omega_max_rad_s > 0.0:
        pwm = [_int(1000.0 + 1000.0 * w / v.omega_max_rad_s, 1000, 2000, 1000) for w in omegas]
    else:
        pwm = [1000] * 4
    return M.MAVLink_servo_output_raw_message(v.time_us & UINT32_MASK, 0, *pwm, 0, 0, 0, 0)


def system_time(v: NavView) -> Any:
    """SYSTEM_TIME: time since boot from simulation time; time_unix_usec 0 (the firmware has no calendar
    clock: simulation time is not wall time, and a made-up date would be worse than none)."""
    return M.MAVLink_system_time_message(0, _ms(v))


def orbit_execution_status(time_us: int, o: OrbitPlan, origin: GeoPoint) -> Any:
    """ORBIT_EXECUTION_STATUS while orbiting: the signed radius (positive clockwise), the centre
    (lat, lon degE7) and the altitude AMSL, in MAV_FRAME_GLOBAL (as PX4)."""
    c = to_global(origin, o.centre_ne_m[0], o.centre_ne_m[1], o.down_m)
    radius = o.radius_m if o.speed_m_s >= 0.0 else -o.radius_m
    return M.MAVLink_orbit_execution_status_message(time_us, radius, M.MAV_FRAME_GLOBAL, round(c.lat_deg * 1e7),
                                                    round(c.lon_deg * 1e7), c.alt_m)


def target_fix(m: Any, now_us: int, to_local: Callable[[float, float, float], tuple[float, float, float] | None]
               ) -> TargetFix | str:
    """FOLLOW_TARGET as a target fix at ``now_us`` (reception time), or why it is refused. The
    velocity counts only with est_capabilities bit 1 (MAVSDK sends the position only)."""
    lat, lon, alt = m.lat * 1e-7, m.lon * 1e-7, float(m.alt)
    if not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
        return f"follow target: lat {lat:.7f} / lon {lon:.7f} deg outside [-90, 90] / [-180, 180]"
    local = to_local(lat, lon, alt if math.isfinite(alt) else math.nan)
    if local is None:
        return "follow target: no position yet"
    pos = (local[0], local[1], local[2] if math.isfinite(alt) else math.nan)
    vel = tuple(float(v) for v in m.vel) if m.est_capabilities & CAP_VELOCITY else (math.nan,) * 3
    if not all(math.isfinite(v) for v in vel) and m.est_capabilities & CAP_VELOCITY:
        return "follow target: velocity not finite"
    return TargetFix(now_us, pos, vel)  # type: ignore[arg-type]
