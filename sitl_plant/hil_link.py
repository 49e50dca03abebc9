"""The plant side of the PX4-style HIL link: message contract (encode samples, decode commands).

Plant -> firmware, once per sample, in this order:
  HIL_STATE_QUATERNION  time_usec = simulation time [us]; the ground truth, with the optional legacy truth-mode noise
                        (sitl_plant.truth): attitude quaternion, body rates [rad/s], lat/lon [degE7] and
                        alt [mm AMSL] about HOME, NED velocity [cm/s], NED acceleration [mG]. A firmware
                        flying on the truth (EST_SOURCE 0) runs its iteration on this message.
  HIL_GPS               only on the samples where a fix is due (rate [sensors.gps] rate_hz, from t = 0);
                        same time_usec (when sent); the state measured delay_s earlier, with noise:
                        fix_type (GPS_FIX_TYPE), lat/lon [degE7] and alt [mm AMSL] about HOME (the projection of
                        HIL_STATE_QUATERNION), eph/epv [cm] (accuracy, as PX4 reads them), vel = ground speed
                        [cm/s], vn/ve/vd [cm/s NED], cog [cdeg, 0..35999] = atan2(ve, vn), satellites_visible,
                        id 0, yaw 0 (none). Without a fix (fix_type < 2): lat/lon/alt and vn/ve/vd 0,
                        eph/epv/vel/cog 65535 (unknown)
  HIL_SENSOR            same time_usec; the realistic sensor models (sitl_plant.sensors):
                        xacc..zacc specific force [m/s^2], xgyro..zgyro [rad/s], xmag..zmag [gauss], all
                        body frame; abs_pressure [hPa] (ISA pressure at the true altitude HOME_ALT_M - NED z,
                        with the barometer's noise and drift), pressure_alt [m AMSL] (the ISA altitude of that
                        pressure), temperature [degC] (ISA, true altitude); fields_updated = 0x1FFF.
                        Last: a firmware flying on its own estimate (EST_SOURCE 1) runs its iteration
                        on it, as PX4's does, with the sample's truth and GPS already received
                        (RotorPy's order too: state, then sensor)
Firmware -> plant, once per sample:
  COMMAND_LONG          MAV_CMD_INJECT_FAILURE, before the answer, when a failure is injected (simlink.failures):
                        applied before the step that answer commands (sitl_plant.failures)
  HIL_ACTUATOR_CONTROLS time_usec echoing the sample; controls[0..3] = omega_i / omega_max in [0, 1];
                        mode bit MAV_MODE_FLAG_SAFETY_ARMED; flags bit 0 = lockstep
A firmware ignores the messages it does not use (the paper's firmware reads HIL_STATE_QUATERNION only).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from simlink.geo import PX4_SITL_HOME, to_global
from simlink.hil import ARMED_BIT
from sitl_plant.gps import GpsFix
from sitl_plant.sensors import SensorSample
from simlink.gravity import STANDARD_GRAVITY_M_S2

#: the NED origin: PX4's default SITL home (Zurich), WGS-84; flat-earth projection around it
HOME = PX4_SITL_HOME
HOME_ALT_M = HOME.alt_m
FIELDS_UPDATED_ALL = 0x1FFF   # accel, gyro, mag (bits 0-8), abs/diff pressure, pressure alt, temperature
UNKNOWN_U16 = 65535           # HIL_GPS eph, epv, vel, cog: unknown
GPS_FIX_TYPE_2D_FIX = mavlink2.GPS_FIX_TYPE_2D_FIX
#: HIL_SENSOR fields_updated bits of each sensor (HIL_SENSOR_UPDATED_FLAGS): cleared while it is off
SENSOR_BITS = {"accel": 0b111, "gyro": 0b111 << 3, "mag": 0b111 << 6, "baro": 0b1111 << 9}


def _clip_i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


def _clip_u16(v: float) -> int:
    """A known uint16 value: 0 .. 65534 (65535 means unknown)."""
    return max(0, min(UNKNOWN_U16 - 1, int(round(v))))


def gps_message(fix: GpsFix):
    """HIL_GPS for one fix."""
    if fix.fix_type < GPS_FIX_TYPE_2D_FIX:
        return mavlink2.MAVLink_hil_gps_message(fix.time_us, fix.fix_type, 0, 0, 0, UNKNOWN_U16, UNKNOWN_U16,
                                                UNKNOWN_U16, 0, 0, 0, UNKNOWN_U16, fix.satellites_visible, 0, 0)
    lat, lon, alt_m = to_global(HOME, *fix.position_ned_m)
    vn, ve, vd = fix.velocity_ned_m_s
    cog_cdeg = round(math.degrees(math.atan2(ve, vn)) * 100.0) % 36000
    return mavlink2.MAVLink_hil_gps_message(
        fix.time_us, fix.fix_type, int(round(lat * 1e7)), int(round(lon * 1e7)),
        max(-2**31, min(2**31 - 1, round(alt_m * 1000.0))), _clip_u16(fix.eph_m * 100.0), _clip_u16(fix.epv_m * 100.0),
        _clip_u16(math.hypot(vn, ve) * 100.0), _clip_i16(vn * 100), _clip_i16(ve * 100), _clip_i16(vd * 100),
        cog_cdeg, fix.satellites_visible, 0, 0)


def sample_messages(time_us: int, s: SensorSample) -> tuple:
    """HIL_STATE_QUATERNION, HIL_GPS (when a fix is sent at this sample) and HIL_SENSOR for one sample."""
    b = s.baro
    updated = FIELDS_UPDATED_ALL
    for name in s.off:
        updated &= ~SENSOR_BITS[name]
    sensor = mavlink2.MAVLink_hil_sensor_message(
        time_us, *s.accel_m_s2, *s.gyro_rad_s, *s.mag_gauss, b.abs_pressure_hpa, 0.0, b.pressure_alt_m,
        b.temperature_c, updated, 0)
    state = state_message(time_us, s.truth)
    if s.gps is None:
        return state, sensor
    return state, gps_message(s.gps), sensor


def state_message(time_us: int, m) -> object:
    """HIL_STATE_QUATERNION of the truth ``m`` (:class:`sitl_plant.truth` measurement)."""
    lat, lon, alt_amsl_m = to_global(HOME, *m.position_ned_m)
    alt_mm = round(alt_amsl_m * 1000.0)
    vn, ve, vd = m.velocity_ned_m_s
    an, ae, ad = m.accel_ned_m_s2
    return mavlink2.MAVLink_hil_state_quaternion_message(
        time_us, list(m.q), *m.rates_rad_s, int(round(lat * 1e7)), int(round(lon * 1e7)),
        max(-2**31, min(2**31 - 1, alt_mm)), _clip_i16(vn * 100), _clip_i16(ve * 100), _clip_i16(vd * 100),
        0, 0, _clip_i16(an / STANDARD_GRAVITY_M_S2 * 1000), _clip_i16(ae / STANDARD_GRAVITY_M_S2 * 1000),
        _clip_i16(ad / STANDARD_GRAVITY_M_S2 * 1000))


@dataclass
class CommandCheck:
    """Validation of incoming HIL_ACTUATOR_CONTROLS: holds the last valid command, counts the rest."""

    controls: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    armed: bool = False
    accepted: int = 0
    rejected_nonfinite: int = 0
    clamped: int = 0

    def accept(self, msg) -> str | None:
        """Take a command; return a warning text when it was rejected or clamped, else None."""
        c = list(msg.controls[:4])
        if not all(math.isfinite(v) for v in c):
            self.rejected_nonfinite += 1
            return f"non-finite controls {c}: holding last valid command"
        warning = None
        if any(v < 0.0 or v > 1.0 for v in c):
            self.clamped += 1
            c = [min(max(v, 0.0), 1.0) for v in c]
            warning = f"controls out of [0, 1]: clamped to {c}"
        self.controls = tuple(c)
        self.armed = bool(msg.mode & ARMED_BIT)
        self.accepted += 1
        return warning
