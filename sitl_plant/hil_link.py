"""The plant side of the PX4-style HIL link: message contract (encode samples, decode commands).

Plant -> firmware, once per sample, in this order:
  HIL_SENSOR            time_usec = simulation time [us]; gyro [rad/s], accel [m/s^2], mag [gauss],
                        abs_pressure [hPa], pressure_alt [m AMSL], temperature [degC]: all three the ISA
                        atmosphere (sitl_plant.atmosphere) at the altitude HOME_ALT_M - NED z of the
                        measured position; fields_updated = 0x1FFF
  HIL_STATE_QUATERNION  same time_usec; measured attitude quaternion, body rates [rad/s],
                        lat/lon [degE7] and alt [mm AMSL] (the same altitude) about HOME,
                        NED velocity [cm/s], accel [mG]
Firmware -> plant, once per sample:
  HIL_ACTUATOR_CONTROLS time_usec echoing the sample; controls[0..3] = omega_i / omega_max in [0, 1];
                        mode bit MAV_MODE_FLAG_SAFETY_ARMED; flags bit 0 = lockstep
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from simlink.geo import PX4_SITL_HOME, to_global
from simlink.hil import ARMED_BIT
from sitl_plant import atmosphere
from sitl_plant.sensors import Measurement

#: the NED origin: PX4's default SITL home (Zurich), WGS-84; flat-earth projection around it
HOME = PX4_SITL_HOME
HOME_ALT_M = HOME.alt_m
FIELDS_UPDATED_ALL = 0x1FFF   # accel, gyro, mag (bits 0-8), abs/diff pressure, pressure alt, temperature


def _clip_i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


def sample_messages(time_us: int, m: Measurement) -> tuple:
    """HIL_SENSOR and HIL_STATE_QUATERNION for one sample."""
    lat, lon, alt_amsl_m = to_global(HOME, *m.position_ned_m)   # one altitude for baro and HIL_STATE_QUATERNION
    alt_mm = round(alt_amsl_m * 1000.0)
    sensor = mavlink2.MAVLink_hil_sensor_message(
        time_us, *m.accel_m_s2, *m.gyro_rad_s, *m.mag_gauss, atmosphere.pressure_hpa(alt_amsl_m), 0.0, alt_amsl_m,
        atmosphere.temperature_c(alt_amsl_m), FIELDS_UPDATED_ALL, 0)
    vn, ve, vd = m.velocity_ned_m_s
    an, ae, ad = m.accel_ned_m_s2
    state = mavlink2.MAVLink_hil_state_quaternion_message(
        time_us, list(m.q), *m.gyro_rad_s, int(round(lat * 1e7)), int(round(lon * 1e7)),
        max(-2**31, min(2**31 - 1, alt_mm)), _clip_i16(vn * 100), _clip_i16(ve * 100), _clip_i16(vd * 100),
        0, 0, _clip_i16(an / 9.80665 * 1000), _clip_i16(ae / 9.80665 * 1000), _clip_i16(ad / 9.80665 * 1000))
    return sensor, state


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
