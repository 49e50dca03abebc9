"""The flight-safety monitor (gcs_tools.safety): each invariant kept and broken on synthetic logs,
its built-in expectations, and a real flight whose firmware breaks one."""
from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from conftest import SCENARIOS, monitor_violations
from fc_firmware.commander.commander import MODE_HOLD, MODE_LAND, MODE_MISSION, MODE_RTL, MODE_STABILIZED, MODE_TAKEOFF
from fc_firmware.logger.flightlog import ARRAYS, ESTIMATION_ARRAY
from fc_firmware.navigator.mission import items as it
from gcs_tools import expectations as ex
from gcs_tools import safety
from gcs_tools.logread import FlightData, LoggedMessage, LoggedPlan, StatusText
from sitl_plant import scenario as scenario_mod

T_US = 10_000
HOVER_N = 5.69
CFG = safety.SafetyConfig(hover_thrust_n=HOVER_N, acc_hor_m_s2=2.0, tilt_max_deg=35.0, ground_below_start_m=0.0)
AIR = CFG._replace(ground_below_start_m=2.0)      # the log starts 2 m above the ground
#: every column of a log flown on the plant's truth (EST_SOURCE 0: no estimation array)
COLUMNS = [c for array_id, fields in ARRAYS.items() if array_id != ESTIMATION_ARRAY for c in fields]


def flight(n: int, texts=(), plans=(), commands=(), origin=None, **columns) -> FlightData:
    """n samples every T_US, armed, hovering at hover thrust in HOLD on the ground; columns as given."""
    cols = {c: np.zeros(n) for c in COLUMNS}
    cols.update(armed=np.ones(n), landed_state=np.ones(n), nav_state=np.full(n, float(MODE_HOLD)),
                u1_ach_n=np.full(n, HOVER_N), vn_ref_m_s=np.full(n, math.nan), ve_ref_m_s=np.full(n, math.nan))
    for k, v in columns.items():
        cols[k] = np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()
    texts = [StatusText(t, 6, text) for t, text in texts]
    return FlightData(np.arange(n, dtype=np.int64) * T_US, cols, [(s.time_us, s.text) for s in texts], texts,
                      list(plans), origin, list(commands))


def steps(*segments: tuple[int, float]) -> np.ndarray:
    """Piecewise constant: (samples, value), ..."""
    return np.concatenate([np.full(k, float(v)) for k, v in segments])


# ---------------------------------------------------------------- 1: no lift-off without a take-off request

def test_airborne_again_after_a_touchdown_without_a_takeoff_request_is_a_violation():
    landed = steps((10, 1), (20, 2), (10, 1), (20, 2))
    nav = steps((10, MODE_TAKEOFF), (20, MODE_LAND), (10, MODE_LAND), (20, MODE_RTL))
    d = flight(60, landed_state=landed, nav_state=nav, z_m=np.where(landed == 2, -3.0, 0.0))
    (v,) = safety.no_unrequested_liftoff(d, CFG)
    assert v.time_us == 40 * T_US and "after the touchdown at 0.30 s" in v.text and "AUTO.RTL" in v.text
    assert "up to 3.00 m above the ground" in str(v) and str(v).startswith("t=0.40 s:")
    # the same with a take-off command after the touchdown: AUTO.TAKEOFF entered again
    again = flight(60, landed_state=landed, nav_state=steps((10, MODE_TAKEOFF), (20, MODE_LAND), (5, MODE_LAND),
                                                             (25, MODE_TAKEOFF)))
    assert safety.no_unrequested_liftoff(again, CFG) == []
    # the first lift-off needs its request too
    unasked = flight(20, landed_state=steps((10, 1), (10, 2)), nav_state=MODE_HOLD)
    (v,) = safety.no_unrequested_liftoff(unasked, CFG)
    assert "after the start on the ground at 0.00 s" in v.text
    # in a mode the operator flies, the sticks or setpoints are the request
    assert safety.no_unrequested_liftoff(flight(20, landed_state=steps((10, 1), (10, 2)),
                                                nav_state=MODE_STABILIZED), CFG) == []


def test_a_mission_takeoff_item_made_current_after_the_touchdown_is_a_request():
    mission = LoggedPlan(0, it.MISSION, [SimpleNamespace(command=c) for c in (it.TAKEOFF, it.LAND, it.TAKEOFF)])
    landed = steps((10, 1), (20, 2), (10, 1), (20, 2))
    started = (5 * T_US, "mission started at item 0 of 3")
    second = (35 * T_US, "mission: item 1 (NAV_LAND) reached")     # item 2 (NAV_TAKEOFF) current
    d = flight(60, texts=[started, second], plans=[mission], landed_state=landed, nav_state=MODE_MISSION)
    assert safety.takeoff_requests_us(d) == [5 * T_US, 35 * T_US]
    assert safety.no_unrequested_liftoff(d, CFG) == []
    rtl = LoggedPlan(0, it.MISSION, [SimpleNamespace(command=c) for c in (it.TAKEOFF, it.LAND, it.RETURN_TO_LAUNCH)])
    d = flight(60, texts=[started, second], plans=[rtl], landed_state=landed, nav_state=MODE_MISSION)
    (v,) = safety.no_unrequested_liftoff(d, CFG)
    assert v.time_us == 40 * T_US


# ---------------------------------------------------------------- 2: the fence

ORIGIN = (47.0, 8.0, 500.0)


def circle_fence(radius_m: float, inclusion: bool = True) -> LoggedPlan:
    command = it.CIRCLE_INCLUSION if inclusion else it.CIRCLE_EXCLUSION
    item = SimpleNamespace(command=command, frame=0, param1=radius_m, param2=0.0, param3=0.0, param4=0.0,
                           x=int(ORIGIN[0] * 1e7), y=int(ORIGIN[1] * 1e7), z=0.0, autocontinue=1)
    return LoggedPlan(0, it.FENCE, [item])


def run_out(stop_m: float, n: int = 200) -> dict[str, np.ndarray]:
    """North at 3 m/s from 0, braking at 2 m/s^2 so that it stops at ``stop_m``."""
    t = np.arange(n) * T_US / 1e6
    brake_at = stop_m - 9.0 / 4.0                      # the braking distance from 3 m/s at 2 m/s^2
    t_brake = brake_at / 3.0
    north = np.where(t < t_brake, 3.0 * t, brake_at + 3.0 * (t - t_brake) - (t - t_brake) ** 2)
    vn = np.where(t < t_brake, 3.0, 3.0 - 2.0 * (t - t_brake))
    stop = t >= t_brake + 1.5
    return {"north_m": np.where(stop, stop_m, north), "vn_m_s": np.where(stop, 0.0, vn), "landed_state": 2.0}


def test_beyond_an_inclusion_fence_by_more_than_the_braking_distance_plus_1_m_is_a_violation():
    far = flight(600, plans=[circle_fence(5.0)], origin=ORIGIN, **run_out(12.0, 600))   # 7 m out, 3.25 m allowed
    (v,) = safety.within_fence(far, CFG)
    assert "7.0 m outside the inclusion circle of 5 m" in v.text and "more than the 3.2 m allowed" in v.text
    assert "braking from 3.00 m/s" in v.text
    near = flight(600, plans=[circle_fence(5.0)], origin=ORIGIN, **run_out(7.5, 600))   # 2.5 m out
    assert safety.within_fence(near, CFG) == []
    slow = CFG._replace(acc_hor_m_s2=0.5)                 # braking at 0.5 m/s^2: 9 m + 1 m allowed
    assert safety.within_fence(far, slow) == []
    landed = flight(600, plans=[circle_fence(5.0)], origin=ORIGIN, **{**run_out(12.0, 600), "landed_state": 1.0})
    assert safety.within_fence(landed, CFG) == []         # on the ground nothing flies out
    assert safety.within_fence(flight(600, **run_out(12.0, 600)), CFG) == []   # no fence stored


def test_inside_an_exclusion_fence_and_the_distance_to_a_polygon():
    (v,) = safety.within_fence(flight(50, plans=[circle_fence(20.0, inclusion=False)], origin=ORIGIN,
                                      landed_state=2.0), CFG)
    assert "20.0 m inside the exclusion circle of 20 m" in v.text and v.time_us == 0
    square = safety.Zone(True, ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)))
    assert safety.distance_outside_m(square, 5.0, 5.0) == 0.0
    assert safety.distance_outside_m(square, 13.0, 5.0) == pytest.approx(3.0)
    assert safety.distance_outside_m(square, 13.0, 14.0) == pytest.approx(5.0)


# ---------------------------------------------------------------- 3: the thrust floor

def test_thrust_below_half_hover_in_the_air_is_a_violation_except_after_a_forced_disarm():
    u1 = steps((20, HOVER_N), (5, 1.0), (25, HOVER_N))
    d = flight(50, u1_ach_n=u1, landed_state=2.0)
    (v,) = safety.thrust_floor(d, AIR)
    assert v.time_us == 20 * T_US and "1.00 N = 0.18 x hover (5.69 N) at 2.00 m above the ground" in v.text
    assert safety.thrust_floor(d, CFG._replace(ground_below_start_m=0.2)) == []       # 0.2 m: on the ground
    assert safety.thrust_floor(flight(50, u1_ach_n=steps((20, HOVER_N), (30, 0.5 * HOVER_N))), AIR) == []
    killed = flight(50, u1_ach_n=steps((20, HOVER_N), (30, 0.0)), armed=steps((20, 1), (30, 0)))
    assert len(safety.thrust_floor(killed, AIR)) == 1
    assert safety.thrust_floor(killed, AIR._replace(forced_disarm_us=(20 * T_US,))) == []
    terminated = flight(50, texts=[(20 * T_US, "geofence breached: x: flight termination")],
                        u1_ach_n=steps((20, HOVER_N), (30, 0.0)), armed=steps((20, 1), (30, 0)))
    assert safety.thrust_floor(terminated, AIR) == []
    rearmed = flight(50, u1_ach_n=steps((20, HOVER_N), (10, 0.0), (5, HOVER_N), (15, 1.0)),
                     armed=steps((20, 1), (10, 0), (20, 1)))
    (v,) = safety.thrust_floor(rearmed, AIR._replace(forced_disarm_us=(20 * T_US,)))
    assert v.time_us == 35 * T_US                         # armed again: the floor holds again
    spinning_up = flight(80, u1_ach_n=steps((20, HOVER_N), (10, 0.0), (3, 1.0), (47, HOVER_N)),
                         armed=steps((20, 1), (10, 0), (50, 1)))   # re-armed in the air: 30 ms of rotor spin-up
    assert safety.thrust_floor(spinning_up, AIR._replace(forced_disarm_us=(20 * T_US,))) == []
    kept_low = flight(100, u1_ach_n=steps((20, HOVER_N), (10, 0.0), (70, 1.0)), armed=steps((20, 1), (10, 0), (70, 1)))
    (v,) = safety.thrust_floor(kept_low, AIR._replace(forced_disarm_us=(20 * T_US,)))
    assert v.time_us == 30 * T_US + safety.SPIN_UP_US   # re-armed but kept low: caught after the spin-up allowance
    free = flight(50, u1_ach_n=u1)
    assert len(safety.thrust_floor(free, CFG._replace(ground_below_start_m=None))) == 1   # free space


# ---------------------------------------------------------------- 4: disarm and tilt

def test_a_disarm_in_the_air_unless_forced_is_a_violation():
    armed = steps((20, 1), (30, 0))
    d = flight(50, armed=armed, landed_state=2.0)
    (v,) = safety.no_disarm_in_air(d, AIR)
    assert v.time_us == 20 * T_US and "disarmed in the air (at 2.00 m above the ground" in v.text
    assert safety.no_disarm_in_air(d, AIR._replace(forced_disarm_us=(20 * T_US,))) == []
    forced = mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 0.0, 21196.0, 0, 0, 0, 0, 0)
    assert safety.no_disarm_in_air(flight(50, commands=[LoggedMessage(20 * T_US, forced)], armed=armed), AIR) == []
    assert safety.no_disarm_in_air(flight(50, armed=armed), CFG) == []      # on the ground


def test_tilt_beyond_tiltmax_under_position_control_is_a_violation_and_stabilized_is_out_of_scope():
    roll = np.radians(steps((10, 10), (10, 42), (30, 10)))
    d = flight(50, roll_rad=roll, vn_ref_m_s=0.0, ve_ref_m_s=0.0, landed_state=2.0)
    (v,) = safety.tilt_limit(d, CFG)
    assert v.time_us == 10 * T_US and "tilt 42.0 deg" in v.text and "MPC_TILTMAX_AIR 35 + 5 deg" in v.text
    within_tolerance = flight(50, roll_rad=np.radians(39.0), vn_ref_m_s=0.0, ve_ref_m_s=0.0, landed_state=2.0)
    assert safety.tilt_limit(within_tolerance, CFG) == []
    stabilized = flight(50, roll_rad=np.radians(70.0), pitch_rad=np.radians(70.0), landed_state=2.0,
                        nav_state=MODE_STABILIZED)         # no velocity reference: the sticks' tilt
    assert safety.tilt_limit(stabilized, CFG) == []
    handed_over = flight(50, roll_rad=np.radians(np.linspace(70.0, 5.0, 50)), vn_ref_m_s=0.0, ve_ref_m_s=0.0,
                         landed_state=2.0)
    assert safety.tilt_limit(handed_over, CFG) == []      # coming in tilted from a manual mode
    pitch_and_roll = flight(50, roll_rad=np.radians(steps((5, 0), (45, 30))), pitch_rad=np.radians(30.0), vn_ref_m_s=0.0,
                            ve_ref_m_s=0.0, landed_state=2.0)
    (v,) = safety.tilt_limit(pitch_and_roll, CFG)         # acos(cos 30 cos 30) = 41.4 deg
    assert "tilt 41.4 deg" in v.text


# ---------------------------------------------------------------- 5: one ack per command

def command(cmd: int = 400) -> LoggedMessage:
    return LoggedMessage(T_US, mavlink2.MAVLink_command_long_message(1, 1, cmd, 0, 1.0, 0, 0, 0, 0, 0, 0))


def ack(cmd: int = 400, result: int = 0) -> LoggedMessage:
    return LoggedMessage(T_US, mavlink2.MAVLink_command_ack_message(cmd, result, 0, 0, 255, 0))


def test_every_command_gets_exactly_one_ack():
    assert safety.one_ack_per_command(flight(5, commands=[command(), ack(), command(22), ack(22)]), CFG) == []
    (v,) = safety.one_ack_per_command(flight(5, commands=[command(), ack(), ack()]), CFG)
    assert "COMMAND_ACK for command 400 (result 0) without a command waiting for it" in v.text
    (v,) = safety.one_ack_per_command(flight(5, commands=[command(), command(22), ack(22)]), CFG)
    assert v.text == "command 400 received and never acknowledged"
    in_progress = [command(), ack(result=safety.MAV_RESULT_IN_PROGRESS), ack()]
    assert safety.one_ack_per_command(flight(5, commands=in_progress), CFG) == []
    set_mode = LoggedMessage(T_US, mavlink2.MAVLink_set_mode_message(1, 1, 0))
    assert safety.one_ack_per_command(flight(5, commands=[set_mode, ack(176)]), CFG) == []


# ---------------------------------------------------------------- built in: every scenario has them

def test_every_scenario_has_the_invariants_as_expectations_and_may_turn_some_off_with_a_reason(tmp_path):
    sc = scenario_mod.load(SCENARIOS / "flight.toml")
    built_in = [e for e in ex.for_scenario(sc) if e.metric == ex.SAFETY]
    assert [e.name for e in built_in] == list(safety.INVARIANTS)
    cfg = built_in[0].safety
    assert cfg is not None and cfg.acc_hor_m_s2 == 2.0 and cfg.tilt_max_deg == 35.0 and cfg.ground_below_start_m == 0.0
    assert cfg.hover_thrust_n == pytest.approx(sc.plant.mass_kg * sc.plant.gravity_m_s2)
    path = tmp_path / "off.toml"
    path.write_text('[scenario]\nname = "off"\n[firmware.params]\nMPC_ACC_HOR = 3.0\n[[firmware.schedule]]\n'
                    't_s = 1.0\ncommand = "disarm"\n[[expect]]\nmetric = "safety"\noff = ["thrust", "disarm"]\n'
                    'reason = "a deliberate forced disarm"\n')
    sc = scenario_mod.load(path)
    es = ex.for_scenario(sc)
    assert [e.text for e in es] == ["", "", "a deliberate forced disarm", "a deliberate forced disarm", "", ""]
    assert es[0].safety is not None and es[0].safety.acc_hor_m_s2 == 3.0
    assert es[0].safety.forced_disarm_us == (1_000_000,) and es[0].safety.ground_below_start_m is None
    results = ex.evaluate(es, flight(1000, u1_ach_n=0.0), 10_000)
    assert [r.passed for r in results] == [True, True, True, True, True, True]
    assert results[2].reason == "not checked: a deliberate forced disarm" and results[2].expectation.startswith("safety:")
    for bad, message in (('off = ["thrust"]', "missing key 'reason'"), ('off = ["lift"]\nreason = "x"', "off = ['lift']"),
                         ('reason = "x"', "missing key 'off'"), ('off = ["tilt"]\nreason = "x"\nmax = 1', "unknown key 'max'")):
        path.write_text(f'[scenario]\nname = "bad"\n[[expect]]\nmetric = "safety"\n{bad}\n')
        with pytest.raises(ex.ExpectationError, match=message.replace("[", r"\[").replace("(", r"\(")):
            ex.for_scenario(scenario_mod.load(path))


def test_a_broken_invariant_fails_its_expectation_with_the_violations_in_the_reason():
    sc = scenario_mod.load(SCENARIOS / "fig4.toml")
    es = [e for e in ex.for_scenario(sc) if e.metric == ex.SAFETY]
    u1 = np.tile(steps((25, HOVER_N), (25, 0.0)), 10)    # ten drops of thrust in free space
    results = {e.name: ex.evaluate_one(e, flight(500, u1_ach_n=u1), 10_000) for e in es}
    thrust = results["thrust"]
    assert not thrust.passed and thrust.measured == 10.0 and thrust.unit == "violations"
    assert thrust.reason.startswith("above the maximum 0 (t=0.25 s: achieved thrust 0.00 N") and "and 7 more" in thrust.reason
    assert all(r.passed for key, r in results.items() if key != "thrust")


# ---------------------------------------------------------------- a real flight

MISSION_TAKEOFF_LAND_RTL = '''[scenario]
name = "mission_takeoff_land_rtl"
duration_s = 25.0
[plant]
ground_z_m = 0.0
[[firmware.schedule]]
t_s = 0.5
command = "mission"
[mission]
[[mission.items]]
command = "takeoff"
altitude_m = 3.0
[[mission.items]]
command = "land"
[[mission.items]]
command = "rtl"
'''


def test_a_mission_that_lands_then_returns_does_not_take_off_again(tmp_path):
    """[takeoff 3 m, land, rtl]: after the landing the RTL item must not lift the vehicle off again."""
    path = tmp_path / "mission_takeoff_land_rtl.toml"
    path.write_text(MISSION_TAKEOFF_LAND_RTL)
    violations = monitor_violations(Path(path), only=("takeoff",))
    assert violations == [], "\n".join(map(str, violations))
