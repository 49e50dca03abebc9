"""Estimator health: sensor timeouts, ESTIMATOR_STATUS flags, SYS_STATUS bits, and the failsafe
decision on a lost estimate."""
import copy
import math

import pytest
from pymavlink.dialects.v20 import common as M

from fc_firmware.estimation.estimator import Estimator
from fc_firmware.estimation.health import (BARO_TIMEOUT_US, GPS_TIMEOUT_US, IMU_TIMEOUT_US, MAG_TIMEOUT_US,
                                           EstimateAction, LastAccepted, ModeNeeds, SensorHealth, SensorTimeouts,
                                           estimate_failsafe)
from fc_firmware.estimation.inputs import GpsInput
from fc_firmware.estimation.position import TILT_AID_TIMEOUT_US, timed_out

from estimation_sim import HOME, Noise, estimator_params, fly_attitude, sensor_stream

A = EstimateAction
POSITION, ALTITUDE, ATTITUDE = ModeNeeds(True, True), ModeNeeds(False, True), ModeNeeds(False, False)


def test_timed_out_is_strictly_longer_than_the_timeout():
    assert timed_out(100, -1, 1000)
    assert not timed_out(1100, 100, 1000)
    assert timed_out(1101, 100, 1000)


def test_every_sensor_loss_is_reported_within_half_a_second():
    assert max(IMU_TIMEOUT_US, MAG_TIMEOUT_US, BARO_TIMEOUT_US, GPS_TIMEOUT_US) < 500_000
    last = LastAccepted(gyro_us=0, accel_us=0, mag_us=0, baro_us=0, gps_us=0)
    assert SensorTimeouts.at(100_000, last) == SensorTimeouts(False, False, False, False, False)
    assert SensorTimeouts.at(GPS_TIMEOUT_US + 1, last) == SensorTimeouts(True, True, True, True, True)
    assert SensorTimeouts.at(BARO_TIMEOUT_US + 1, last).baro and not SensorTimeouts.at(BARO_TIMEOUT_US + 1, last).gps


MANUAL = ModeNeeds(True, True, manual=True)         # POSCTL


@pytest.mark.parametrize("needs, att, xy, z, navl, sticks, action", [
    (POSITION, True, True, True, 0, True, A.NONE),
    (POSITION, True, False, True, 0, True, A.LAND),        # an auto mode: PX4's RTL -> Land, with sticks too
    (POSITION, True, False, True, 0, False, A.LAND),
    (POSITION, True, False, False, 0, True, A.DESCEND),    # without a height: DESCEND whatever the parameter
    (POSITION, True, False, True, 1, True, A.LAND),
    (POSITION, True, False, False, 1, True, A.DESCEND),
    (MANUAL, True, False, True, 0, True, A.ALTITUDE),      # POSCTL, COM_POSCTL_NAVL 0, sticks: ALTCTL can run
    (MANUAL, True, False, True, 0, False, A.LAND),         # ... without sticks ALTCTL cannot: land
    (MANUAL, True, False, True, 1, True, A.LAND),
    (MANUAL, True, False, False, 0, True, A.DESCEND),
    (ALTITUDE, True, False, True, 0, True, A.NONE),        # altitude hold does not need the position
    (ALTITUDE, True, True, False, 0, True, A.DESCEND),
    (ALTITUDE, True, True, False, 1, True, A.DESCEND),
    (ATTITUDE, True, False, False, 1, True, A.NONE),       # an attitude stream with its own thrust: the attitude only
    (ATTITUDE, False, True, True, 0, True, A.DESCEND),
    (POSITION, False, True, True, 1, True, A.DESCEND),
])
def test_estimate_failsafe_follows_pxs_mode_fallback(needs, att, xy, z, navl, sticks, action):
    decision = estimate_failsafe(True, needs, att, xy, z, navl, sticks)
    assert decision.action is action
    assert (decision.reason == "") == (action is A.NONE)


def test_no_estimate_failsafe_on_the_ground():
    assert estimate_failsafe(False, MANUAL, False, False, False, 1, True).action is A.NONE


def test_sys_status_bits():
    mask, healthy = SensorHealth(True, True, False, True, False, True).bits()
    assert mask == (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
                    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS)
    assert healthy == mask & ~(M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_GPS)


@pytest.fixture(scope="module")
def flown():
    """An estimator after 10 s of hover with every sensor, and its last time."""
    n = Noise()
    events = sensor_stream(fly_attitude(10.0, {"ATT_MODE": 0}), n)
    est = Estimator(estimator_params(n), HOME)
    for e in events:
        (est.on_gps if isinstance(e, GpsInput) else est.on_sensor)(e)
    return est, events


def test_estimator_status_flags_and_ratios_with_every_sensor(flown):
    est, events = flown
    t = est.sensor_check.last_us
    s = est.status(t)
    assert s.flags == (M.ESTIMATOR_ATTITUDE | M.ESTIMATOR_VELOCITY_HORIZ | M.ESTIMATOR_VELOCITY_VERT
                       | M.ESTIMATOR_POS_HORIZ_REL | M.ESTIMATOR_POS_HORIZ_ABS | M.ESTIMATOR_POS_VERT_ABS)
    assert 0.0 < s.vel_ratio < 1.0 and 0.0 < s.pos_horiz_ratio < 1.0 and 0.0 < s.pos_vert_ratio < 1.0
    assert 0.0 <= s.mag_ratio < 1.0
    assert 0.0 < s.pos_horiz_accuracy < 0.5 and 0.0 < s.pos_vert_accuracy < 0.5
    assert M.MAVLink_estimator_status_message(*s).get_type() == "ESTIMATOR_STATUS"
    assert est.health(t) == SensorHealth(True, True, True, True, True, True)


def test_status_after_the_sensors_stop(flown):
    """No sample for 6 s: every sensor times out; past EKF2_NOAID_TOUT the position is invalid."""
    est, _ = flown
    t = est.sensor_check.last_us + 6_000_000
    h = est.health(t)
    assert h == SensorHealth(False, False, False, False, False, False)
    assert est.status(t).flags & M.ESTIMATOR_ACCEL_ERROR


LIVE_FIELDS = ("gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2",
               "mag_x_gauss", "mag_y_gauss", "mag_z_gauss", "abs_pressure_hpa", "pressure_alt_m")


def test_a_rejected_accelerometer_sample_flags_an_accelerometer_error_for_half_a_second(flown):
    est, events = flown
    est = copy.deepcopy(est)
    last = [e for e in events if not isinstance(e, GpsInput)][-1]
    t0 = est.sensor_check.last_us + 10_000
    est.on_sensor(last._replace(time_us=t0, accel_z_m_s2=math.nan))
    assert est.status(t0).flags & M.ESTIMATOR_ACCEL_ERROR and not est.health(t0).accel
    flags = {}
    for k in range(1, 60):
        t = t0 + 10_000 * k
        d = 1e-4 * (k % 2)            # a live sensor's readings differ sample to sample (EST_STALE_N)
        est.on_sensor(last._replace(time_us=t, **{f: getattr(last, f) + d for f in LIVE_FIELDS}))
        flags[t - t0] = bool(est.status(t).flags & M.ESTIMATOR_ACCEL_ERROR)
    assert all(flags[dt] for dt in flags if dt <= 500_000) and not any(flags[dt] for dt in flags if dt > 500_000)


def test_without_an_accelerometer_the_position_and_height_are_not_valid_within_its_timeout(flown):
    """Accelerometer samples rejected (clipped, NaN): nothing propagates the position, so it is not
    valid once the accelerometer has timed out, however recently GPS and the barometer aided it."""
    est, events = flown
    est = copy.deepcopy(est)
    last = [e for e in events if not isinstance(e, GpsInput)][-1]
    t0 = est.sensor_check.last_us
    valid = {}
    for k in range(1, 40):
        t = t0 + 10_000 * k
        d = 1e-4 * (k % 2)
        est.on_sensor(last._replace(time_us=t, accel_z_m_s2=math.nan, **{f: getattr(last, f) + d for f in LIVE_FIELDS
                                                                       if not f.startswith("accel")}))
        out = est.output().position
        valid[t - t0] = (out.xy_valid, out.z_valid)
    assert all(valid[dt] == (True, True) for dt in valid if dt <= IMU_TIMEOUT_US)
    assert all(valid[dt] == (False, False) for dt in valid if dt > IMU_TIMEOUT_US)


def test_the_tilt_is_gps_aided_only_while_gps_velocity_is_fused(flown):
    """GPS stops: the position dead-reckons for EKF2_NOAID_TOUT, but the tilt has no GPS velocity
    to correct it after TILT_AID_TIMEOUT_US: the accelerometer corrects it from then on (not only
    once the position is lost)."""
    est, events = flown
    est = copy.deepcopy(est)
    est.in_air = True
    last = [e for e in events if not isinstance(e, GpsInput)][-1]
    t0 = est.sensor_check.last_us
    corrected = {}
    for k in range(1, 150):
        t = t0 + 10_000 * k
        d = 1e-4 * (k % 2)            # live readings (EST_STALE_N)
        est.on_sensor(last._replace(time_us=t, **{f: getattr(last, f) + d for f in LIVE_FIELDS}))
        out = est.output()
        assert out.position.xy_valid                                  # dead reckoning
        corrected[t - t0] = out.attitude.tilt_corrected
    assert not any(v for dt, v in corrected.items() if dt < TILT_AID_TIMEOUT_US - 200_000)
    assert all(v for dt, v in corrected.items() if dt > TILT_AID_TIMEOUT_US)
