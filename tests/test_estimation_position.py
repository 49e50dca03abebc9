"""The position estimator against the plant's truth (the estimation accuracy requirements): hover height, horizontal
position and velocity with a delayed noisy GPS, the delay compensation, outlier rejection, sensor
loss; and its parts against independent computations (a time-varying Kalman filter, a replay)."""
import math

import numpy as np
import pytest

from fc_firmware.estimation.estimator import Estimator
from fc_firmware.estimation.health import GPS_TIMEOUT_US
from fc_firmware.estimation.inputs import GpsInput, SensorInput
from fc_firmware.estimation.position import (GRAVITY_M_S2, STARTUP_REL_TOL, _Axis, startup_gains,
                                             steady_state_gains)
from fc_firmware.parameters.param_table import make_param_table

from estimation_sim import (HOME, Noise, estimator_params, euler_error_deg, fly_attitude, fly_autopilot, rms,
                            run_estimator, sensor_stream)

ALIGN = 200                      # the first 2 s: initialisation and GPS start
LEGS = [(0.5, (30.0, 0.0, 0.0)), (10.0, (30.0, 30.0, -5.0)), (20.0, (0.0, 0.0, 0.0)), (32.0, (20.0, -20.0, 0.0))]


def _goto_legs(ap, t_us):
    for t_s, target in LEGS:
        if t_us == round(t_s * 1e6):
            assert ap.goto(t_us, target).accepted


@pytest.fixture(scope="module")
def legs():
    """Position flight: goto legs at MPC_XY_CRUISE (5 m/s), 2.5 m/s^2, a 5 m climb, under MIAC."""
    return fly_autopilot(45.0, {}, _goto_legs)


@pytest.fixture(scope="module")
def hover():
    return fly_attitude(30.0, {"ATT_MODE": 0})


def test_hover_height_error_within_0p1_m_rms(hover):
    n = Noise()
    r = run_estimator(sensor_stream(hover, n), estimator_params(n))
    assert rms(r.pos[ALIGN:, 2] - hover.pos[ALIGN:, 2]) <= 0.1
    assert rms(r.vel[ALIGN:, 2] - hover.vel[ALIGN:, 2]) <= 0.1
    assert r.z_valid[ALIGN:].all()


def test_a_vertical_accelerometer_bias_is_learnt(hover):
    """0.2 m/s^2 on the accelerometer's z (the size of a Gazebo IMU's turn-on bias): learnt from the
    barometer within 10 s, the height held within 0.1 m RMS from the start."""
    n = Noise(accel_bias_m_s2=(0.0, 0.0, 0.2))
    est = Estimator(estimator_params(n), HOME)
    down, bias = [], []
    for e in sensor_stream(hover, n):
        (est.on_gps if isinstance(e, GpsInput) else est.on_sensor)(e)
        if isinstance(e, SensorInput):
            p = est.output().position
            down.append(p.down_m)
            bias.append(p.accel_bias_d_m_s2)
    assert rms(np.array(down[ALIGN:]) - hover.pos[ALIGN:, 2]) <= 0.1
    assert np.abs(np.array(bias[1000:]) - 0.2).max() < 0.03


@pytest.mark.parametrize("delay_ms", [100.0, 150.0, 200.0])
def test_position_and_velocity_in_flight_with_a_delayed_noisy_gps(legs, delay_ms):
    """0.5 m (1 sigma) GPS position noise at 10 Hz, delay 100..200 ms, 0.1 m/s velocity noise."""
    assert np.hypot(legs.vel[:, 0], legs.vel[:, 1]).max() > 4.5         # the flight does move
    n = Noise(gps_delay_ms=delay_ms)
    r = run_estimator(sensor_stream(legs, n), estimator_params(n))
    assert rms(np.hypot(*(r.pos[ALIGN:, :2] - legs.pos[ALIGN:, :2]).T)) <= 0.3
    assert np.all(rms(r.vel[ALIGN:] - legs.vel[ALIGN:]) <= 0.1)
    assert rms(r.pos[ALIGN:, 2] - legs.pos[ALIGN:, 2]) <= 0.1
    assert r.xy_valid[ALIGN:].all() and r.z_valid[ALIGN:].all()
    assert np.all(rms(euler_error_deg(r.q[ALIGN:], legs.q[ALIGN:])[:, :2]) <= 0.3)


def test_delay_compensation_beats_fusing_the_gps_as_if_current(legs):
    n = Noise(gps_delay_ms=150.0)
    events = sensor_stream(legs, n)
    err = {}
    for delay in (150.0, 0.0):
        r = run_estimator(events, estimator_params(n, EKF2_GPS_DELAY=delay))
        err[delay] = rms(np.hypot(*(r.pos[ALIGN:, :2] - legs.pos[ALIGN:, :2]).T))
    # uncompensated, the estimate lags by the delay: at 5 m/s that is 0.75 m
    assert err[0.0] > 2.5 * err[150.0], err


def _glitch(events, every_s: float, jump_m: float):
    """GPS position jumps of ``jump_m`` north on one message every ``every_s``."""
    out, glitched = [], []
    for e in events:
        if isinstance(e, GpsInput) and e.time_us > 3_000_000 and e.time_us % round(every_s * 1e6) == 0:
            e = e._replace(lat_e7=e.lat_e7 + round(math.degrees(jump_m / 6_371_000.0) * 1e7))
            glitched.append(e.time_us)
        out.append(e)
    return out, glitched


def test_gps_position_outliers_are_rejected_and_flagged(hover):
    n = Noise()
    clean = sensor_stream(hover, n)
    events, glitched = _glitch(clean, 2.0, 20.0)
    assert len(glitched) >= 10
    est = Estimator(estimator_params(n), HOME)
    base = run_estimator(clean, estimator_params(n))
    k = -1
    deviation = 0.0
    for e in events:
        if isinstance(e, GpsInput):
            est.on_gps(e)
            out = est.output().position
            if e.time_us in glitched:
                assert out.gps_pos_rejected and out.gps_pos_test_ratio > 1.0 and not out.gps_vel_rejected
                assert est.status(e.time_us).flags & 1024          # ESTIMATOR_GPS_GLITCH
            continue
        k += 1
        est.on_sensor(e)
        deviation = max(deviation, float(np.abs(np.array(est.output().position.position_ned_m) - base.pos[k]).max()))
    # a 20 m jump moves it by less than the GPS noise: only the dropped position samples differ
    assert deviation < 0.15
    assert est.position.gps_rejected == len(glitched)


def test_without_the_innovation_gate_the_same_outliers_pull_the_estimate(hover):
    """The check above is what protects: with a gate too wide to reject, the jumps move the estimate."""
    n = Noise()
    events, _ = _glitch(sensor_stream(hover, n), 2.0, 20.0)
    r = run_estimator(events, estimator_params(n, EKF2_GPS_P_GATE=10.0, EKF2_GPS_P_NOISE=2.5))
    assert np.abs(r.pos[ALIGN:, 0] - hover.pos[ALIGN:, 0]).max() > 0.3


def test_a_gps_position_jump_that_stays_is_followed_after_ekf2_noaid_tout(hover):
    """From 10 s on every GPS position is 20 m further north (velocity unchanged): rejected, velocity
    still fused, and after EKF2_NOAID_TOUT the position is reset to the GPS (counted)."""
    n = Noise()
    shift = round(math.degrees(20.0 / 6_371_000.0) * 1e7)
    events = [e._replace(lat_e7=e.lat_e7 + shift) if isinstance(e, GpsInput) and e.time_us >= 10_000_000 else e
              for e in sensor_stream(hover, n)]
    p = estimator_params(n)
    est = Estimator(p, HOME)
    followed_at = None
    for e in events:
        (est.on_gps if isinstance(e, GpsInput) else est.on_sensor)(e)
        out = est.output().position
        if followed_at is None and out.xy_resets == 2:
            followed_at = e.time_us
        if 10_000_000 <= e.time_us < 14_900_000:
            assert out.xy_valid and abs(out.north_m - hover.pos[min(e.time_us // 10_000, 2999), 0]) < 1.0
    assert followed_at == pytest.approx(10_000_000 + p["EKF2_NOAID_TOUT"], abs=110_000)
    assert abs(est.output().position.north_m - (hover.pos[-1, 0] + 20.0)) < 1.0


def test_barometer_outlier_is_rejected(hover):
    n = Noise()
    events = sensor_stream(hover, n)
    k_bad = 1500
    sensors = [i for i, e in enumerate(events) if isinstance(e, SensorInput)]
    i = sensors[k_bad]
    events[i] = events[i]._replace(pressure_alt_m=events[i].pressure_alt_m + 30.0)
    est = Estimator(estimator_params(n), HOME)
    for j, e in enumerate(events):
        (est.on_gps if isinstance(e, GpsInput) else est.on_sensor)(e)
        if j == i:
            p = est.output().position
            assert p.baro_rejected and p.baro_test_ratio > 1.0
            assert abs(p.down_m - hover.pos[k_bad, 2]) < 0.1


def test_gps_loss_times_out_then_the_position_is_invalid_and_reset_on_return(hover):
    """GPS lost from 10 s to 20 s: the loss is reported within GPS_TIMEOUT_US; the position dead-
    reckons for EKF2_NOAID_TOUT, then is invalid (constant-position mode); the first fix back resets
    it (counted) and it is valid at once."""
    n = Noise()
    events = [e for e in sensor_stream(hover, n)
              if not (isinstance(e, GpsInput) and 10_000_000 < e.time_us < 20_000_000)]
    p = estimator_params(n)
    est = Estimator(p, HOME)
    lost_at = noaid_at = back_at = None
    resets0 = None
    for e in events:
        if isinstance(e, GpsInput):
            est.on_gps(e)
            if e.time_us >= 20_000_000 and back_at is None:
                back_at = e.time_us
                out = est.output().position
                assert out.xy_valid and out.xy_resets == resets0 + 1
                assert abs(out.north_m - hover.pos[e.time_us // 10_000, 0]) < 2.0
            continue
        est.on_sensor(e)
        t = e.time_us
        if t == 10_000_000:
            resets0 = est.output().position.xy_resets
        if lost_at is None and t > 10_000_000 and est.timeouts(t).gps:
            lost_at = t
        if noaid_at is None and t > 10_000_000 and not est.output().position.xy_valid:
            noaid_at = t
            assert est.status(t).flags & 128                 # ESTIMATOR_CONST_POS_MODE
    last_fix = max(e.time_us for e in events if isinstance(e, GpsInput) and e.time_us <= 10_000_000)
    assert 0 < lost_at - last_fix <= GPS_TIMEOUT_US + 10_000 and lost_at - last_fix <= 500_000
    assert noaid_at - last_fix == pytest.approx(p["EKF2_NOAID_TOUT"], abs=20_000)
    assert back_at is not None


def test_steady_state_gains_match_a_time_varying_kalman_filter_run_to_convergence():
    """The DARE's steady state against the plain Kalman recursion (predict n periods, update)."""
    dt, n, sa, sb, sp, sv = 0.01, 10, 0.35, 0.15, 0.5, 0.3
    g = steady_state_gains(dt, n, sa, sb, sp, sv)
    F = np.array([[1.0, dt, -0.5 * dt * dt], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
    Gv = np.array([0.5 * dt * dt, dt, 0.0])
    Q = np.outer(Gv, Gv) * sa ** 2 + np.diag([0.0, 0.0, (sb * dt) ** 2])
    H, R = np.array([[1.0, 0, 0], [0, 1.0, 0]]), np.diag([sp ** 2, sv ** 2])
    P = np.eye(3) * 10.0
    for _ in range(20000):
        for _ in range(n):
            P = F @ P @ F.T + Q
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        P = (np.eye(3) - K @ H) @ P
    assert np.allclose(K[:, 0], g.k_pp, rtol=1e-6) and np.allclose(K[:, 1], g.k_pv, rtol=1e-6)
    assert S[0, 0] == pytest.approx(g.s_p, rel=1e-6) and S[1, 1] == pytest.approx(g.s_v, rel=1e-6)


def test_a_correction_at_the_delayed_horizon_equals_replaying_the_inputs_from_it():
    """The closed-form carry-forward of a correction over the delay, against a replay."""
    rng = np.random.default_rng(5)
    ax = _Axis(150_000)
    t = 0
    for k in range(100):
        t += 10_000 + (3_000 if k % 7 == 0 else 0)            # uneven steps too
        a = float(rng.normal(0.0, 1.0))
        ax.predict(t, 0.01 + (0.003 if k % 7 == 0 else 0.0), a)
    dp, dv, db = 0.3, -0.2, 0.05
    # replay: the horizon state corrected, then every buffered input again
    p, v, b = ax.pd + dp, ax.vd + dv, ax.b + db
    for _, h, a, _ in ax._buf:
        u = a - b
        p += (v + 0.5 * u * h) * h
        v += u * h
    ax.correct(dp, dv, db)
    assert ax.p == pytest.approx(p, abs=1e-12) and ax.v == pytest.approx(v, abs=1e-12)


def test_tilt_hand_over_turns_the_acceleration_error_into_the_tilt_that_removes_it():
    """An acceleration error e = g e3 x tilt (NED): north error from an east tilt and vice versa."""
    from fc_firmware.estimation.position import PositionEstimator
    pos = PositionEstimator(make_param_table(), HOME)
    pos.n.b, pos.e.b = 0.2, -0.1
    north, east = pos.take_tilt()
    tilt = -np.array([north, east, 0.0])                    # the error the correction removes
    e = GRAVITY_M_S2 * np.cross([0.0, 0.0, 1.0], tilt)
    assert np.allclose(e[:2], [0.2, -0.1])
    assert pos.n.b == 0.0 and pos.e.b == 0.0 and pos.take_tilt() is None


@pytest.mark.parametrize("n, sv", [(1, None), (10, 0.3)])
def test_startup_gains_are_the_kalman_recursion_from_the_initial_covariance_until_the_steady_state(n, sv):
    """Against numpy's Kalman recursion from diag(sigma0^2): the same gains, measurement for
    measurement, ending within STARTUP_REL_TOL of the DARE's steady state."""
    dt, sa, sb, sp = 0.01, 0.35, 0.1, 0.5
    sigma0 = (sp, 0.5, 0.2)
    gains = startup_gains(dt, n, sa, sb, sp, sv, sigma0)
    F = np.array([[1.0, dt, -0.5 * dt * dt], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
    Gv = np.array([0.5 * dt * dt, dt, 0.0])
    Q = np.outer(Gv, Gv) * sa ** 2 + np.diag([0.0, 0.0, (sb * dt) ** 2])
    H, R = (np.array([[1.0, 0, 0]]), np.diag([sp ** 2])) if sv is None else \
        (np.array([[1.0, 0, 0], [0, 1.0, 0]]), np.diag([sp ** 2, sv ** 2]))
    P = np.diag(np.square(sigma0))
    for g in gains:
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
        assert np.allclose(K[:, 0], g.k_pp, rtol=1e-9, atol=1e-15)
        if sv is not None:
            assert np.allclose(K[:, 1], g.k_pv, rtol=1e-9, atol=1e-15)
        P = (np.eye(3) - K @ H) @ P
        for _ in range(n):
            P = F @ P @ F.T + Q
    steady = steady_state_gains(dt, n, sa, sb, sp, sv)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    assert np.allclose(K[:, 0], steady.k_pp, rtol=STARTUP_REL_TOL)        # where the schedule ends
    assert len(gains) > 10 and gains[0].k_p[2] > 10 * steady.k_p[2]      # the bias learnt far faster at first


def test_an_accelerometer_bias_at_rest_is_learnt_within_seconds_from_the_start():
    """Vertical bias 0.5 m/s^2 at rest with the barometer: EKF2_ABIAS_INIT's start-up gains learn it
    within 4 s and the vertical speed estimate stays below the land detector's LNDMC_Z_VEL_MAX (so a
    vehicle armed at once is still seen on the ground); the steady state alone does neither."""
    from fc_firmware.estimation.position import PositionEstimator
    for abias, expect_fast in ((0.2, True), (1e-6, False)):
        p = make_param_table()
        p.update({"EKF2_ABIAS_INIT": abias})
        pos = PositionEstimator(p, HOME)
        worst = 0.0
        for k in range(400):
            t = 1_000_000 + 10_000 * k
            pos.predict(t, (0.0, 0.0, -GRAVITY_M_S2 + 0.5), (1.0, 0.0, 0.0, 0.0))    # 0.5 m/s^2 less than g: "falls"
            pos.fuse_baro(t, HOME.alt_m)
            worst = max(worst, abs(pos.output().vd_m_s))
        b = pos.output().accel_bias_d_m_s2
        if expect_fast:
            assert b == pytest.approx(0.5, abs=0.05)            # b: the NED acceleration error, +0.5 down
            assert worst < p["LNDMC_Z_VEL_MAX"]                  # the land detector still sees it standing
        else:
            assert abs(b) < 0.2 and worst > p["LNDMC_Z_VEL_MAX"]


def test_a_height_aligned_before_the_start_is_not_reset_to_the_first_noisy_barometer_sample():
    """A scenario that starts in flight (EST_ALIGN 1): the height starts at the truth's and is
    fused with the steady-state gain, so a first barometer sample 9 cm off (one sigma of the plant's
    1 Pa noise) and the noisy ones after it move it by millimetres per sample (within 1 cm over the
    first 0.1 s, 3 cm over 1 s: the samples' own mean), valid at once. Started without
    it (a vehicle at rest), the height is reset to that sample and the start-up gains' running
    mean of the first samples moves it by centimetres per sample, as EKF2's from its baro."""
    from fc_firmware.estimation.position import PositionEstimator
    rng = np.random.default_rng(5)
    noise_m = np.concatenate(([-0.09], rng.normal(0.0, 0.083, 99)))     # down: + is below the truth (0)
    for aligned in (True, False):
        pos = PositionEstimator(make_param_table(), HOME)
        t0 = 1_000_000
        if aligned:
            pos.align_down(t0, 0.0, 0.0)
        downs = []
        for k, dz in enumerate(noise_m):
            t = t0 + 10_000 * k
            pos.predict(t, (0.0, 0.0, -GRAVITY_M_S2), (1.0, 0.0, 0.0, 0.0))       # at rest (hovering)
            pos.fuse_baro(t, HOME.alt_m - dz)
            downs.append(pos.output().down_m)
            assert pos.output().z_valid
        steps = np.abs(np.diff(downs))
        if aligned:
            assert max(abs(d) for d in downs[:10]) < 0.01 and max(abs(d) for d in downs) < 0.03
            assert steps.max() < 0.005 and pos.z_resets == 0
        else:
            assert downs[0] == pytest.approx(-0.09) and steps.max() > 0.02 and pos.z_resets == 1
