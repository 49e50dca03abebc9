"""Flight phases in lockstep, measured from the onboard log: take-off, loiter, goto, offboard
velocity, RTL, landing and auto-disarm, with MIAC as the inner loop (the flight-phases issue's
figures). The flights are the shipped scenario ``flight`` and a noisy hover; the times come from
their schedules, the limits from the firmware's parameter table."""
import math
import tomllib

import numpy as np
import pytest

from fc_firmware.parameters.param_table import make_param_table
from gcs_tools.logread import read_log

from conftest import SCENARIOS

P = make_param_table()
ON_GROUND, IN_AIR, TAKEOFF, LANDING = 1, 2, 3, 4


def schedule(name: str) -> tuple[dict, list[dict]]:
    with open(SCENARIOS / f"{name}.toml", "rb") as f:
        sc = tomllib.load(f)
    return sc, sc["firmware"]["schedule"]


@pytest.fixture(scope="module")
def flight(flown):
    return read_log(flown("flight"))


def at(d, t_s: float) -> int:
    return min(int(np.searchsorted(d.t, t_s)), len(d.t) - 1)


def window(d, t0: float, t1: float) -> slice:
    return slice(at(d, t0), at(d, t1))


def command_time(name: str, command: str, nth: int = 0) -> float:
    return [e["t_s"] for e in schedule(name)[1] if e.get("command") == command][nth]


def test_takeoff_reaches_the_altitude_within_8_s_without_overshoot(flight):
    d = flight
    t0 = command_time("flight", "takeoff")
    h = -d["z_m"]
    target = P["MIS_TAKEOFF_ALT"]
    reached = np.nonzero((d.t >= t0) & (np.abs(h - target) <= 0.1))[0]
    assert reached.size and d.t[reached[0]] - t0 <= 8.0
    before_goto = window(d, t0, command_time("flight", "goto"))
    assert h[before_goto].max() - target <= 0.3
    states = d["landed_state"][window(d, 0.0, t0 + 8.0)]
    assert states[0] == ON_GROUND and TAKEOFF in states and states[-1] == IN_AIR


def test_goto_legs_arrive_within_the_acceptance_radius_and_never_tilt_beyond_the_limit(flight):
    d = flight
    legs = [e for e in schedule("flight")[1] if e.get("command") == "goto"]
    ends = [e["t_s"] for e in schedule("flight")[1] if e["t_s"] > legs[0]["t_s"]]
    for leg in legs:
        end = min(t for t in ends if t > leg["t_s"]) - 0.1
        k = at(d, end)
        n, e = leg["target_m"][:2]
        assert math.hypot(d["north_m"][k] - n, d["east_m"][k] - e) <= P["NAV_ACC_RAD"] / 10, leg
    tilt = np.degrees(np.maximum(np.abs(d["roll_rad"]), np.abs(d["pitch_rad"])))
    assert tilt.max() <= P["MPC_TILTMAX_AIR"]


def test_offboard_velocity_holds_1_m_s_within_0_1_m_s(flight):
    d = flight
    t0 = command_time("flight", "offboard_velocity")
    v_sp = next(e for e in schedule("flight")[1] if e.get("command") == "offboard_velocity")["velocity_m_s"]
    steady = window(d, t0 + 8.0, command_time("flight", "rtl") - 0.1)
    for col, v in (("vn_m_s", v_sp[0]), ("ve_m_s", v_sp[1])):
        assert np.abs(d[col][steady] - v).max() <= 0.1


def test_miac_stays_active_and_estimates_the_new_inertia_within_5_percent(flight):
    """The load change raises Jx, Jy to 0.015 kg m^2; the goto legs alone excite the estimator."""
    d = flight
    sc, _ = schedule("flight")
    new_j = sc["events"][0]["jx_kg_m2"]
    assert np.all(d["roll_mode"] == 1) and np.all(d["pitch_mode"] == 1) and not d["fallback"].any()
    k = at(d, command_time("flight", "offboard_velocity") - 0.1)            # the end of the goto legs
    assert d["roll_j_hat"][k] == pytest.approx(new_j, rel=0.05)
    assert d["pitch_j_hat"][k] == pytest.approx(new_j, rel=0.05)


def test_rtl_from_30_m_lands_disarmed_within_1_m_of_home(flight):
    d = flight
    k = at(d, command_time("flight", "rtl"))
    home = (d["home_north_m"][k], d["home_east_m"][k])
    assert math.hypot(d["north_m"][k] - home[0], d["east_m"][k] - home[1]) >= 30.0
    assert d["armed"][-1] == 0.0 and d["landed_state"][-1] == ON_GROUND
    assert math.hypot(d["north_m"][-1] - home[0], d["east_m"][-1] - home[1]) <= 1.0
    assert (-d["z_m"][k:]).max() >= P["RTL_RETURN_ALT"] - 0.5                # climbed first


def test_touchdown_is_gentle_and_disarm_follows_within_com_disarm_land_plus_1_s(flight):
    d = flight
    k0 = at(d, command_time("flight", "rtl"))
    descending = np.nonzero((d.t > d.t[k0]) & (d["landed_state"] == LANDING))[0]
    touch = descending[-1]                                                    # the last sample still landing
    assert d["vd_m_s"][touch - 5:touch + 1].max() <= 0.7
    disarmed = np.nonzero((d.t > d.t[touch]) & (d["armed"] == 0.0))[0]
    assert disarmed.size and d.t[disarmed[0]] - d.t[touch] <= P["COM_DISARM_LAND"] + 1.0
    assert any("landed: auto-disarm" in text for _, text in d.events)


def test_arming_on_the_ground_idles_without_climbing(flight):
    d = flight
    idle = window(d, command_time("flight", "arm") + 0.05, command_time("flight", "takeoff") - 0.01)
    assert np.all(d["armed"][idle] == 1.0) and np.abs(d["z_m"][idle]).max() < 0.01
    w_idle = P["MOT_IDLE"] * P["MOT_OMEGA_MAX"]
    assert np.allclose(d["omega1_rad_s"][idle], w_idle, rtol=1e-6)


ARM_AND_TAKE_OFF = ('[[firmware.schedule]]\nt_s = 0.5\ncommand = "arm"\n'
                    '[[firmware.schedule]]\nt_s = 1.0\ncommand = "takeoff"\n')


def fly(tmp_path_factory, name: str, scenario_text: str):
    """Fly ``scenario_text`` in lockstep (the in-process engine: the two-process log, byte for byte); its log."""
    from gcs_tools.engine import fly_inprocess

    d = tmp_path_factory.mktemp(name)
    scen, log = d / f"{name}.toml", d / f"{name}.tlog"
    scen.write_text(scenario_text)
    fly_inprocess(scen, str(log), progress_s=1e9)
    return read_log(log)


@pytest.fixture(scope="module")
def hover(tmp_path_factory):
    """The hover scenario (its truth-mode sensor noise) on the truth (EST_SOURCE 0: the position loop
    alone; on the onboard estimate see test_estimation_flight.py) with a take-off, then 60 s of
    AUTO.LOITER."""
    return fly(tmp_path_factory, "hover60", (SCENARIOS / "hover.toml").read_text().replace(
        "duration_s = 1e6", "duration_s = 75.0").replace("EST_SOURCE = 1", "EST_SOURCE = 0") + "\n" + ARM_AND_TAKE_OFF)


def test_loiter_60_s_drifts_less_than_0_1_m_with_sensor_noise(hover):
    d = hover
    hold = window(d, 15.0, 75.0)
    n, e, h = d["north_m"][hold], d["east_m"][hold], -d["z_m"][hold]
    n0, e0 = d["north_ref_m"][hold][0], d["east_ref_m"][hold][0]
    assert np.hypot(n - n0, e - e0).max() <= 0.1
    assert np.abs(h - P["MIS_TAKEOFF_ALT"] - (-d["home_down_m"][hold][0])).max() <= 0.1
    assert np.all(d["nav_state"][hold] == d["nav_state"][hold][0])          # HOLD throughout


@pytest.fixture(scope="module")
def low_battery(tmp_path_factory):
    """A flight on a nearly empty pack (7.1 % at take-off, BAT_CRIT_THR 7 %, BAT_EMERGEN_THR 5 %)."""
    return fly(tmp_path_factory, "battery", '[scenario]\nduration_s = 120.0\n[plant]\nground_z_m = 0.0\n'
               '[firmware.params]\nSIM_BAT_START = 0.071\nRTL_RETURN_ALT = 10.0\n' + ARM_AND_TAKE_OFF
               + '[[firmware.schedule]]\nt_s = 8.0\ncommand = "goto"\ntarget_m = [15.0, 0.0, -2.5]\n')


def test_low_battery_returns_at_critical_and_lands_at_emergency(low_battery):
    """COM_LOW_BAT_ACT 3 (the default): RTL at BAT_CRIT_THR, LAND at BAT_EMERGEN_THR; the pack
    drains from the rotors' power (hover ~45 W for the paper's quad: 3.7 A at 12 V)."""
    d = low_battery
    rem = d["battery_remaining"]
    assert np.all(np.diff(rem) <= 0.0) and rem[0] == pytest.approx(0.071, abs=1e-6)
    texts = [(t / 1e6, text) for t, text in d.events]
    crit = next(t for t, text in texts if text.startswith("battery critical"))
    k = at(d, crit + 0.02)
    assert rem[at(d, crit - 0.05)] >= P["BAT_CRIT_THR"] > rem[k]
    assert int(d["nav_state"][k]) == 4 | 5 << 8                                # AUTO.RTL
    hover = window(d, 5.0, 7.5)
    current = d["battery_a"][hover].mean()
    assert 3.0 < current < 4.5
    assert d["battery_v"][hover].mean() < d["battery_v"][0]                    # sags under load
    emergency = [t for t, text in texts if text.startswith("battery emergency")]
    landed = next(t for t, text in texts if text == "landed: auto-disarm")
    if emergency and emergency[0] < landed:
        assert int(d["nav_state"][at(d, emergency[0] + 0.02)]) == 4 | 6 << 8   # AUTO.LAND
    assert d["armed"][-1] == 0.0 and -d["z_m"][-1] < 0.05
