"""The height estimate must not run away unnoticed: the barometer's innovation check, EKF2's reset to
the barometer after repeated rejections (a bad vertical acceleration), its report (STATUSTEXT,
ESTIMATOR_STATUS), on synthetic time and in a lockstep flight with the accelerometer biased hard."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from fc_firmware.commander.commander import MODE_HOLD
from fc_firmware.estimation.estimator import Estimator
from fc_firmware.estimation.inputs import GpsInput, Reject, SensorInput
from fc_firmware.estimation.position import (BAD_ACC_RESET_DELAY_US, GRAVITY_M_S2, HEIGHT_RESET_WINDOW_US,
                                            HEIGHT_RESETS_MAX)
from fc_firmware.vehicle.state_input import StateInput
from gcs_tools.engine import fly_to_memory

from estimation_sim import HOME, Noise, estimator_params, fly_attitude, sensor_stream

STEP_AT_US = 10_000_000
BARO_STEP_M = 20.0


@pytest.fixture(scope="module")
def hover():
    return fly_attitude(20.0, {"ATT_MODE": 0})


def hil_sensor(s: SensorInput) -> SimpleNamespace:
    """A HIL_SENSOR message's fields from the record (what StateInput reads)."""
    return SimpleNamespace(time_usec=s.time_us, xgyro=s.gyro_x_rad_s, ygyro=s.gyro_y_rad_s, zgyro=s.gyro_z_rad_s,
                           xacc=s.accel_x_m_s2, yacc=s.accel_y_m_s2, zacc=s.accel_z_m_s2, xmag=s.mag_x_gauss,
                           ymag=s.mag_y_gauss, zmag=s.mag_z_gauss, abs_pressure=s.abs_pressure_hpa,
                           pressure_alt=s.pressure_alt_m, temperature=s.temperature_c, fields_updated=s.fields_updated)


def run(hover, fault) -> tuple[StateInput, list, list[tuple[int, bool, str]]]:
    """The hover's HIL_SENSOR stream, ``fault(record)`` applied from STEP_AT_US on, through a
    StateInput (EST_SOURCE 1): its position estimate and ESTIMATOR_STATUS after every sample and
    the notices (time, lost, text)."""
    params = estimator_params(Noise())
    params.update({"EST_SOURCE": 1})
    si = StateInput(params)
    out, notices = [], []
    for e in sensor_stream(hover, Noise()):
        if not isinstance(e, SensorInput):
            continue
        if e.time_us >= STEP_AT_US:
            e = fault(e)
        si.sample(hil_sensor(e))
        notices += [(e.time_us, lost, text) for lost, text in si.health_notices()]
        assert si.estimator is not None
        out.append((si.estimator.output().position, si.estimator.status(e.time_us)))
    return si, out, notices


def test_a_barometer_step_is_rejected_then_the_height_reset_to_it_and_reported_once(hover):
    """20 m of barometer step: every sample rejected (test ratio > 1, counted, the height does not
    move towards it), ESTIMATOR_STATUS's vertical ratio > 1 and a notice after 0.1 s; after
    BAD_ACC_RESET_DELAY_US of rejections of one sign the height is reset to the barometer, once,
    with its jump (EKF2's delta_z) reported once; then fused again."""
    si, out, notices = run(hover, lambda e: e._replace(pressure_alt_m=e.pressure_alt_m + BARO_STEP_M))
    times = np.array([p.time_us for p, _ in out])
    k = int(np.searchsorted(times, STEP_AT_US))
    before = out[k - 1][0]
    assert before.baro_rejects == 0 and before.z_resets == 1          # the initialisation only
    reset_k = k + next(i for i, (p, _) in enumerate(out[k:]) if p.z_resets == 2)
    reset_us = int(times[reset_k])
    assert STEP_AT_US + BAD_ACC_RESET_DELAY_US <= reset_us <= STEP_AT_US + BAD_ACC_RESET_DELAY_US + 20_000
    for p, status in out[k:reset_k]:
        assert p.baro_rejected and p.baro_test_ratio > 1.0 and status.pos_vert_ratio > 1.0
        assert abs(p.down_m - before.down_m) < 0.2                   # not pulled by the step
    assert out[reset_k - 1][0].baro_rejects == reset_k - k
    after = out[reset_k][0]
    assert after.z_reset_delta_m == pytest.approx(-BARO_STEP_M, abs=1.5)
    assert after.down_m == pytest.approx(hover.pos[reset_k, 2] - BARO_STEP_M, abs=1.5)
    assert out[reset_k][1].flags & M.ESTIMATOR_ACCEL_ERROR
    end = out[-1][0]
    assert end.z_resets == 2 and not end.baro_rejected and end.z_valid
    assert end.down_m == pytest.approx(hover.pos[-1, 2] - BARO_STEP_M, abs=0.5)
    resets = [(t, text) for t, lost, text in notices if "height estimate reset to the barometer" in text]
    assert len(resets) == 1 and resets[0][0] == reset_us
    assert resets[0][1] == f"height estimate reset to the barometer: {-after.z_reset_delta_m:+.1f} m jump"
    disagree = [t for t, lost, text in notices if lost and "height estimate and barometer disagree" in text]
    assert len(disagree) == 1 and STEP_AT_US + 100_000 <= disagree[0] < reset_us


def test_an_accelerometer_bias_of_3_m_s2_is_caught_the_height_reset_and_the_bias_learnt(hover):
    """The vertical accelerometer biased by 3 m/s^2 (the vehicle held: open loop): the estimate
    drifts until the barometer is rejected, is reset to it BAD_ACC_RESET_DELAY_US later (not after
    EKF2_NOAID_TOUT, 5 s, while it runs away) and, with the bias relearnt, stays within 0.5 m."""
    si, out, notices = run(hover, lambda e: e._replace(accel_z_m_s2=e.accel_z_m_s2 + 3.0))
    times = np.array([p.time_us for p, _ in out])
    err = np.array([p.down_m for p, _ in out]) - hover.pos[:len(out), 2]
    reset_k = next(i for i, (p, _) in enumerate(out) if p.z_resets == 2)
    assert times[reset_k] <= STEP_AT_US + 4_000_000
    assert np.abs(err[:reset_k]).max() < 6.0
    settled = times >= times[reset_k] + 3_000_000
    assert np.abs(err[settled]).max() <= 0.5
    assert out[-1][0].accel_bias_d_m_s2 == pytest.approx(-3.0, abs=0.5) or \
        out[-1][0].accel_bias_d_m_s2 == pytest.approx(3.0, abs=0.5)
    assert any("height estimate reset to the barometer" in text for _, _, text in notices)


def test_a_hard_accelerometer_bias_in_hover_is_reported_and_the_vehicle_does_not_climb_away(tmp_path):
    """Lockstep flight: HOLD at 2.5 m, the accelerometer biased 3 m/s^2 on z at 10 s. Flying on a
    drifting height, the vehicle leaves its height until the barometer is rejected: reported within
    3 s of the fault, the height reset to the barometer (reported with its jump) within 4 s; the
    vehicle never climbs beyond 12 m (without the check: 73 m, the estimate reset only after 5 s
    of rejections), and returns to within 0.5 m of its hold height, the estimate within 0.3 m."""
    path = tmp_path / "accel_bias.toml"
    path.write_text("""[scenario]
name = "accel_bias"
duration_s = 25.0
[plant]
ground_z_m = 0.0
[sensors.imu]
gyro_turn_on_bias_sigma_rad_s = 0.0
accel_turn_on_bias_sigma_m_s2 = 0.0
[[events]]
t_s = 10.0
type = "accel_bias_step"
bias_m_s2 = [0.0, 0.0, 3.0]
[firmware.params]
EST_SOURCE = 1
EKF2_GPS_DELAY = 120
[[firmware.schedule]]
t_s = 1.0
command = "arm"
[[firmware.schedule]]
t_s = 2.0
command = "takeoff"
""")
    _, d = fly_to_memory(path)

    def first(text: str) -> float:
        return next(s.time_us / 1e6 for s in d.statustexts if text in s.text)

    assert first("plant event: accel bias step") == 10.0
    assert 10.0 < first("height estimate and barometer disagree") <= 13.0
    assert 10.0 < first("height estimate reset to the barometer") <= 14.0
    height = -d["down_true_m"]
    hold_m = float(np.median(height[(d.t >= 8.0) & (d.t < 10.0)]))
    assert height.max() < 12.0
    end = d.t >= 22.0
    assert np.abs(height[end] - hold_m).max() <= 0.5
    assert np.abs(d["down_est_m"][end] - d["down_true_m"][end]).max() <= 0.3
    assert np.all(d["nav_state"][d.t >= 5.0] == MODE_HOLD) and d["armed"][-1] == 1.0


# -- stalls: no samples at all for a while (the plant or the firmware stopped) ----------------------------
def stalled(hover, gap_s: float, drop_m: float, at_us: int = STEP_AT_US, stalls: int = 1, every_us: int = 3_000_000):
    """The hover's estimator outputs with ``stalls`` stalls of ``gap_s`` from ``at_us`` on, ``every_us``
    apart: no HIL_SENSOR or HIL_GPS within a stall (the samples skipped, as the firmware skips the
    stale ones), and after each one the vehicle ``drop_m`` lower, at rest (it fell while nobody flew
    it). Returns (position estimates, the true down at each, the first sample used after each stall)."""
    params = estimator_params(Noise())
    est = Estimator(params, HOME)
    starts = [at_us + i * every_us for i in range(stalls)]
    out, truth, firsts = [], [], []
    k = -1
    for e in sensor_stream(hover, Noise()):
        t = e.time_us
        if any(s <= t < s + gap_s * 1e6 for s in starts):
            continue
        fallen = drop_m * sum(t >= s + gap_s * 1e6 for s in starts)
        if isinstance(e, GpsInput):
            est.on_gps(e)
            continue
        k = int(np.searchsorted(hover.time_us, t))
        used = est.on_sensor(e._replace(pressure_alt_m=e.pressure_alt_m - fallen)).baro is Reject.NONE
        if used and len(firsts) < len(starts) and t >= starts[len(firsts)] + gap_s * 1e6:
            firsts.append(len(out))           # (after a jump of more than 1 s the time base costs one sample)
        out.append(est.output().position)
        truth.append(hover.pos[k, 2] + fallen)
    return out, np.array(truth), firsts


@pytest.mark.parametrize("gap_s, drop_m", [(0.15, 0.05), (0.5, 0.8), (2.0, 5.0)])
def test_after_a_stall_the_first_barometer_sample_is_fused_and_the_height_stays_within_1_m(hover, gap_s, drop_m):
    """No samples for 150 ms / 500 ms / 2 s in a hover, the vehicle lower afterwards by what it fell
    (at rest): the time no accelerometer sample covered widens the prior, so the first barometer
    sample is fused, not rejected, and the height is within 1 m of the truth from then on (before:
    after 2 s and 5 m, rejected for 0.5 s until the bad-acceleration reset, 5 m off meanwhile)."""
    out, truth, (first,) = stalled(hover, gap_s, drop_m)
    assert not out[first].baro_rejected
    err = np.array([p.down_m for p in out]) - truth
    assert np.abs(err[first:]).max() < 1.0, f"largest error {np.abs(err[first:]).max():.2f} m"
    assert all(p.z_valid for p in out[first:])
    if gap_s >= 0.5:                          # longer than a barometer sample's worth: counted as a reset
        assert out[first].z_resets == out[first - 1].z_resets + 1
        assert out[first].z_reset_delta_m == pytest.approx(drop_m, abs=0.5)
    else:
        assert out[first].z_resets == out[first - 1].z_resets


def test_the_height_is_invalid_after_height_resets_max_resets_within_the_window_then_valid_again(hover):
    """HEIGHT_RESETS_MAX 2 s stalls, 2.5 s apart, each followed by a height reset: the last makes the
    height invalid (it keeps being reset: the estimate failsafe takes over), until the resets age
    out of HEIGHT_RESET_WINDOW_US."""
    out, truth, firsts = stalled(hover, 2.0, 1.0, at_us=1_000_000, stalls=HEIGHT_RESETS_MAX, every_us=2_500_000)
    assert [out[i].z_resets - out[i - 1].z_resets for i in firsts] == [1] * HEIGHT_RESETS_MAX
    assert all(p.z_valid for p in out[firsts[0]:firsts[-1]]) and not out[firsts[-1]].z_valid
    t0 = out[firsts[0]].time_us
    assert not any(p.z_valid for p in out[firsts[-1]:] if p.time_us - t0 <= HEIGHT_RESET_WINDOW_US)
    assert out[-1].z_valid and out[-1].time_us - t0 > HEIGHT_RESET_WINDOW_US


@pytest.mark.parametrize("gap_s", [0.5, 1.0])
def test_after_a_stall_the_first_gps_message_is_fused_not_rejected(gap_s):
    """Flying north at 5 m/s (level, no acceleration), no accelerometer sample for 0.5 s / 1 s: the
    prediction covers only DT_MAX_S of it, so the position lags by about 5 m/s x the gap. That time
    widens the GPS gates as it widens the barometer's prior, so the next GPS message is fused and,
    the position less known than one fix, restarts it (before: position and velocity rejected for
    EKF2_NOAID_TOUT, the estimate lagging meanwhile, then a reset)."""
    from fc_firmware.estimation.position import PositionEstimator
    from fc_firmware.parameters.param_table import make_param_table
    from simlink.geo import to_global

    p = make_param_table()
    p.update({"EKF2_GPS_DELAY": 0})
    pos = PositionEstimator(p, HOME)
    speed = 5.0

    def gps(t_us: int) -> None:
        g = to_global(HOME, speed * t_us * 1e-6, 0.0, 0.0)
        pos.fuse_gps(t_us, 3, 12, 50, round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), speed, 0.0)

    def fly(start_us: int, end_us: int) -> None:
        for t in range(start_us, end_us, 10_000):
            pos.predict(t, (0.0, 0.0, -GRAVITY_M_S2), (1.0, 0.0, 0.0, 0.0))
            pos.fuse_baro(t, HOME.alt_m)
            if t % 200_000 == 0:
                gps(t)

    gps(0)
    fly(0, 10_000_000)
    out = pos.output()
    assert out.xy_valid and not out.gps_pos_rejected and abs(out.north_m - speed * 10.0) < 0.2
    resets = out.xy_resets
    resume = 10_000_000 + round(gap_s * 1e6) + 50_000    # between two GPS messages
    fly(resume, resume + 10_000)                    # the first sample after the stall: the position lags
    out = pos.output()
    assert speed * out.time_us * 1e-6 - out.north_m > 0.8 * speed * gap_s
    fly(resume + 10_000, resume + 250_000)          # ... and the next GPS message
    out = pos.output()
    assert not out.gps_pos_rejected and not out.gps_vel_rejected
    assert out.xy_resets == resets + 1                # restarted from the fix (a gap longer than one fix's noise)
    assert abs(out.north_m - speed * out.time_us * 1e-6) < 0.3
