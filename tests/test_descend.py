"""DESCEND, the landing without a height estimate: the pure task (fc_firmware.setpoints.descend),
the land detector's stages without a vertical speed, the commander's estimate failsafe, and lockstep
flights (in process) in which the barometer fails at 5 m: the height goes invalid, the vehicle
descends, lands and disarms, never cutting its thrust in the air, the safety monitor passing."""
from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import assert_safe
from fc_firmware.commander.commander import Commander, Situation
from fc_firmware.commander.modes import MODE_ALTCTL, MODE_DESCEND, MODE_HOLD, MODE_LAND, MODE_STABILIZED
from fc_firmware.commander.transitions import Request, Source, State, decide
from fc_firmware.land_detector.land_detector import NO_VZ_LANDED_S, LandDetector, LandInput
from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.setpoints import descend as ds
from fc_firmware.setpoints.types import TiltSetpoint
from gcs_tools.engine import fly_to_memory
from simlink.gravity import GRAVITY_M_S2

P = make_param_table()
HOVER_N = P["VEH_MASS"] * GRAVITY_M_S2
DT = 0.01
STEP_US = 10_000
TOUCHDOWN = 0.2
LEVEL = TiltSetpoint()


# ------------------------------------------------------------------ the task

def run_blind(task: ds.Descend, accels, t0_us: int = 0, sticks: TiltSetpoint = LEVEL) -> list[ds.DescendCommand]:
    return [task.update(t0_us + k * STEP_US, DT, 0.5, False, a, sticks, HOVER_N, TOUCHDOWN) for k, a in enumerate(accels)]


def test_without_a_vertical_velocity_the_thrust_is_pxs_descent_thrust_level_and_never_the_height():
    task = ds.Descend()
    (cmd,) = run_blind(task, [0.0])
    assert cmd.velocity is None and cmd.attitude is not None and not cmd.touched_down
    ratio = cmd.attitude.thrust_n / HOVER_N
    assert ratio == pytest.approx(1.0 - 0.3 / GRAVITY_M_S2)          # PX4's 0.3 m/s^2 downward
    assert 0.5 < ratio < 1.0                                         # below hover, far above half of it
    assert (cmd.attitude.roll_rad, cmd.attitude.pitch_rad, cmd.attitude.yaw_rate_rad_s) == (0.0, 0.0, 0.0)
    tilted = run_blind(ds.Descend(), [0.0], sticks=TiltSetpoint(0.1, -0.05, 0.2))[0]
    assert (tilted.attitude.roll_rad, tilted.attitude.pitch_rad, tilted.attitude.yaw_rate_rad_s) == (0.1, -0.05, 0.2)


def test_with_a_vertical_velocity_the_velocity_loop_descends_at_mpc_land_speed():
    cmd = ds.Descend().update(0, DT, 0.7, True, math.nan, LEVEL, HOVER_N, TOUCHDOWN)
    assert cmd.attitude is None and cmd.velocity is not None and cmd.tilt == (0.0, 0.0)
    assert cmd.velocity.velocity_m_s[2] == 0.7
    assert all(math.isnan(x) for x in (*cmd.velocity.position_m, *cmd.velocity.velocity_m_s[:2]))


def test_a_touchdown_is_the_ground_stopping_the_commanded_acceleration():
    """Hover (0), sinking (0.3 m/s^2 down) for 2 s, the impact, then at rest: touchdown
    REST_CONFIRM_US after the filtered acceleration fell below half the commanded one, not before;
    the thrust then at the touchdown level."""
    task = ds.Descend()
    sink = [0.0] * 5 + [ds.DESCEND_ACC_M_S2] * 200
    cmds = run_blind(task, sink)
    assert not any(c.touched_down for c in cmds)
    rest = run_blind(task, [-50.0] + [0.0] * 100, t0_us=len(sink) * STEP_US)
    down = [k for k, c in enumerate(rest) if c.touched_down]
    assert down and down == list(range(down[0], len(rest)))
    assert ds.REST_CONFIRM_US / STEP_US <= down[0] <= ds.REST_CONFIRM_US / STEP_US + 1
    assert rest[-1].attitude.thrust_n == pytest.approx(TOUCHDOWN * HOVER_N)


def test_no_touchdown_before_the_descent_was_seen_nor_with_an_unknown_acceleration():
    """At the start the vehicle still hovers (0 measured): that is no touchdown; a NaN (accelerometer
    lost) keeps the descent's thrust."""
    assert not any(c.touched_down for c in run_blind(ds.Descend(), [0.0] * 200))
    task = ds.Descend()
    run_blind(task, [ds.DESCEND_ACC_M_S2] * 50 + [0.0] * 100)
    assert task.touched_down
    (cmd,) = run_blind(task, [math.nan], t0_us=150 * STEP_US)
    assert not cmd.touched_down and cmd.attitude.thrust_n == pytest.approx(ds.descent_thrust_ratio() * HOVER_N)


def test_a_false_touchdown_in_the_air_returns_to_the_descent_thrust_at_once():
    """At the touchdown thrust in the air the vehicle accelerates down at 0.8 g: sinking again."""
    task = ds.Descend()
    run_blind(task, [ds.DESCEND_ACC_M_S2] * 50 + [0.0] * 100)
    assert task.touched_down
    cmds = run_blind(task, [0.8 * GRAVITY_M_S2] * 5, t0_us=150 * STEP_US)
    assert not cmds[-1].touched_down
    assert cmds[-1].attitude.thrust_n == pytest.approx(ds.descent_thrust_ratio() * HOVER_N)


# ------------------------------------------------------------------ the land detector without a vertical speed

def no_vz(thrust_ratio: float, rate: float = 0.0) -> LandInput:
    return LandInput(True, 0.0, 0.0, thrust_ratio, False, False, vertical_speed_valid=False, tilt_rate_rad_s=rate)


def test_without_a_vertical_speed_landed_takes_minimal_thrust_and_no_rotation_for_pxs_8_s():
    ld = LandDetector(P)
    ld.reset(landed=False)
    stage_us = round(P["LNDMC_TRIG_TIME"] * 1e6 / 3)
    t = 0
    for _ in range(1000):                           # the descent's thrust: never landed
        t += STEP_US
        assert not ld.update(t, no_vz(ds.descent_thrust_ratio()))
    start = t + STEP_US
    landed_at = None
    while landed_at is None and t < start + 20_000_000:
        t += STEP_US
        if ld.update(t, no_vz(TOUCHDOWN)):
            landed_at = t
    assert landed_at is not None
    assert landed_at - start >= NO_VZ_LANDED_S * 1e6 + 2 * stage_us
    assert landed_at - start <= NO_VZ_LANDED_S * 1e6 + 2 * stage_us + 3 * STEP_US


def test_without_a_vertical_speed_rotation_or_thrust_restarts_the_wait_and_a_landed_vehicle_stays():
    ld = LandDetector(P)
    ld.reset(landed=False)
    t = 0
    for k in range(int(NO_VZ_LANDED_S * 100) - 10):
        t += STEP_US
        ld.update(t, no_vz(TOUCHDOWN))
    t += STEP_US
    ld.update(t, no_vz(TOUCHDOWN, rate=math.radians(P["LNDMC_ROT_MAX"]) * 1.1))     # rotating: not landed
    for k in range(int(NO_VZ_LANDED_S * 100) - 10):
        t += STEP_US
        assert not ld.update(t, no_vz(TOUCHDOWN))
    ground = LandDetector(P)                         # on the ground (landed) when the height goes: stays
    for k in range(100):
        assert ground.update((k + 1) * STEP_US, no_vz(0.0))
    assert not ground.update(101 * STEP_US, no_vz(1.2))                           # a take-off leaves at once


# ------------------------------------------------------------------ the commander and the gate

@pytest.mark.parametrize("mode", [MODE_STABILIZED, MODE_ALTCTL, MODE_HOLD, MODE_LAND])
def test_the_height_lost_in_the_air_in_any_mode_is_descend(mode):
    """STABILIZED flies the paper's height loop on the height: it needs it as every mode does."""
    c = Commander(P)
    c.nav_mode = mode
    sit = Situation(armed=True, landed=False, plant_ok=True, z_valid=False)
    c.update(1_000_000, sit)
    assert c.nav_mode == MODE_DESCEND and c.failsafe == "estimate"
    assert any("height estimate lost: failsafe DESCEND" in n.text for n in c.take_notices())
    c.update(1_010_000, sit)                        # in effect: asked once
    assert c.nav_mode == MODE_DESCEND and c.take_notices() == []


def test_the_gate_row_sends_a_failsafe_without_a_height_to_descend_and_refuses_descend_otherwise():
    air, ground = State(True, False, z_valid=False), State(True, True, z_valid=False)
    for mode in (MODE_STABILIZED, MODE_ALTCTL, MODE_HOLD, MODE_LAND):
        d = decide(Request(mode, Source.FAILSAFE), air)
        assert d.accepted and d.mode == MODE_DESCEND and "no height estimate, in the air" in d.reason
        assert decide(Request(mode, Source.FAILSAFE), ground).mode == MODE_HOLD
    assert decide(Request(MODE_LAND, Source.OPERATOR), air).mode == MODE_DESCEND
    assert not decide(Request(MODE_DESCEND, Source.OPERATOR), air._replace(z_valid=True)).accepted


# ------------------------------------------------------------------ lockstep flights

FAIL_AT_S = 12.0
FLIGHT = """[scenario]
name = "{name}"
description = "take off to 5 m, the barometer off at {fail} s: the height invalid, DESCEND, landed, disarmed"
duration_s = {duration}
[plant]
ground_z_m = 0.0
[sensors.imu]
gyro_turn_on_bias_sigma_rad_s = 0.0
accel_turn_on_bias_sigma_m_s2 = 0.0
[firmware.params]
EST_SOURCE = 1
EKF2_GPS_DELAY = 120
EKF2_NOAID_TOUT = 500000    # the height invalid 0.5 s after its last barometer sample: at 5 m
SYS_FAILURE_EN = 1
[[firmware.schedule]]
t_s = 1.0
command = "arm"
[[firmware.schedule]]
t_s = 2.0
command = "takeoff"
altitude_m = 5.0
[[firmware.schedule]]
t_s = {fail}
command = "inject_failure"
unit = "baro"
failure = "off"
{more}"""
BARO_BACK = """[[firmware.schedule]]
t_s = 15.0
command = "inject_failure"
unit = "baro"
failure = "ok"
"""


def fly(tmp_path, name: str, more: str = "", duration_s: float = 40.0):
    path = tmp_path / f"{name}.toml"
    path.write_text(FLIGHT.format(name=name, fail=FAIL_AT_S, duration=duration_s, more=more))
    return path, fly_to_memory(path)[1]


def text_at_s(d, needle: str) -> float:
    return next(m.time_us / 1e6 for m in d.statustexts if needle in m.text)


def assert_landed_and_disarmed_without_a_cut(path, d) -> None:
    height = -d["down_true_m"]
    armed = d["armed"] > 0.5
    air = height > 0.3
    assert np.all(armed[air & (d.t > 3.0)])                                  # never a disarm in the air
    assert d["u1_ach_n"][air & armed].min() >= 0.5 * HOVER_N                 # never a thrust cut in the air
    assert not armed[-1] and height[-1] < 0.05                               # landed, disarmed
    assert "landed: auto-disarm" in [m.text for m in d.statustexts]
    assert_safe(path, d)                                                     # the flight-safety monitor


def test_the_height_lost_at_5_m_descends_blind_lands_and_disarms(tmp_path):
    path, d = fly(tmp_path, "blind_descent")
    lost = text_at_s(d, "height estimate lost: failsafe DESCEND")
    k = int(np.searchsorted(d.t, lost))
    assert FAIL_AT_S < lost <= FAIL_AT_S + 1.0 and -d["down_true_m"][k] > 4.5      # at 5 m
    assert d["z_valid"][k + 1] == 0.0 and d["nav_state"][k + 1] == MODE_DESCEND and d["failsafe"][k + 1] == 5.0
    height = -d["down_true_m"]
    sinking = (d.t > lost + 0.5) & (height > 0.3)
    assert np.all(d["u1_ach_n"][sinking] == pytest.approx(ds.descent_thrust_ratio() * HOVER_N, rel=1e-3))
    assert np.abs(np.degrees(d["roll_true_rad"][sinking])).max() < 2.0                 # level
    assert np.abs(np.degrees(d["pitch_true_rad"][sinking])).max() < 2.0
    touchdown = d.t[np.flatnonzero((d.t > lost) & (height < 0.01))[0]]
    disarmed = d.t[np.flatnonzero((d.t > lost) & (d["armed"] < 0.5))[0]]
    # the land detector's longer wait without a vertical speed, then COM_DISARM_LAND
    assert touchdown + NO_VZ_LANDED_S + P["COM_DISARM_LAND"] < disarmed < touchdown + NO_VZ_LANDED_S + 5.0
    assert_landed_and_disarmed_without_a_cut(path, d)


def test_the_height_back_during_descend_lands_on_the_velocity_loop_at_mpc_land_speed(tmp_path):
    path, d = fly(tmp_path, "descend_back", BARO_BACK)
    assert text_at_s(d, "height estimate valid") <= 15.1
    later = (d.t > 18.0) & (-d["down_true_m"] > 0.5)
    assert np.all(d["nav_state"][later] == MODE_DESCEND)                       # the failsafe stays in effect
    assert np.all(d["vd_ref_m_s"][later] == pytest.approx(P["MPC_LAND_SPEED"], abs=0.01))   # the smoothed reference
    assert np.abs(d["vd_true_m_s"][later] - P["MPC_LAND_SPEED"]).max() < 0.15
    assert_landed_and_disarmed_without_a_cut(path, d)
