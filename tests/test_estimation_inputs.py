"""Sensor input validation: NaN, inf, absurd values, fields not updated and time going backwards or
jumping are rejected with their reason and counted, and a rejected value never reaches an estimator."""
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.estimation.estimator import Estimator
from fc_firmware.estimation.inputs import (ACCEL_ABS_MAX_M_S2, GYRO_ABS_MAX_RAD_S, MAX_SENSOR_JUMP_US, GpsInput,
                                           GpsValidator, Reject, SensorInput, SensorValidator)
from fc_firmware.parameters.param_table import make_param_table

from estimation_sim import HOME

GOOD = SensorInput(1_000_000, 0.01, -0.02, 0.0, 0.1, -0.1, -9.8, 0.21, 0.015, 0.43, 955.0, 488.0, 11.8, 0x1FFF)
GOOD_GPS = GpsInput(1_000_000, 3, 473977420, 85455940, 488000, 50, 80, 10, 10, 0, 0, 0, 10)
#: the fields a sensor's noise changes from sample to sample
NOISY = ("gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2",
         "mag_x_gauss", "mag_y_gauss", "mag_z_gauss", "abs_pressure_hpa", "pressure_alt_m")


def live(k: int, **fields) -> SensorInput:
    """GOOD at sample k, 10 ms apart, with its readings changed a little each sample, as noise does."""
    d = 1e-4 * (k % 3)
    return GOOD._replace(time_us=GOOD.time_us + 10_000 * k, **{**{f: getattr(GOOD, f) + d for f in NOISY}, **fields})


def test_records_come_from_the_mavlink_messages():
    m = mavlink2.MAVLink_hil_sensor_message(GOOD.time_us, *GOOD.accel_m_s2, *GOOD.gyro_rad_s, *GOOD.mag_gauss,
                                            GOOD.abs_pressure_hpa, 0.0, GOOD.pressure_alt_m, GOOD.temperature_c,
                                            GOOD.fields_updated, 0)
    assert SensorInput.of(m) == GOOD
    g = GOOD_GPS
    m = mavlink2.MAVLink_hil_gps_message(g.time_us, g.fix_type, g.lat_e7, g.lon_e7, g.alt_mm, g.eph_cm, g.epv_cm,
                                         g.vel_cm_s, g.vn_cm_s, g.ve_cm_s, g.vd_cm_s, g.cog_cdeg, g.satellites_visible)
    assert GpsInput.of(m) == g


@pytest.mark.parametrize("field, value, sensor, reason", [
    ("gyro_x_rad_s", math.nan, "gyro", Reject.NOT_FINITE),
    ("gyro_z_rad_s", -math.inf, "gyro", Reject.NOT_FINITE),
    ("gyro_y_rad_s", GYRO_ABS_MAX_RAD_S * 1.01, "gyro", Reject.OUT_OF_RANGE),
    ("accel_z_m_s2", math.inf, "accel", Reject.NOT_FINITE),
    ("accel_x_m_s2", -ACCEL_ABS_MAX_M_S2 * 2, "accel", Reject.OUT_OF_RANGE),
    ("accel_y_m_s2", 1e308, "accel", Reject.OUT_OF_RANGE),
    ("mag_y_gauss", math.nan, "mag", Reject.NOT_FINITE),
    ("mag_x_gauss", 1e3, "mag", Reject.OUT_OF_RANGE),
    ("abs_pressure_hpa", math.nan, "baro", Reject.NOT_FINITE),
    ("abs_pressure_hpa", 5000.0, "baro", Reject.OUT_OF_RANGE),
    ("pressure_alt_m", -1e5, "baro", Reject.OUT_OF_RANGE),
    ("temperature_c", 900.0, "baro", Reject.OUT_OF_RANGE),
    ("fields_updated", 0x1FFF & ~(1 << 7), "mag", Reject.NOT_UPDATED),
    ("fields_updated", 0x1FFF & ~(1 << 9), "baro", Reject.NOT_UPDATED),
])
def test_a_bad_value_rejects_its_sensor_only_and_is_counted(field, value, sensor, reason):
    v = SensorValidator()
    verdict = v.check(GOOD._replace(**{field: value}))
    for name in ("gyro", "accel", "mag", "baro"):
        assert getattr(verdict, name) is (reason if name == sensor else Reject.NONE)
    assert v.rejected[sensor] == {reason: 1} and v.total_rejected(sensor) == 1
    assert verdict.time is Reject.NONE and verdict.imu_ok == (sensor not in ("gyro", "accel"))


def test_time_repeated_backwards_or_jumping_rejects_the_whole_sample():
    v = SensorValidator()
    t = GOOD.time_us
    assert v.check(GOOD).time is Reject.NONE
    assert v.check(GOOD).gyro is Reject.REPEATED
    assert v.check(GOOD._replace(time_us=t - 10_000)).accel is Reject.BACKWARDS
    jump = t + MAX_SENSOR_JUMP_US + 10_000
    assert v.check(GOOD._replace(time_us=jump)).baro is Reject.JUMP
    assert v.check(GOOD._replace(time_us=t + 10_000)).time is Reject.NONE     # one bad frame: the base stays
    assert v.rejected["time"] == {Reject.REPEATED: 1, Reject.BACKWARDS: 1, Reject.JUMP: 1}
    assert v.accepted == 2 and v.last_us == t + 10_000


def test_a_real_jump_is_accepted_on_the_second_sample_that_confirms_it():
    v = SensorValidator()
    v.check(GOOD)
    later = GOOD.time_us + 5 * MAX_SENSOR_JUMP_US
    assert v.check(GOOD._replace(time_us=later)).time is Reject.JUMP
    assert v.check(GOOD._replace(time_us=later + 10_000)).time is Reject.NONE
    assert v.last_us == later + 10_000


@pytest.mark.parametrize("field, value, reason", [
    ("lat_e7", 900_000_001, Reject.OUT_OF_RANGE),
    ("lon_e7", -1_800_000_001, Reject.OUT_OF_RANGE),
    ("alt_mm", 60_000_000, Reject.OUT_OF_RANGE),
    ("vn_cm_s", 30_000, Reject.OUT_OF_RANGE),
    ("fix_type", 9, Reject.OUT_OF_RANGE),
    ("eph_cm", math.nan, Reject.NOT_FINITE),
    ("vd_cm_s", math.inf, Reject.NOT_FINITE),
])
def test_bad_gps_messages_are_rejected_and_counted(field, value, reason):
    v = GpsValidator()
    assert v.check(GOOD_GPS._replace(**{field: value})) is reason
    assert v.rejected == {reason: 1} and v.accepted == 0


def test_gps_time_is_judged_against_its_own_clock_and_the_loop():
    v = GpsValidator()
    t = GOOD_GPS.time_us
    assert v.check(GOOD_GPS, loop_us=t) is Reject.NONE
    assert v.check(GOOD_GPS, loop_us=t) is Reject.REPEATED
    assert v.check(GOOD_GPS._replace(time_us=t - 100_000), loop_us=t) is Reject.BACKWARDS
    assert v.check(GOOD_GPS._replace(time_us=t + 5_000_000), loop_us=t + 100_000) is Reject.JUMP  # ahead of the loop
    assert v.check(GOOD_GPS._replace(time_us=t + 100_000), loop_us=t + 2_000_000) is Reject.JUMP  # far behind it
    # a GPS that comes back after a long outage is not a jump: the loop's clock moved on too
    assert v.check(GOOD_GPS._replace(time_us=t + 30_000_000), loop_us=t + 30_000_000) is Reject.NONE
    assert v.total_rejected == 4


def test_a_rejected_sample_never_reaches_the_estimators():
    est = Estimator(make_param_table(), HOME)
    t = GOOD.time_us
    for k in range(50):
        est.on_sensor(live(k))
    before = est.output()
    bad = [GOOD._replace(time_us=t + 10_000 * 50, gyro_x_rad_s=math.nan, accel_z_m_s2=math.inf,
                         mag_x_gauss=math.nan, pressure_alt_m=math.nan),
           GOOD._replace(time_us=t)]                                          # backwards
    for s in bad:
        est.on_sensor(s)
    after = est.output()
    assert after == before
    assert est.sensor_check.total_rejected("gyro") == 1 and est.sensor_check.total_rejected("time") == 1
    assert est.on_gps(GOOD_GPS._replace(time_us=t + 10_000 * 49, lat_e7=2_000_000_000)) is Reject.OUT_OF_RANGE
    assert est.output() == before and est.position.gps_used == 0


@pytest.mark.parametrize("sensor, fields", [
    ("baro", {"abs_pressure_hpa": 950.0, "pressure_alt_m": 540.0}),     # frozen (PX4: stale data)
    ("accel", {"accel_z_m_s2": -8.0}),                                  # clipped at a full scale of 8 m/s^2
    ("gyro", {"gyro_y_rad_s": 0.3}),
    ("mag", {"mag_x_gauss": 0.4}),
])
def test_a_reading_repeated_est_stale_n_times_is_stale_until_it_changes(sensor, fields):
    """One axis repeating exactly while the sensor's noise moves the others: frozen or clipped."""
    v = SensorValidator(stale_samples=10)
    verdicts = [getattr(v.check(live(k, **fields)), sensor) for k in range(20)]
    # the first sample sets the value; the 10th repeat after it is stale
    assert verdicts[:10] == [Reject.NONE] * 10 and verdicts[10:] == [Reject.STALE] * 10
    assert v.rejected[sensor] == {Reject.STALE: 10}
    changed = {f: x + 0.5 for f, x in fields.items()}
    assert getattr(v.check(live(20, **changed)), sensor) is Reject.NONE                  # it moved: usable again
    others = [name for name in ("gyro", "accel", "mag", "baro") if name != sensor]
    assert all(v.total_rejected(name) == 0 for name in others)


def test_exact_zeros_and_est_stale_n_0_are_never_stale():
    """An error-free sensor at rest reads exact zeros (the gyro); EST_STALE_N 0 turns the check off."""
    v = SensorValidator(stale_samples=10)
    assert all(v.check(live(k, gyro_x_rad_s=0.0, gyro_y_rad_s=0.0, gyro_z_rad_s=0.0)).gyro is Reject.NONE
               for k in range(30))
    off = SensorValidator(stale_samples=0)
    assert all(off.check(GOOD._replace(time_us=GOOD.time_us + 10_000 * k)) == (Reject.NONE,) * 5 for k in range(30))
