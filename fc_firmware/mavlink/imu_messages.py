"""The IMU and barometer streams, from what the estimator receives (pure).

``HIGHRES_IMU`` (105), ``SCALED_IMU`` (26), ``RAW_IMU`` (27) and ``SCALED_PRESSURE`` (29) are built
from the last HIL_SENSOR the firmware read (:class:`~fc_firmware.estimation.inputs.SensorInput`,
as the plant sent it: before any validation), so a failure injected into the plant shows in them:
a stuck sensor repeats its values, one that is off has its ``fields_updated`` bits cleared in
HIGHRES_IMU (the other messages have no such flags: they carry its last values). Units as the
MAVLink spec gives them: HIGHRES_IMU SI (m/s², rad/s, gauss, hPa, m, °C); SCALED_IMU mG, mrad/s,
mgauss, cdegC; SCALED_PRESSURE hPa, cdegC. RAW_IMU carries the same integers as SCALED_IMU (the
simulated sensor's least significant bit is 1 mG, 1 mrad/s, 1 mgauss). Body FRD axes. Streamed
only while the firmware reads HIL_SENSOR (``EST_SOURCE`` 1, or ``EST_RATES_SRC`` 1).
"""
from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.estimation.inputs import SensorInput
from simlink.gravity import STANDARD_GRAVITY_M_S2

M = mavlink2
HIGHRES_IMU_FIELDS = 0x1FFF        # HIGHRES_IMU_UPDATED_FLAGS: the same bits as HIL_SENSOR's, 0..12
MILLI_G_PER_M_S2 = 1000.0 / STANDARD_GRAVITY_M_S2


def _i16(v: float) -> int:
    """A value as int16 (clipped at the type's range; not finite: 0)."""
    return max(-32768, min(32767, round(v))) if math.isfinite(v) else 0


def _scaled(s: SensorInput) -> list[int]:
    """xacc..zacc [mG], xgyro..zgyro [mrad/s], xmag..zmag [mgauss] as int16."""
    return ([_i16(a * MILLI_G_PER_M_S2) for a in s.accel_m_s2] + [_i16(w * 1000.0) for w in s.gyro_rad_s]
            + [_i16(b * 1000.0) for b in s.mag_gauss])


def highres_imu(s: SensorInput) -> Any:
    return M.MAVLink_highres_imu_message(s.time_us, *s.accel_m_s2, *s.gyro_rad_s, *s.mag_gauss, s.abs_pressure_hpa,
                                         0.0, s.pressure_alt_m, s.temperature_c, s.fields_updated & HIGHRES_IMU_FIELDS, 0)


def scaled_imu(s: SensorInput) -> Any:
    return M.MAVLink_scaled_imu_message(s.time_us // 1000, *_scaled(s), _i16(s.temperature_c * 100.0))


def raw_imu(s: SensorInput) -> Any:
    return M.MAVLink_raw_imu_message(s.time_us, *_scaled(s), 0, _i16(s.temperature_c * 100.0))


def scaled_pressure(s: SensorInput) -> Any:
    return M.MAVLink_scaled_pressure_message(s.time_us // 1000, s.abs_pressure_hpa, 0.0, _i16(s.temperature_c * 100.0), 0)


#: the builders by message id
BUILDERS = {M.MAVLINK_MSG_ID_HIGHRES_IMU: highres_imu, M.MAVLINK_MSG_ID_SCALED_IMU: scaled_imu,
            M.MAVLINK_MSG_ID_RAW_IMU: raw_imu, M.MAVLINK_MSG_ID_SCALED_PRESSURE: scaled_pressure}
