"""Every mode change through the commander's gate, flown: requests from a mission hand-over, a
scenario's schedule, the ground station and the failsafes meet the same preconditions.

Flights in the in-process engine (byte-identical to lockstep), judged on the onboard log; the
ground-station cases on the firmware's protocol object at synthetic time.
"""
import math

import numpy as np
from pymavlink.dialects.v20 import common as M

from fc_firmware.commander.commander import MODE_HOLD, MODE_LAND, MODE_MISSION, MODE_OFFBOARD, MODE_RTL, Situation
from fc_firmware.vehicle.inner_loop import Sample
from fc_firmware.navigator.mission import items as it
from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.vehicle.state_input import Health
from gcs_tools import engine
from gcs_tools.logread import read_log

from mission_gcs import Gcs, vehicle, waypoint
from test_gcs_protocol import acks, command, texts

P = make_param_table()


def fly(tmp_path, text: str, name: str):
    scenario = tmp_path / f"{name}.toml"
    scenario.write_text(text)
    log = tmp_path / f"{name}.tlog"
    engine.fly_inprocess(scenario, str(log), progress_s=1000.0)
    return read_log(log)


LAND_THEN_RTL = """
[scenario]
name = "land_then_rtl"
duration_s = 25.0
[plant]
ground_z_m = 0.0
[[firmware.schedule]]
t_s = 0.5
command = "mission"
[[mission.items]]
command = "takeoff"
altitude_m = 3.0
[[mission.items]]
command = "land"
[[mission.items]]
command = "rtl"
"""


def test_a_mission_rtl_item_after_its_landing_does_not_take_off_again(tmp_path):
    d = fly(tmp_path, LAND_THEN_RTL, "land_then_rtl")
    height = -np.asarray(d["z_m"])
    airborne = height > 0.3
    assert airborne.any(), "the take-off item was flown"
    first_down = np.nonzero(airborne)[0][-1] if not airborne[-1] else None
    assert first_down is not None, "landed at the end"
    up = np.nonzero(airborne)[0]
    assert np.all(np.diff(up) == 1), "airborne once only: no take-off after the touchdown"
    assert MODE_RTL not in set(d["nav_state"])
    assert height.max() < 3.0 + 0.5
    assert d["armed"][-1] == 0.0                                        # auto-disarmed on the ground
    said = [s.text for s in d.statustexts]
    assert any("AUTO.RTL: already landed" in t for t in said), said


GOTO_AFTER_TAKEOFF = """
[scenario]
name = "{name}"
duration_s = {duration_s}
[plant]
ground_z_m = 0.0
[firmware.params]
GF_ACTION = 2
[[firmware.schedule]]
t_s = 0.5
command = "arm"
[[firmware.schedule]]
t_s = 1.0
command = "takeoff"
altitude_m = 4.0
[[firmware.schedule]]
t_s = 8.0
command = "goto"
target_m = [{north_m}, 0.0, -4.0]
[[mission.fence]]
type = "{fence}"
center_m = [{fence_north_m}, 0.0]
radius_m = {radius_m}
"""
GOTO_THROUGH_EXCLUSION = GOTO_AFTER_TAKEOFF.format(name="goto_exclusion", duration_s=30.0, north_m=40.0,
                                                   fence="circle_exclusion", fence_north_m=20.0, radius_m=5.0)
GOTO_OUTSIDE_INCLUSION = GOTO_AFTER_TAKEOFF.format(name="goto_outside", duration_s=14.0, north_m=50.0,
                                                   fence="circle_inclusion", fence_north_m=0.0, radius_m=20.0)


def test_a_fence_hold_ends_the_goto_it_interrupts(tmp_path):
    """The goto's target lies beyond an exclusion zone: the breach's HOLD stops the vehicle within
    the braking distance and holds there, instead of flying on to the target."""
    d = fly(tmp_path, GOTO_THROUGH_EXCLUSION, "goto_exclusion")
    north, east = np.asarray(d["north_m"]), np.asarray(d["east_m"])
    inside = np.hypot(north - 20.0, east) < 5.0
    assert inside.any(), "the goto flew towards the exclusion zone"
    k = np.nonzero(inside)[0][0]
    assert d["nav_state"][k] == MODE_HOLD and d["failsafe"][k] == 6
    v, a, j = math.hypot(d["vn_m_s"][k], d["ve_m_s"][k]), P["MPC_ACC_HOR"], P["MPC_JERK_MAX"]
    assert north[k:].max() < north[k] + v * v / (2.0 * a) + v * a / (2.0 * j) + 1.0
    assert north.max() < 25.0 and abs(north[-1] - north[k]) < 2.0          # never on to 40 m
    assert d["north_ref_m"][-1] < 25.0                                      # the goto target is gone


def test_a_goto_beyond_the_inclusion_fence_is_refused(tmp_path):
    d = fly(tmp_path, GOTO_OUTSIDE_INCLUSION, "goto_outside")
    assert np.hypot(d["north_m"], d["east_m"]).max() < 1.0
    said = [s.text for s in d.statustexts]
    assert any("goto: target outside the geofence" in t for t in said), said


# -- ground station, at synthetic time ---------------------------------------------------------------
def level(t_us: int, z_m: float = 0.0) -> Sample:
    return Sample(t_us, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), z_m)


def no_position(g):
    """The onboard estimate without a horizontal position (as after a GPS loss)."""
    g.ap.state_input._health = Health(attitude=True, xy=False, z=True, gyro=True, accel=True, mag=True, baro=True,
                                      gps=False, mag_field=True, hgt_innov=True)


def test_a_refused_mission_start_leaves_the_vehicle_disarmed():
    g = vehicle()
    gcs = Gcs(g)
    assert gcs.upload([waypoint(0, 0, 5, command=it.TAKEOFF), waypoint(20, 0, 5)])[0] == M.MAV_MISSION_ACCEPTED
    g.ap.step(level(10_000))
    no_position(g)
    replies = command(g, M.MAV_CMD_MISSION_START, math.nan, math.nan, now_us=20_000)
    assert acks(replies) == [M.MAV_RESULT_TEMPORARILY_REJECTED]
    assert not g.fc.armed
    assert "AUTO.MISSION: no position estimate" in texts([r.msg for r in replies])


def flying(g, t_us: int = 0):
    """Armed in the air (the land detector past take-off), as after a take-off."""
    g.fc.arm()
    g.ap.land.reset(landed=False)
    g.ap.step(level(t_us, -5.0))


def test_land_and_rtl_are_accepted_without_a_position_and_rtl_lands():
    for cmd, mode in ((M.MAV_CMD_NAV_LAND, MODE_LAND), (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, MODE_LAND)):
        g = vehicle()
        flying(g, 10_000)
        no_position(g)
        assert acks(command(g, cmd, now_us=20_000)) == [M.MAV_RESULT_ACCEPTED]
        assert g.ap.commander.nav_mode == mode


def test_an_offboard_loss_found_disarmed_does_not_survive_arming():
    g = vehicle(SP_LOSS_T=0.5)
    c = g.ap.commander
    on_ground = Situation(armed=False, landed=True, plant_ok=True)
    c.offboard.accept(c.offboard.setpoint, 0, "test")
    assert c.request_mode(MODE_OFFBOARD, 0, on_ground).accepted
    c.update(1_000_000, on_ground)                    # the stream is lost while disarmed
    assert c.failsafe is None
    armed = on_ground._replace(armed=True)
    c.update(1_010_000, armed)
    assert c.failsafe is None and not c.critical(True, True, False)


def test_gcs_loss_on_the_ground_changes_no_mode():
    g = vehicle(GCS_LOSS_ACT=1, GCS_HB_LOSS_T=1.0)
    c = g.ap.commander
    c.gcs_heartbeat(0)
    on_ground = Situation(armed=True, landed=True, plant_ok=True)
    before = c.nav_mode
    c.update(2_000_000, on_ground)
    assert c.gcs_lost and c.nav_mode == before and c.failsafe is None


def test_arming_outside_the_inclusion_fence_is_refused():
    g = vehicle()
    gcs = Gcs(g)
    far = waypoint(100, 0, 0)
    fence = it.make(it.CIRCLE_INCLUSION, M.MAV_FRAME_GLOBAL, 20.0, x=far.x, y=far.y, z=0.0)
    assert gcs.upload([fence], it.FENCE)[0] == M.MAV_MISSION_ACCEPTED
    g.ap.step(level(10_000))
    replies = command(g, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, now_us=20_000)
    assert acks(replies) == [M.MAV_RESULT_TEMPORARILY_REJECTED] and not g.fc.armed
    assert "arm: outside the geofence" in texts([r.msg for r in replies])


def test_home_follows_the_settling_estimate_until_arming():
    g = vehicle()
    for k, z in enumerate((-0.2, -0.1, 0.0)):
        g.ap.step(level(10_000 * (k + 1), z))
        assert g.ap.home.down_m == z
    g.fc.arm()
    g.ap.step(level(50_000, 0.05))
    g.ap.step(level(60_000, 0.07))
    assert g.ap.home.down_m == 0.05 or g.ap.home.down_m == 0.0    # fixed from the arming on


def test_mission_mode_is_refused_on_the_ground_from_the_navigator():
    g = vehicle()
    c = g.ap.commander
    d = c.navigator_mode(MODE_RTL, Situation(armed=True, landed=True, plant_ok=True))
    assert not d.accepted and c.nav_mode != MODE_RTL
    assert MODE_MISSION != c.nav_mode


LAND_THEN_WAYPOINT = LAND_THEN_RTL.replace('''command = "rtl"''', '''command = "waypoint"
target_m = [10.0, 0.0, -3.0]''').replace('"land_then_rtl"', '"land_then_waypoint"')


def test_a_mission_waypoint_after_its_landing_does_not_take_off_again(tmp_path):
    """Only a take-off item flies on after the mission's own touchdown (a waypoint ends the mission)."""
    d = fly(tmp_path, LAND_THEN_WAYPOINT, "land_then_waypoint")
    up = np.nonzero(-np.asarray(d["z_m"]) > 0.3)[0]
    assert up.size and np.all(np.diff(up) == 1), "airborne once only"
    assert np.hypot(d["north_m"], d["east_m"]).max() < 1.0
    assert d["armed"][-1] == 0.0
    assert any("after the landing needs a take-off item first" in s.text for s in d.statustexts)


LAND_THEN_TAKEOFF = LAND_THEN_RTL.replace('''command = "rtl"''', '''command = "takeoff"
altitude_m = 3.0
[[mission.items]]
command = "land"''').replace('"land_then_rtl"', '"land_then_takeoff"')


def test_a_take_off_item_after_the_landing_flies_on(tmp_path):
    d = fly(tmp_path, LAND_THEN_TAKEOFF, "land_then_takeoff")
    up = np.nonzero(-np.asarray(d["z_m"]) > 0.3)[0]
    assert up.size and np.count_nonzero(np.diff(up) > 1) == 1, "two flights: the take-off item flew again"
