"""fc_firmware.vehicle.state_input: which plant message runs the loop and the state it runs on (pure)."""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.vehicle.sample_gate import Origin, to_sample
from fc_firmware.vehicle.state_input import StateInput

Q = (math.cos(0.05), math.sin(0.05), 0.0, 0.0)          # 5.7 deg of roll


def truth(t_us: int, rates=(0.1, -0.2, 0.3)):
    return mavlink2.MAVLink_hil_state_quaternion_message(t_us, list(Q), *rates, 473977420, 85455940, 488_000,
                                                         100, -50, 20, 0, 0, 0, 0, -1000)


def sensor(t_us: int, gyro=(0.01, 0.02, -0.03), accel=(0.0, 0.0, -9.81)):
    return mavlink2.MAVLink_hil_sensor_message(t_us, *accel, *gyro, 0.21, 0.0, 0.43, 955.0, 0.0, 488.0, 15.0,
                                               0x1FFF, 0)


def state_input(**params) -> StateInput:
    table = make_param_table()
    for name, value in params.items():
        table.set(name, value)
    return StateInput(table)


def test_truth_mode_runs_on_the_truth_and_reads_nothing_else():
    si = state_input()
    assert si.tick == "HIL_STATE_QUATERNION" and si.reads == {"HIL_STATE_QUATERNION"}
    m = truth(10_000)
    s = si.sample(m)
    assert s == to_sample(m, Origin.of(m))                 # exactly what the loop always flew on
    assert si.record() is None and si.health is None


def test_gyro_rates_take_the_attitude_of_the_truth_and_the_rates_of_the_gyro():
    si = state_input(EST_RATES_SRC=1)
    assert si.tick == "HIL_SENSOR" and si.reads == {"HIL_STATE_QUATERNION", "HIL_SENSOR"}
    assert si.sample(sensor(0)) is None                     # no truth yet: not usable
    t = truth(10_000)
    si.take(t)
    s = si.sample(sensor(10_000, gyro=(0.5, -0.25, 0.125)))
    ref = to_sample(t, Origin.of(t))
    assert s is not None and ref is not None
    assert s.q == ref.q and s.z_m == ref.z_m and s.velocity_ned_m_s == ref.velocity_ned_m_s
    assert s.rate_rad_s == (0.5, -0.25, 0.125) and s.time_us == 10_000
    assert si.sample(sensor(20_000, gyro=(math.nan, 0.0, 0.0))) is None
    assert si.rejected == 1 and "gyro" in si.last_rejected


def test_onboard_mode_runs_on_the_imu_and_reports_health_changes_once():
    si = state_input(EST_SOURCE=1, EST_ALIGN=1)
    assert si.tick == "HIL_SENSOR" and si.reads == {"HIL_STATE_QUATERNION", "HIL_SENSOR", "HIL_GPS"}
    si.take(truth(0))
    s = si.sample(sensor(0))
    ref = to_sample(truth(0), Origin.of(truth(0)))
    assert s is not None and ref is not None
    assert max(abs(a - b) for a, b in zip(s.q, ref.q)) < 1e-6        # aligned to the truth (one 1 us step)
    rec = si.record()
    assert rec is not None and abs(rec.roll_true_rad - rec.roll_est_rad) < 1e-6 and rec.roll_true_rad > 0.09
    notices = si.health_notices()
    assert all(not lost for lost, _ in notices)             # start-up is not a loss
    assert si.health_notices() == []                        # nothing changed since
    bad = sensor(10_000, accel=(math.inf, 0.0, -9.81))
    si.sample(bad)
    assert si.rejected == 1 and "accel not finite" in si.last_rejected
