"""The attitude estimator against the plant's true attitude (the estimation accuracy requirements), and its parts
against independent computations (scipy's rotations, the plant's RK4 integration)."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fc_firmware.estimation.attitude import MAG_NORM_TOL, TILT_SPREAD_S, AttitudeEstimator, attitude_from_vectors
from fc_firmware.estimation.inputs import SensorInput
from fc_firmware.parameters.param_table import make_param_table
from sitl_plant.sensors import MAG_NED_GAUSS

from estimation_sim import (MAG_DECL_DEG, Noise, estimator_params, euler_error_deg, fly_attitude, rms, run_estimator,
                            sensor_stream)

FIG7 = {"ATT_MODE": 1, "REF_MODE": 2, "REF_AMP_DEG": 5.0, "REF_PERIOD_S": 2.0, "REF_AXES": 3}
ALIGN = 200                      # samples (2 s) after the single-sample initialisation before errors count
BIAS = (0.02, 0.02, 0.02)


def scipy_quat(q):
    """Our (q0 scalar first) quaternion as scipy's Rotation."""
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


@pytest.fixture(scope="module")
def square_waves():
    return fly_attitude(40.0, FIG7)


@pytest.fixture(scope="module")
def hover():
    return fly_attitude(40.0, {"ATT_MODE": 0})


@pytest.mark.parametrize("seed", [1, 2])
def test_square_waves_roll_pitch_error_within_0p3_deg_rms_and_1_deg_max(square_waves, seed):
    """Fig. 7's +-5 deg square waves on roll and pitch (period 2 s), default noise, GPS at 10 Hz."""
    n = Noise(seed=seed)
    r = run_estimator(sensor_stream(square_waves, n), estimator_params(n))
    e = euler_error_deg(r.q[ALIGN:], square_waves.q[ALIGN:])
    assert np.all(rms(e[:, :2]) <= 0.3), rms(e)
    assert np.all(np.abs(e[:, :2]).max(axis=0) <= 1.0)
    assert rms(e[:, 2]) <= 0.5                      # heading: not the figure's, but held as well


def test_the_accelerometer_alone_is_wrong_while_the_vehicle_accelerates(square_waves):
    """Without GPS velocity (ATT_ACC_COMP = 0) the tilt is corrected towards the accelerometer's
    "down", which for a multicopter is its thrust axis: at a constant height a 5 deg tilt
    accelerates it at g tan 5 deg and the accelerometer still reads "level". Compensation through
    the position estimator removes most of that error."""
    n = Noise()
    events = sensor_stream(square_waves, n)
    on = rms(euler_error_deg(run_estimator(events, estimator_params(n)).q[ALIGN:], square_waves.q[ALIGN:]))
    off = rms(euler_error_deg(run_estimator(events, estimator_params(n, ATT_ACC_COMP=0)).q[ALIGN:],
                              square_waves.q[ALIGN:]))
    assert np.all(off[:2] > 2.0 * on[:2]), (on, off)


def test_gyro_bias_of_0p02_rad_s_estimated_within_0p002_in_30_s(hover):
    n = Noise(gyro_bias_rad_s=BIAS)
    r = run_estimator(sensor_stream(hover, n), estimator_params(n))
    err = np.abs(r.bias - np.array(BIAS))
    assert err[3000:].max() <= 0.002, err[3000]


def test_without_gps_the_bias_is_learnt_from_the_accelerometer_and_magnetometer(hover):
    """No GPS: tilt from the accelerometer (level on average in hover). Roll and pitch bias within
    30 s; the heading channel is slower: the tilt error of the transient leaks into the
    magnetometer's heading (the field dips 64 deg), so yaw takes up to 40 s."""
    n = Noise(gyro_bias_rad_s=BIAS)
    events = [e for e in sensor_stream(hover, n) if isinstance(e, SensorInput)]
    r = run_estimator(events, estimator_params(n))
    err = np.abs(r.bias - np.array(BIAS))
    assert err[3000:, :2].max() <= 0.002 and err[4000 - 1, 2] <= 0.002, (err[3000], err[-1])
    assert not r.xy_valid.any()


def test_propagation_alone_follows_the_plant_integration(square_waves):
    """No corrections, no noise: the trapezoidal gyro propagation against the plant's RK4 of eq. (12)
    over 40 s of square waves (the gyro samples are the plant's rates at the sample instants)."""
    n = Noise(gyro_density=0.0, accel_density=0.0, mag_gauss=0.0)
    r = run_estimator([e for e in sensor_stream(square_waves, n) if isinstance(e, SensorInput)],
                      estimator_params(n, ATT_W_ACC=0.0, ATT_W_MAG=0.0))
    angle = (scipy_quat(square_waves.q[-1]).inv() * scipy_quat(r.q[-1])).magnitude()
    assert math.degrees(angle) < 0.01


def test_initial_attitude_from_accelerometer_and_magnetometer_matches_scipy():
    rng = np.random.default_rng(3)
    decl = math.radians(MAG_DECL_DEG)
    for _ in range(50):
        truth = Rotation.from_euler("ZYX", rng.uniform([-math.pi, -1.2, -1.2], [math.pi, 1.2, 1.2]))
        R = truth.as_matrix()                                   # body -> NED
        accel = R.T @ np.array([0.0, 0.0, -9.80665])            # at rest: the specific force is up
        q = attitude_from_vectors(tuple(accel), tuple(R.T @ np.array(MAG_NED_GAUSS)), decl)
        assert (truth.inv() * scipy_quat(q)).magnitude() < 1e-9


def test_tilt_correction_is_the_small_rotation_about_the_ned_axes_spread_over_tilt_spread_s():
    """Not at once (a jump would reach the controllers as an angular acceleration): evenly over the
    next TILT_SPREAD_S of samples, so that half-way half of it is applied, then all of it."""
    est = AttitudeEstimator(make_param_table())
    q0 = Rotation.from_euler("ZYX", [0.7, 0.1, -0.2])
    x, y, z, w = q0.as_quat()
    est.align(1, (w, x, y, z))                                       # the last sample at t = 0
    phi = np.array([2e-3, -1e-3, 0.0])
    est.correct_tilt(phi[0], phi[1])
    assert (q0.inv() * scipy_quat(est.q)).magnitude() < 1e-12        # nothing applied yet
    steps = round(TILT_SPREAD_S / 0.01)
    for k in range(1, steps + 3):                                     # no rotation measured, no references
        est.update(k * 10_000, (0.0, 0.0, 0.0), None, None)
        if k == steps // 2:
            half = Rotation.from_rotvec(phi * k / steps) * q0
            assert (half.inv() * scipy_quat(est.q)).magnitude() < 1e-8
    expected = Rotation.from_rotvec(phi) * q0
    assert (expected.inv() * scipy_quat(est.q)).magnitude() < 1e-8


def _hover_samples(n: int, gyro=(0.0, 0.0, 0.0), mag_offset=(0.0, 0.0, 0.0), start: int = 0):
    mag = np.array(MAG_NED_GAUSS) + np.array(mag_offset)
    return [SensorInput((start + k) * 10_000, *gyro, 0.0, 0.0, -9.80665, *mag, 1000.0, 100.0, 15.0, 0x1FFF)
            for k in range(n)]


def test_bias_estimate_is_limited_to_att_bias_max():
    p = make_param_table()
    est = AttitudeEstimator(p)
    lim = p["ATT_BIAS_MAX"]
    for s in _hover_samples(3000, gyro=(2 * lim, -2 * lim, 0.0)):
        out = est.update(s.time_us, s.gyro_rad_s, s.accel_m_s2, s.mag_gauss)
        assert max(abs(b) for b in out.gyro_bias_rad_s) <= lim
    assert out.bias_saturated
    assert out.gyro_bias_rad_s[:2] == (lim, -lim)


def test_a_disturbed_magnetometer_is_detected_and_does_not_turn_the_heading():
    p = make_param_table()
    p.set("ATT_MAG_DECL", MAG_DECL_DEG)
    est = AttitudeEstimator(p)
    for s in _hover_samples(500):
        est.update(s.time_us, s.gyro_rad_s, s.accel_m_s2, s.mag_gauss)
    yaw0 = Rotation.from_quat(scipy_quat(est.q).as_quat()).as_euler("ZYX")[0]
    # 0.3 gauss more towards the right (a motor current, a steel frame): stronger by more than MAG_NORM_TOL
    disturbed = _hover_samples(300, mag_offset=(0.0, 0.3, 0.0), start=500)
    assert np.linalg.norm(disturbed[0].mag_gauss) / np.linalg.norm(MAG_NED_GAUSS) - 1.0 > MAG_NORM_TOL
    for s in disturbed:
        out = est.update(s.time_us, s.gyro_rad_s, s.accel_m_s2, s.mag_gauss)
        assert out.mag_test_ratio > 1.0 and not out.heading_corrected
    yaw1 = scipy_quat(est.q).as_euler("ZYX")[0]
    assert abs(yaw1 - yaw0) < 1e-9
    assert est.mag_rejected == 300


def test_a_non_finite_result_restores_the_last_attitude_and_is_counted():
    est = AttitudeEstimator(make_param_table())
    for s in _hover_samples(10):
        est.update(s.time_us, s.gyro_rad_s, s.accel_m_s2, s.mag_gauss)
    q = est.q
    out = est.update(100_000, (math.nan, 0.0, 0.0), (0.0, 0.0, -9.8), MAG_NED_GAUSS)
    assert est.q == q and est.resets == 1 and not out.tilt_corrected


def test_without_a_magnetometer_the_attitude_initialises_level_after_half_a_second():
    est = AttitudeEstimator(make_param_table())
    out = None
    for s in _hover_samples(60):
        out = est.update(s.time_us, s.gyro_rad_s, s.accel_m_s2, None)
        if s.time_us < 500_000:
            assert not out.valid
    assert out is not None and out.valid
    assert scipy_quat(out.q).magnitude() < 1e-9             # level, yaw 0


def _tilted_force(tilt_deg: float) -> tuple[float, float, float]:
    """The specific force of a level multicopter accelerating north at g tan(tilt) (its thrust and
    drag): the accelerometer's "down" is tilted by ``tilt_deg`` from the true one."""
    t = math.radians(tilt_deg)
    return (-9.80665 * math.sin(t), 0.0, -9.80665 * math.cos(t))


@pytest.mark.parametrize("in_air", [False, True])
def test_in_the_air_without_gps_the_accelerometer_corrects_the_tilt_but_learns_no_bias(in_air):
    """At rest the specific force is gravity and the correction is learnt into the gyro bias; in
    the air without GPS aiding it is thrust and drag (here an acceleration that tilts the
    accelerometer's "down" by 3 deg): the tilt still follows the accelerometer, the bias learnt
    before is kept (learning it would turn the acceleration into a bias, the runaway after a GPS
    loss), heading included."""
    p = make_param_table()
    p.set("ATT_MAG_DECL", MAG_DECL_DEG)
    est = AttitudeEstimator(p)
    for s in _hover_samples(200, gyro=(0.004, -0.003, 0.002)):          # a bias to learn, on the ground
        est.update(s.time_us, s.gyro_rad_s, s.accel_m_s2, s.mag_gauss)
    learnt = est.output(0).gyro_bias_rad_s
    assert all(b != 0.0 for b in learnt)
    for s in _hover_samples(500, gyro=(0.004, -0.003, 0.002), start=200):
        out = est.update(s.time_us, s.gyro_rad_s, _tilted_force(3.0), s.mag_gauss, gravity_observed=not in_air)
    assert out.tilt_corrected
    pitch_deg = math.degrees(scipy_quat(out.q).as_euler("ZYX")[1])
    assert abs(pitch_deg) > 1.0                                          # towards the accelerometer's 3 deg
    assert (out.gyro_bias_rad_s == learnt) == in_air and out.bias_learning != in_air
