"""Missions flown headless in lockstep, measured from the onboard log: the shipped mission_square
(two processes), a QGroundControl plan with a DO_JUMP and an RTL to its rally point, and
geofence breaches (in-process engine, byte-identical to lockstep). The targets come from the
scenario and plan files, the limits from the firmware's parameter table."""
import math
import re
import tomllib

import numpy as np
import pytest

from fc_firmware.commander.commander import MODE_HOLD, MODE_MISSION, MODE_RTL
from fc_firmware.parameters.param_table import make_param_table
from gcs_tools import engine
from gcs_tools.logread import read_log
from simlink.geo import PX4_SITL_HOME, GeoPoint, to_local

from conftest import ROOT, SCENARIOS, judge_shipped

P = make_param_table()
REACHED = re.compile(r"mission: item (\d+) \((\w+)\) reached")


@pytest.fixture(scope="module")
def square_log(flown):
    return flown("mission_square")


@pytest.fixture(scope="module")
def square(square_log):
    return read_log(square_log)


def square_items() -> list[dict]:
    with open(SCENARIOS / "mission_square.toml", "rb") as f:
        return tomllib.load(f)["mission"]["items"]


def reached(d) -> list[tuple[int, float]]:
    """(item, time [s]) of every "reached" event in the log, in order."""
    return [(int(m.group(1)), s.time_us / 1e6) for s in d.statustexts if (m := REACHED.match(s.text))]


def at(d, t_s: float) -> int:
    return min(int(np.searchsorted(d.t, t_s)), len(d.t) - 1)


def test_mission_square_reaches_every_position_item_in_order_within_its_acceptance_radius(square, square_log):
    items = square_items()
    positions = [k for k, e in enumerate(items) if e["command"] != "change_speed"]
    events = reached(square)
    assert [k for k, _ in events] == positions
    for k, t in events:
        e, i = items[k], at(square, t)
        here = (square["north_m"][i], square["east_m"][i], square["z_m"][i])
        if e["command"] == "waypoint":
            n, east, down = e["target_m"]
            radius = e.get("acceptance_m", P["NAV_ACC_RAD"])
            assert math.hypot(here[0] - n, here[1] - east) <= radius, (k, here)
            assert abs(here[2] - down) <= P["NAV_MC_ALT_RAD"]
        elif e["command"] == "takeoff":
            assert abs(-here[2] - e["altitude_m"]) <= P["NAV_MC_ALT_RAD"]
    judge_shipped("mission_square", square_log)


def test_mission_square_stays_within_the_tilt_and_speed_limits_lands_on_its_last_item_and_disarms(square):
    d, items = square, square_items()
    flying = d["armed"] > 0.5
    tilt = np.degrees(np.arccos(np.cos(d["roll_rad"]) * np.cos(d["pitch_rad"])))
    assert tilt[flying].max() <= P["MPC_TILTMAX_AIR"]
    speed = np.hypot(d["vn_m_s"], d["ve_m_s"])
    mission_speed = next(e["speed_m_s"] for e in items if e["command"] == "change_speed")
    assert speed.max() <= 1.1 * mission_speed <= P["MPC_XY_VEL_MAX"]     # the DO_CHANGE_SPEED, 10 % overshoot
    land = items[-1]
    assert land["command"] == "land"
    assert math.hypot(d["north_m"][-1] - land["target_m"][0], d["east_m"][-1] - land["target_m"][1]) < 1.0
    assert d["z_m"][-1] == pytest.approx(0.0, abs=0.05) and d["armed"][-1] == 0.0
    in_mission = np.nonzero(d["nav_state"] == MODE_MISSION)[0]
    assert in_mission.size and d["armed"][in_mission[0]] == 1.0
    assert "mission finished, landed" in [s.text for s in d.statustexts]


def test_the_adaptive_inner_loop_keeps_estimating_the_new_inertia_during_the_mission(square):
    with open(SCENARIOS / "mission_square.toml", "rb") as f:
        sc = tomllib.load(f)
    load = sc["events"][0]
    d = square
    landed_at = next(t for k, t in reached(d) if k == len(square_items()) - 1)
    i = at(d, landed_at)
    assert d["roll_j_hat"][i] == pytest.approx(load["jx_kg_m2"], rel=0.05)
    assert d["pitch_j_hat"][i] == pytest.approx(load["jy_kg_m2"], rel=0.05)


# -- a QGroundControl plan: DO_JUMP, RTL to the rally point ---------------------------------------
def fly(tmp_path, scenario, name: str):
    log = tmp_path / f"{name}.tlog"
    engine.fly_inprocess(scenario, str(log), progress_s=1000.0)
    return read_log(log)


def test_a_plan_file_mission_jumps_back_once_and_returns_to_the_nearer_rally_point(tmp_path):
    import json
    plan = json.loads((ROOT / "tests" / "data" / "loop_rally.plan").read_text())
    d = fly(tmp_path, ROOT / "tests" / "data" / "plan_mission.toml", "plan")
    assert [k for k, _ in reached(d)] == [0, 2, 3, 2, 3]              # DO_JUMP (item 4) back to 2, once
    assert "mission: item 5 (NAV_RETURN_TO_LAUNCH): returning to launch" in [s.text for s in d.statustexts]
    lat, lon, _ = plan["rallyPoints"]["points"][0]
    rally = to_local(PX4_SITL_HOME, GeoPoint(lat, lon, PX4_SITL_HOME.alt_m))
    last_wp = next(e for e in reversed(plan["mission"]["items"]) if e["command"] == 16)["params"]
    wp = to_local(PX4_SITL_HOME, GeoPoint(last_wp[4], last_wp[5], PX4_SITL_HOME.alt_m))
    assert math.hypot(rally[0] - wp[0], rally[1] - wp[1]) < math.hypot(wp[0], wp[1])     # the rally point is nearer
    assert math.hypot(d["north_m"][-1] - rally[0], d["east_m"][-1] - rally[1]) < 1.0
    assert MODE_RTL in set(d["nav_state"]) and d["armed"][-1] == 0.0


# -- geofence breaches ------------------------------------------------------------------------------
FENCE_SCENARIO = """
[scenario]
name = "fence"
duration_s = 45.0
[plant]
ground_z_m = 0.0
[firmware.params]
GF_ACTION = {action}
RTL_RETURN_ALT = 6.0
[[firmware.schedule]]
t_s = 0.5
command = "mission"
[[mission.items]]
command = "takeoff"
altitude_m = 4.0
[[mission.items]]
command = "waypoint"
target_m = [30.0, 0.0, -4.0]
[[mission.fence]]
type = "circle_inclusion"
center_m = [0.0, 0.0]
radius_m = 15.0
"""


@pytest.mark.parametrize("action,mode", [(2, MODE_HOLD), (3, MODE_RTL)])
def test_a_fence_breach_starts_its_action_in_the_iteration_of_the_crossing(tmp_path, action, mode):
    scenario = tmp_path / "fence.toml"
    scenario.write_text(FENCE_SCENARIO.format(action=action))
    d = fly(tmp_path, scenario, "fence")
    dist = np.hypot(d["north_m"], d["east_m"])
    outside = np.nonzero(dist > 15.0)[0]
    assert outside.size, "the waypoint beyond the fence was flown towards"
    k = outside[0]
    assert d["nav_state"][k - 1] == MODE_MISSION and d["nav_state"][k] == mode     # within one loop period
    assert d["failsafe"][k] == 6                                                    # geofence
    texts = [s.text for s in d.statustexts if s.time_us == round(d.t[k] * 1e6)]
    assert "geofence breached: outside the inclusion circle of 15 m: failsafe " + (
        "HOLD" if mode == MODE_HOLD else "AUTO.RTL") in texts
    if mode == MODE_HOLD:        # stopped within the jerk-limited stopping distance v^2/2a + v a/2j (+1 m), held there
        v, a, j = math.hypot(d["vn_m_s"][k], d["ve_m_s"][k]), P["MPC_ACC_HOR"], P["MPC_JERK_MAX"]
        assert dist[k:].max() < dist[k] + v * v / (2.0 * a) + v * a / (2.0 * j) + 1.0
        assert abs(dist[-1] - dist[k]) < 0.5
    else:
        assert d["armed"][-1] == 0.0 and dist[-1] < 1.0        # returned home and landed


def test_the_log_keeps_the_stored_plan_and_the_track_figure_draws_it_over_the_flown_track(square, square_log):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from gcs_tools import plot

    assert square.origin == pytest.approx((PX4_SITL_HOME.lat_deg, PX4_SITL_HOME.lon_deg, PX4_SITL_HOME.alt_m))
    plan = [p for p in square.plans if p.mission_type == 0]
    assert len(plan) == 1 and plan[0].time_us == 0                    # stored at the first sample
    items = square_items()
    assert [m.command for m in plan[0].items] == [{"takeoff": 22, "change_speed": 178, "waypoint": 16,
                                                   "land": 21}[e["command"]] for e in items]
    fig = plot.track(plt, [square_log], None)
    line = next(ln for ln in fig.axes[0].lines if ln.get_label() == "planned (mission items)")
    planned = [tuple(e["target_m"][:2]) for e in items if "target_m" in e]
    drawn = list(zip(line.get_ydata(), line.get_xdata()))             # (the take-off item has no position)
    assert np.allclose(np.array(drawn, dtype=float), np.array(planned), atol=0.02)   # degE7 on the wire: ~1 cm
    plt.close(fig)


# -- the mission taken away in flight ---------------------------------------------------------------
CLEAR_SCENARIO = """
[scenario]
name = "clear"
duration_s = 30.0
[plant]
ground_z_m = 0.0
[[firmware.schedule]]
t_s = 0.5
command = "mission"
[[mission.items]]
command = "takeoff"
altitude_m = 4.0
[[mission.items]]
command = "waypoint"
target_m = [200.0, 0.0, -4.0]
"""


def test_mission_clear_all_mid_leg_holds_where_its_braking_stops_within_one_iteration(tmp_path):
    """MISSION_CLEAR_ALL through the vehicle's MAVLink protocol while flying to a far waypoint:
    AUTO.MISSION hands over to HOLD in the next iteration, says so, and the vehicle stops within
    its braking distance instead of flying on to the deleted waypoint, and holds where the braking
    stops (PX4: loiter at the braking stop point, reported)."""
    from pymavlink.dialects.v20 import common as M
    scenario = tmp_path / "clear.toml"
    scenario.write_text(CLEAR_SCENARIO)
    log = tmp_path / "clear.tlog"
    flight = engine.InProcessFlight(scenario, str(log), progress_s=1000.0)
    gcs, rx = M.MAVLink(None, srcSystem=255, srcComponent=190), M.MAVLink(None)
    clear = rx.decode(bytearray(M.MAVLink_mission_clear_all_message(1, 1, M.MAV_MISSION_TYPE_ALL).pack(gcs)))
    cleared_us = None
    try:
        while not flight.done:
            flight.command(flight.firmware(flight.sample()))
            flight.step()
            if cleared_us is None and flight.fw.ap.state.position_m[0] > 30.0:
                cleared_us = flight.sim.time_us
                acks = [r.msg for r in flight.fw.gcs.handle(clear, cleared_us) if r.msg.get_type() == "MISSION_ACK"]
                assert [a.type for a in acks] == [M.MAV_MISSION_ACCEPTED]
    finally:
        flight.fw.close()
    assert cleared_us is not None, "the leg to the far waypoint was never flown"
    d = read_log(log)
    k = int(np.searchsorted(d.t, cleared_us / 1e6))         # the first iteration after the clear
    assert d["nav_state"][k - 1] == MODE_MISSION and d["nav_state"][k] == MODE_HOLD
    texts = [s.text for s in d.statustexts if s.time_us >= cleared_us]
    assert any("no valid mission, holding" in t for t in texts), texts
    v, a, j = math.hypot(d["vn_m_s"][k], d["ve_m_s"][k]), P["MPC_ACC_HOR"], P["MPC_JERK_MAX"]
    assert v > 2.0                                          # it was under way when the mission went
    north = d["north_m"]
    assert north[k:].max() < north[k] + v * v / (2.0 * a) + v * a / (2.0 * j) + 1.0    # braked, not flown on
    stop = v * (v / (2.0 * a) + 0.6)                        # the braking stop point's distance (PX4's navigator)
    assert abs(north[-1] - (north[k] + stop)) < 0.5         # and held there (the leg runs north)
