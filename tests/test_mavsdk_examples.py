"""MAVSDK-Python's own examples, unmodified (vendored in tests/clients/ with their BSD-3 licence),
against a fresh `quadsitl up --realtime` vehicle each, as a user runs them; judged from the
vehicle's onboard log. Each runs in a private network namespace (tests/mavsdk_example.py): the
examples' ports are fixed."""
import math

import numpy as np
import pytest

from conftest import SCENARIOS, assert_safe
from fc_firmware.commander.modes import MODE_FOLLOW, MODE_ORBIT
from fc_firmware.parameters.param_table import make_param_table
from gcs_fixtures import run_private
from gcs_tools.logread import read_log
from simlink.geo import PX4_SITL_HOME, GeoPoint, to_local

P = make_param_table()

# do_orbit.py's orbit: centre, radius 10 m, 2 m/s, at home + 10 m (it takes the altitude from telemetry)
ORBIT_CENTRE = GeoPoint(47.398036222362471, 8.5450146439425509, PX4_SITL_HOME.alt_m + 10.0)
ORBIT_RADIUS_M, ORBIT_SPEED_M_S = 10.0, 2.0


def run_example(name: str, tmp_path, timeout_s: float, exits: bool = True):
    """``exits``: the example ends by itself (exit 0); else it prints until stopped at the timeout."""
    r = run_private(f"tests/mavsdk_example.py {name} {tmp_path} {timeout_s:g}", timeout=timeout_s + 60)
    assert r["exit"] == (0 if exits else None), r
    d = read_log(str(tmp_path / "vehicle1.tlog"))
    assert_safe(SCENARIOS / "hover.toml", d)          # the flight-safety monitor finds nothing
    return r, d, np.asarray(d.t), np.asarray(d["north_m"]), np.asarray(d["east_m"])


@pytest.mark.realtime
@pytest.mark.waits
def test_do_orbit_example_circles_its_centre_at_10_m(tmp_path):
    r, d, t, n, e = run_example("do_orbit", tmp_path, 150)
    assert "--- Landing" in r["stdout"]
    cn, ce, cd = to_local(PX4_SITL_HOME, ORBIT_CENTRE)
    mode = np.asarray(d["nav_state"])
    orbiting = mode == MODE_ORBIT
    assert orbiting.sum() * 0.01 > 55.0                 # the example's 60 s (100 Hz log)
    radius = np.hypot(n - cn, e - ce)
    start = np.argmax(orbiting)
    on = np.argmax(orbiting & (np.abs(radius - ORBIT_RADIUS_M) <= 1.5))
    approach_s = math.hypot(n[start] - cn, e[start] - ce) - ORBIT_RADIUS_M
    assert t[on] - t[start] < approach_s / 5.0 + 8.0    # straight there at MPC_XY_CRUISE (5 m/s), with the climb
    orbit = orbiting & (np.arange(len(t)) >= on)
    within = np.abs(radius[orbit] - ORBIT_RADIUS_M) <= 1.5
    assert within.mean() >= 0.9, (within.mean(), radius[orbit].min(), radius[orbit].max())
    true_radius = np.hypot(np.asarray(d["north_true_m"])[orbit] - cn, np.asarray(d["east_true_m"])[orbit] - ce)
    assert (np.abs(true_radius - ORBIT_RADIUS_M) <= 1.5).mean() >= 0.9     # the plant's truth too
    turned = np.unwrap(np.arctan2(e[orbit] - ce, n[orbit] - cn))
    assert turned[-1] - turned[0] > 2 * math.pi          # at least one whole turn, clockwise seen from above
    # at the commanded speed, as the controller sees it (the onboard estimate it flies on)
    speed = np.hypot(np.asarray(d["vn_m_s"])[orbit], np.asarray(d["ve_m_s"])[orbit])
    assert np.median(speed) == pytest.approx(ORBIT_SPEED_M_S, rel=0.1)
    height = -np.asarray(d["z_m"])[orbit]
    assert np.median(np.abs(height - 10.0)) < 0.5 and np.all(np.abs(height - 10.0) < 3.0), (height.min(), height.max())


@pytest.mark.realtime
@pytest.mark.waits
def test_follow_me_example_exits_0_and_the_vehicle_follows(tmp_path):
    r, d, t, n, e = run_example("follow_me_example", tmp_path, 120)
    assert "-- Landing" in r["stdout"]
    following = np.asarray(d["nav_state"]) == MODE_FOLLOW
    assert following.any()
    fn, fe = n[following], e[following]
    moved = np.hypot(fn - fn[0], fe - fe[0])
    assert moved.max() >= 5.0, moved.max()
    first_target = to_local(PX4_SITL_HOME, GeoPoint(47.398039859999997, 8.5455725400000002, 480.0))
    assert math.hypot(fn[-1] - first_target[0], fe[-1] - first_target[1]) < math.hypot(
        fn[0] - first_target[0], fe[0] - first_target[1]) - 5.0   # towards the targets it was given


@pytest.mark.realtime
@pytest.mark.waits
def test_failure_injection_example_exits_0_and_the_gps_fails_in_the_flight(tmp_path):
    r, d, t, n, e = run_example("failure_injection", tmp_path, 240)
    out = "\n".join(r["stdout"])
    assert "-- Injecting GPS failure" in out and "-- Disabling failure injection" in out
    texts = [(ev.time_us, ev.text) for ev in d.statustexts]
    injected = next(tu for tu, text in texts if text == "failure injected: gps off")
    plant = next(tu for tu, text in texts if text == "plant event: gps fault lost (injected)")
    lost = next(tu for tu, text in texts if text.startswith("position estimate lost"))
    assert injected < plant <= injected + 20_000 < lost          # the next sample; the estimate lost later
    down = np.asarray(d["down_true_m"])
    assert down[(t >= injected / 1e6) & (t < lost / 1e6)].max() < -5.0   # flying on while dead-reckoning
    # then PX4's fallback for an auto mode without a position: Land, a descent, never a fall
    assert any(tu == lost and "failsafe AUTO.LAND" in text for tu, text in texts), texts[-20:]
    after = t >= lost / 1e6
    assert np.asarray(d["vd_true_m_s"])[after].max() <= P["MPC_Z_VEL_MAX_DN"] + 0.5
    assert down[after].min() > down[(t >= lost / 1e6 - 0.5) & (t < lost / 1e6)].min() - 1.0  # no climb


@pytest.mark.realtime
@pytest.mark.waits
def test_highres_imu_example_prints_imu_samples(tmp_path):
    r, d, t, n, e = run_example("highres_imu", tmp_path, 25, exits=False)     # it prints until stopped
    out = r["stdout"]
    assert sum("HIGHRES_IMU (105)" in line for line in out) >= 20, out[-50:]
    z = [float(line.split(":")[1]) for line in out if line.startswith("Z Acceleration (m/s^2):")]
    assert -10.5 < sum(z) / len(z) < -9.1                 # on the ground: the accelerometer reads -g
