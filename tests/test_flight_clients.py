"""Stock clients fly the vehicle through its flight phases over the real GCS links, in real time.

MAVSDK-Python (the flows of its example scripts: takeoff_and_land, offboard_velocity_ned,
offboard_position_ned, goto) in tests/mavsdk_flight.py, run in a private network namespace;
pymavlink for PX4's refusals (result codes, STATUSTEXTs, SYS_STATUS counters). Each test starts
its own `quadsitl up --realtime` on free loopback ports with a low take-off altitude, so flights
stay short.
"""
import math
import time

import pytest

from conftest import SCENARIOS
from gcs_fixtures import command_ack, gcs_connection, run_mavsdk_flow, start_vehicle, wait_for, wait_ready, wait_text
from pymavlink.dialects.v20 import common as M

TAKEOFF_ALT_M = 1.5
HOLD = 4 << 16 | 3 << 24                   # PX4 custom_mode of AUTO.LOITER
FORCE_DISARM = 21196


@pytest.mark.realtime
@pytest.mark.waits
@pytest.mark.parametrize("engine", ["two-process", "inprocess"])
def test_mavsdk_takes_off_flies_offboard_velocity_and_position_goes_to_and_lands(engine):
    """The same MAVSDK session against a vehicle of `quadsitl up --realtime`, and of `up --inprocess`."""
    r = run_mavsdk_flow("flight" + (" --inprocess" if engine == "inprocess" else ""), timeout=150)
    assert r["health_s"] < 10.0                              # global position, home, armable
    assert r["home"][0] == pytest.approx(47.397742) and r["home"][2] == pytest.approx(488.0, abs=0.5)
    assert r["in_air_after_arming"] is False                 # arming idles on the ground
    assert r["takeoff_alt_m"] == pytest.approx(2.0, abs=0.3)  # MIS_TAKEOFF_ALT (FLIGHT_PARAMS)
    assert r["landed_state_flying"] == "IN_AIR"
    assert r["mode_offboard"] == "OFFBOARD"
    assert r["velocity_leg_north_m"] == pytest.approx(1.5 * 3.0, abs=1.6)   # 3 s at 1.5 m/s (with the start)
    assert r["velocity_leg_speed_m_s"] == pytest.approx(1.5, abs=0.25)
    assert r["position_leg_error_m"] < 0.6
    assert r["mode_after_offboard_stop"] == "HOLD"
    assert r["goto_error_m"] < 0.5 and r["goto_mode"] == "HOLD"
    assert r["in_air_after_landing"] is False and r["disarmed"]


def accepted(conn, cmd, *params):
    """True when ``cmd`` is ACCEPTED; a refusal fails with the vehicle's STATUSTEXT saying why."""
    result = command_ack(conn, cmd, *params)
    if result != M.MAV_RESULT_ACCEPTED:
        raise AssertionError(f"command {cmd} refused ({result}): {wait_text(conn, timeout=2.0)!r}")
    return True


def sys_status(conn):
    return wait_for(conn, "SYS_STATUS", timeout=3.0)


def bad_setpoint(conn, **fields):
    """SET_POSITION_TARGET_LOCAL_NED (LOCAL_NED, velocity only) with ``fields`` overriding."""
    f = dict(x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0)
    f.update(fields)
    conn.mav.set_position_target_local_ned_send(0, conn.target_system, conn.target_component, M.MAV_FRAME_LOCAL_NED,
                                                0b0000_1101_1100_0111, f["x"], f["y"], f["z"], f["vx"], f["vy"],
                                                f["vz"], 0, 0, 0, 0, 0)


@pytest.mark.realtime
@pytest.mark.waits
def test_pymavlink_refusals_take_off_disarmed_disarm_in_air_bad_setpoints_and_forced_disarm(tmp_path):
    v = start_vehicle(SCENARIOS / "hover.toml", tmp_path, "--realtime", "--param", f"MIS_TAKEOFF_ALT={TAKEOFF_ALT_M:g}")
    conn = None
    try:
        conn = gcs_connection(v)
        wait_ready(conn)                 # as an operator waits for "Ready To Fly"
        # take-off while disarmed: PX4 answers TEMPORARILY_REJECTED and says why
        assert command_ack(conn, M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == M.MAV_RESULT_TEMPORARILY_REJECTED
        assert "disarmed" in wait_text(conn, lambda t: "TAKEOFF" in t)
        assert accepted(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert accepted(conn, M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)
        wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == HOLD, timeout=15.0)
        alt = wait_for(conn, "GLOBAL_POSITION_INT").relative_alt / 1000.0
        assert alt == pytest.approx(TAKEOFF_ALT_M, abs=0.3)
        # disarm in the air: DENIED, still armed
        assert command_ack(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == M.MAV_RESULT_DENIED
        assert "in the air" in wait_text(conn, lambda t: t.startswith("disarm"))
        assert wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1).base_mode & 128
        # bad offboard setpoints: a STATUSTEXT each, counted in errors_count3, no effect
        before = sys_status(conn).errors_count3
        here = wait_for(conn, "LOCAL_POSITION_NED")
        bad_setpoint(conn, vx=math.nan)
        assert "not finite" in wait_text(conn, lambda t: t.startswith("position target"))
        bad_setpoint(conn, vx=50.0)
        assert "MPC_XY_VEL_MAX" in wait_text(conn, lambda t: t.startswith("position target"))
        assert sys_status(conn).errors_count3 - before == 2
        # the rejected stream is no proof of life: OFFBOARD is refused, the vehicle holds where it was
        assert command_ack(conn, M.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0) == M.MAV_RESULT_TEMPORARILY_REJECTED
        time.sleep(1.0)
        now = wait_for(conn, "LOCAL_POSITION_NED")
        # within the hold's own wander on the GPS-aided estimate early in the flight (up to ~0.5 m in
        # this scenario's first seconds, its turn-on biases still being learnt), far from the metres a
        # setpoint of MPC_XY_VEL_MAX or more would have flown in that second
        assert math.dist((now.x, now.y, now.z), (here.x, here.y, here.z)) < 1.0
        assert wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1).custom_mode == HOLD
        # forced disarm in the air (PX4's magic number): ACCEPTED, disarmed at once
        assert command_ack(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_DISARM) == M.MAV_RESULT_ACCEPTED
        assert not wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1).base_mode & 128
    finally:
        if conn is not None:
            conn.close()
        v.stop()
