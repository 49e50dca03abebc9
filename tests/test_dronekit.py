"""DroneKit (``dronekit2`` 3.0.0, the maintained fork of DroneKit-Python; in the test extra) against
a fresh ``quadsitl up`` vehicle: connect with wait_ready=True, the attributes, a parameter set,
arming, PX4 modes through VehicleMode, an offboard position target, land and disarm."""
import math
import time

import pytest

from conftest import SCENARIOS
from gcs_fixtures import start_vehicle

dronekit = pytest.importorskip("dronekit")
from pymavlink import mavutil  # noqa: E402

#: a client session on a 1x vehicle (``quadsitl up``, lockstep paced at real time) that mostly waits:
#: it runs beside the lockstep part (tests/run_suite.py)
pytestmark = pytest.mark.waits

M = mavutil.mavlink
POSITION_ONLY = 0b110111111000          # SET_POSITION_TARGET_LOCAL_NED: x, y, z used


def until(pred, timeout_s: float, what: str, tick=None):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if tick is not None:
            tick()
        if pred():
            return
        time.sleep(0.1)
    raise AssertionError(f"DroneKit never saw {what} within {timeout_s:g} s")


@pytest.fixture
def vehicle(tmp_path):
    v = start_vehicle(SCENARIOS / "hover.toml", tmp_path)
    yield v
    v.stop()


def test_dronekit_connects_arms_flies_px4_modes_offboard_and_lands(vehicle):
    dk = dronekit.connect(vehicle.gcs_url, wait_ready=True, timeout=90, heartbeat_timeout=60)
    try:
        # the attributes
        assert dk.mode.name == "STABILIZED" and not dk.armed
        where = dk.location.global_frame
        assert where.lat == pytest.approx(47.397742, abs=1e-3) and where.lon == pytest.approx(8.545594, abs=1e-3)
        assert dk.gps_0.fix_type >= 3 and all(map(math.isfinite, (dk.attitude.roll, dk.attitude.pitch)))
        assert dk.battery.voltage > 10.0
        # a parameter set, read back
        dk.parameters["MIS_TAKEOFF_ALT"] = 4.0
        until(lambda: dk.parameters["MIS_TAKEOFF_ALT"] == pytest.approx(4.0), 10, "MIS_TAKEOFF_ALT 4")
        # arming (once the onboard estimate has a position) and PX4 modes through VehicleMode
        def arm():
            if not dk.armed:
                dk.armed = True
        until(lambda: dk.armed, 60, "armed", tick=arm)
        dk.mode = dronekit.VehicleMode("TAKEOFF")
        until(lambda: dk.mode.name == "LOITER", 30, "HOLD (LOITER) after the take-off")
        assert dk.location.global_relative_frame.alt == pytest.approx(4.0, abs=0.6)
        # an offboard position target: streamed first, then OFFBOARD (PX4's rule)
        target = dk.message_factory.set_position_target_local_ned_encode(
            0, 0, 0, M.MAV_FRAME_LOCAL_NED, POSITION_ONLY, 6.0, 0.0, -4.0, 0, 0, 0, 0, 0, 0, 0, 0)

        def stream():
            dk.send_mavlink(target)
        for _ in range(10):
            stream()
            time.sleep(0.1)
        dk.mode = dronekit.VehicleMode("OFFBOARD")
        until(lambda: dk.mode.name == "OFFBOARD", 10, "OFFBOARD", tick=stream)
        until(lambda: abs(dk.location.local_frame.north - 6.0) < 0.5, 30, "the offboard target 6 m north",
              tick=stream)
        # land and disarm
        dk.mode = dronekit.VehicleMode("LAND")
        until(lambda: dk.mode.name == "LAND", 10, "LAND")
        until(lambda: not dk.armed, 60, "disarmed after landing")
        assert dk.location.global_relative_frame.alt == pytest.approx(0.0, abs=0.5)
    finally:
        dk.close()
