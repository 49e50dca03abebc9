"""Ground-station interface end to end: pymavlink and the quadsitl CLI against a running SITL."""
import math
import struct
import subprocess
import sys
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as M

from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.commander.commander import MODE_HOLD, MODE_OFFBOARD, MODE_STABILIZED, px4_custom_mode
from fc_firmware.mavlink.commands import CMD_APPLY_INERTIA
from simlink.rotation import euler_to_quat

from conftest import ROOT, SCENARIOS
from gcs_fixtures import command_ack, drain, gcs_connection, start_vehicle, wait_for, wait_text


@pytest.fixture
def vehicle(tmp_path):
    """A vehicle of its own for each test (no state leaks between tests): armed from the start,
    hovering in free space, lockstep paced at real time."""
    d = tmp_path
    scen = d / "gcs.toml"
    scen.write_text('[scenario]\nduration_s = 1e6\n[firmware.params]\nVEH_ARM_START = 1\n')
    v = start_vehicle(scen, d)
    yield v
    v.stop()


@pytest.fixture
def conn(vehicle):
    c = gcs_connection(vehicle)
    yield c
    c.close()


def cli(vehicle, *args, timeout=60):
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", *args, "--url", vehicle.gcs_url],
                          capture_output=True, text=True, cwd=ROOT, timeout=timeout)


@pytest.mark.waits
def test_heartbeat_says_px4_quadrotor_armed_stabilized(conn):
    hb = wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1)
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == MODE_STABILIZED << 16


@pytest.mark.waits
def test_parameter_list_has_every_index_once(conn):
    conn.mav.param_request_list_send(conn.target_system, 1)
    table = make_param_table()
    seen = {}
    deadline = time.monotonic() + 10
    while len(seen) < len(table) and time.monotonic() < deadline:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if m is not None:
            assert m.param_count == len(table)
            seen[m.param_index] = m.param_id
    assert sorted(seen) == list(range(len(table)))
    assert [seen[i] for i in range(len(table))] == [p.name for p in table]
    conn.mav.param_request_read_send(conn.target_system, 1, b"", 3)         # by index
    m = wait_for(conn, "PARAM_VALUE", lambda m: m.param_index == 3)
    assert m.param_id == table.name_at(3)


@pytest.mark.waits
def test_params_round_trip_with_the_cli(vehicle):
    assert cli(vehicle, "params", "get", "ATT_POLE").stdout.strip() == "ATT_POLE = 0.9"
    res = cli(vehicle, "params", "set", "SUP_ERR_DEG", "12.5")
    assert res.returncode == 0 and "SUP_ERR_DEG = 12.5" in res.stdout
    assert cli(vehicle, "params", "get", "SUP_ERR_DEG").stdout.strip() == "SUP_ERR_DEG = 12.5"
    res = cli(vehicle, "params", "set", "REF_AXES", "2")                   # integer, bytewise encoded
    assert res.returncode == 0 and "REF_AXES = 2" in res.stdout
    cli(vehicle, "params", "set", "REF_AXES", "3")
    listing = cli(vehicle, "params", "list").stdout.splitlines()
    assert len(listing) == len(make_param_table())


@pytest.mark.waits
def test_param_set_out_of_range_is_rejected_with_old_value_and_reason(vehicle):
    res = cli(vehicle, "params", "set", "ATT_POLE", "1.5")
    assert res.returncode == 1
    assert "outside allowed range" in res.stdout and "ATT_POLE = 0.9" in res.stdout


@pytest.mark.waits
def test_param_set_with_wrong_type_is_rejected(conn):
    raw = struct.unpack("<f", struct.pack("<i", 1))[0]
    conn.mav.param_set_send(conn.target_system, 1, b"ATT_POLE", raw, M.MAV_PARAM_TYPE_INT32)
    assert "wrong type" in wait_text(conn, lambda text: "ATT_POLE" in text)
    m = wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "ATT_POLE")
    assert m.param_value == pytest.approx(0.9)


@pytest.mark.waits
def test_every_command_gets_an_ack(conn):
    assert command_ack(conn, M.MAV_CMD_DO_SET_SERVO, 1, 1500) == M.MAV_RESULT_UNSUPPORTED
    assert command_ack(conn, 42424) == M.MAV_RESULT_UNSUPPORTED
    assert command_ack(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, math.nan) == M.MAV_RESULT_DENIED
    assert command_ack(conn, M.MAV_CMD_DO_SET_MODE, 1, 5) == M.MAV_RESULT_UNSUPPORTED        # ACRO
    assert command_ack(conn, M.MAV_CMD_DO_SET_MODE, 1, 4, 7) == M.MAV_RESULT_UNSUPPORTED     # AUTO.FOLLOW_TARGET
    assert command_ack(conn, M.MAV_CMD_DO_SET_MODE, 1, 4, 4) == M.MAV_RESULT_TEMPORARILY_REJECTED  # AUTO.MISSION: none stored
    conn.mav.command_long_send(conn.target_system, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                               M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    av = wait_for(conn, "AUTOPILOT_VERSION")
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert command_ack(conn, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == M.MAV_RESULT_ACCEPTED
    assert command_ack(conn, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
    wait_for(conn, "HOME_POSITION")
    conn.mav.mission_request_list_send(conn.target_system, 1, 0)
    assert wait_for(conn, "MISSION_COUNT").count == 0


@pytest.mark.realtime
def test_set_message_interval_changes_the_rate(conn):
    """The rate on the wall clock (bounds); the schedule itself is tested on synthetic time in
    test_gcs_protocol.py."""
    assert command_ack(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20_000) == M.MAV_RESULT_ACCEPTED
    wait_for(conn, "ATTITUDE")
    t0, n = time.monotonic(), 0
    while time.monotonic() - t0 < 2.0:
        if conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.2):
            n += 1
    assert 60 <= n <= 120                    # 50 Hz for 2 s (real-time paced; bounds, not exact)
    assert command_ack(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0) == M.MAV_RESULT_ACCEPTED


@pytest.mark.waits
def test_telemetry_streams_and_inertia_estimates(conn):
    for kind in ("SYS_STATUS", "ATTITUDE", "ATTITUDE_QUATERNION", "ATTITUDE_TARGET", "LOCAL_POSITION_NED",
                 "ACTUATOR_OUTPUT_STATUS"):
        wait_for(conn, kind)
    names = set()
    deadline = time.monotonic() + 5
    while names != {"EST_JX", "EST_JY", "EST_CONV", "EST_MODE"} and time.monotonic() < deadline:
        m = conn.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.5)
        if m is not None:
            names.add(m.name)
    assert names == {"EST_JX", "EST_JY", "EST_CONV", "EST_MODE"}
    s = wait_for(conn, "SYS_STATUS")
    assert s.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION


def _roll_deg(conn):
    return math.degrees(wait_for(conn, "ATTITUDE").roll)


class Streamer:
    """SET_ATTITUDE_TARGET at 20 Hz from a thread, on its own connection (as an offboard API would)."""

    def __init__(self, vehicle, roll_deg):
        from pymavlink import mavutil
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle.fw_gcs_port}", source_system=254,
                                               dialect="common")
        self.q = list(euler_to_quat(math.radians(roll_deg), 0.0, 0.0))
        self.running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while self.running:
            self.conn.mav.set_attitude_target_send(0, 1, 1, 0b011, self.q, 0, 0, 0, 0.5)
            time.sleep(0.05)

    def stop(self):
        self.running = False
        self.thread.join()
        self.conn.close()


def settled(conn, speed_m_s: float = 0.05, for_s: float = 1.0, timeout: float = 15.0):
    """The LOCAL_POSITION_NED after the horizontal speed has stayed below ``speed_m_s`` for ``for_s`` of
    the vehicle's time: still, not passing through zero speed at the end of the braking (still tilted)."""
    since = None

    def still(m):
        nonlocal since
        if math.hypot(m.vx, m.vy) >= speed_m_s:
            since = None
            return False
        since = m.time_boot_ms if since is None else since
        return m.time_boot_ms - since >= for_s * 1e3
    return wait_for(conn, "LOCAL_POSITION_NED", still, timeout=timeout)


@pytest.mark.realtime
def test_setpoint_is_followed_then_loss_triggers_hold(vehicle, conn):
    """OFFBOARD attitude at 10 deg roll; the stream stops: after SP_LOSS_T the vehicle switches to
    HOLD (PX4's AUTO.LOITER), brakes from the speed the roll built up to its braking stop point and holds still, level.
    Realtime: it waits wall-clock seconds for the settling and the loss (the rule itself is tested
    on synthetic time in test_commander.py and test_gcs_protocol.py)."""
    s = Streamer(vehicle, 10.0)
    try:
        time.sleep(0.5)
        assert command_ack(conn, M.MAV_CMD_DO_SET_MODE, 1, MODE_OFFBOARD) == M.MAV_RESULT_ACCEPTED
        hb = wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == MODE_OFFBOARD << 16,
                      timeout=3)
        assert hb.base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED
        time.sleep(1.0)                                   # settling time ~0.6 s at poles 0.9
        drain(conn)
        assert _roll_deg(conn) == pytest.approx(10.0, abs=0.5)
    finally:
        s.stop()
    text = wait_text(conn, lambda t: "setpoint stream lost" in t, timeout=4)   # SP_LOSS_T 1 s
    assert "failsafe HOLD" in text
    hb = wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1)
    assert hb.custom_mode == px4_custom_mode(MODE_HOLD) == (4 << 16 | 3 << 24)      # PX4 AUTO.LOITER
    settled(conn, timeout=15)
    drain(conn)
    assert abs(_roll_deg(conn)) < 0.5
    assert command_ack(conn, M.MAV_CMD_DO_SET_MODE, 1, MODE_STABILIZED) == M.MAV_RESULT_ACCEPTED


@pytest.mark.waits
def test_offboard_without_setpoints_is_refused(conn):
    assert command_ack(conn, M.MAV_CMD_DO_SET_MODE, 1, MODE_OFFBOARD) == M.MAV_RESULT_TEMPORARILY_REJECTED


@pytest.mark.parametrize("q,thrust,why", [
    ((math.nan, 0, 0, 0), 0.5, "not finite"),
    ((0.5, 0.0, 0.0, 0.0), 0.5, "norm"),
    ((0.0, 0.0, 0.0, 0.0), 0.5, "norm"),
    (euler_to_quat(math.radians(60), 0, 0), 0.5, "SP_TILT_MAX"),
    ((1.0, 0.0, 0.0, 0.0), 1.7, "thrust"),
    ((1.0, 0.0, 0.0, 0.0), math.inf, "thrust"),
])
@pytest.mark.waits
def test_bad_setpoints_are_rejected_without_effect(conn, q, thrust, why):
    before = wait_for(conn, "SYS_STATUS").errors_count3            # rejected setpoints
    conn.mav.set_attitude_target_send(0, conn.target_system, 1, 0b011, list(q), 0, 0, 0, thrust)
    assert why in wait_text(conn, lambda text: "setpoint" in text)
    assert wait_for(conn, "SYS_STATUS", lambda m: m.errors_count3 > before).errors_count3 == before + 1
    assert abs(_roll_deg(conn)) < 1.0


@pytest.mark.waits
def test_apply_inertia_command_and_cli(vehicle, conn):
    assert command_ack(conn, CMD_APPLY_INERTIA) == M.MAV_RESULT_ACCEPTED
    res = cli(vehicle, "apply-inertia")
    assert res.returncode == 0 and "ATT_J_X =" in res.stdout


def test_cli_fails_clearly_without_a_vehicle():
    from gcs_fixtures import free_port
    res = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "params", "list", "--url",
                          f"udpin:127.0.0.1:{free_port()}", "--timeout", "1.5"], capture_output=True, text=True,
                         cwd=ROOT, timeout=60)
    assert res.returncode == 1 and "no vehicle heartbeat" in res.stderr


def test_inertia_step_moves_est_jx(tmp_path):
    scen = tmp_path / "step.toml"
    scen.write_text('[scenario]\nduration_s = 1e6\n[[events]]\nt_s = 4.0\ntype = "inertia"\njx_kg_m2 = 0.03\n'
                    '[firmware.params]\nVEH_ARM_START = 1\nREF_MODE = 2\n')
    v = start_vehicle(scen, tmp_path, "--speed", "2")
    try:
        conn = gcs_connection(v)
        before = wait_for(conn, "NAMED_VALUE_FLOAT", lambda m: m.name == "EST_JX" and m.time_boot_ms > 3000,
                          timeout=20).value
        after = wait_for(conn, "NAMED_VALUE_FLOAT", lambda m: m.name == "EST_JX" and m.time_boot_ms > 8000,
                         timeout=20).value
        conn.close()
    finally:
        v.stop()
    assert before == pytest.approx(0.01, rel=0.05)
    assert after == pytest.approx(0.03, rel=0.05)


@pytest.mark.waits
def test_manual_control_sticks_fly_in_stabilized(conn):
    assert command_ack(conn, M.MAV_CMD_DO_SET_MODE, 1, MODE_STABILIZED) == M.MAV_RESULT_ACCEPTED
    end = time.monotonic() + 2.0
    while time.monotonic() < end:                       # y = 400: roll 0.4 x SP_MAN_TILT = 10 deg
        conn.mav.manual_control_send(conn.target_system, 0, 400, 500, 0, 0)
        time.sleep(0.05)
    drain(conn)
    assert _roll_deg(conn) == pytest.approx(10.0, abs=0.5)
    conn.mav.manual_control_send(conn.target_system, 0, 400, 1200, 0, 0)     # z out of range
    assert "z = 1200" in wait_text(conn, lambda t: "manual control" in t)
    text = wait_text(conn, lambda t: "manual control lost" in t, timeout=4)
    assert "level" in text
    time.sleep(1.5)
    drain(conn)
    assert abs(_roll_deg(conn)) < 0.5


@pytest.mark.waits
def test_cli_arm_takeoff_setpoint_watch_and_land(tmp_path):
    """On the ground: arming idles (no climb); a take-off climbs to MIS_TAKEOFF_ALT; the setpoint
    CLI flies 10 deg roll in OFFBOARD; disarm in the air is refused; a landing disarms by itself."""
    v = start_vehicle(SCENARIOS / "hover.toml", tmp_path)
    try:
        res = cli(v, "arm")
        assert res.returncode == 0 and "MAV_RESULT_ACCEPTED" in res.stdout
        conn = gcs_connection(v)
        time.sleep(1.0)
        assert wait_for(conn, "LOCAL_POSITION_NED").z > -0.05                   # idling on the ground
        assert command_ack(conn, M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == M.MAV_RESULT_ACCEPTED   # NaN: MIS_TAKEOFF_ALT
        up = wait_for(conn, "LOCAL_POSITION_NED", lambda m: m.z < -2.3, timeout=10)
        assert up.z > -2.5 - 0.3
        res = cli(v, "setpoint", "--roll", "10", "--for", "3")
        assert res.returncode == 0, res.stderr
        rolls = [float(ln.split()[1]) for ln in res.stdout.splitlines() if ln.startswith("roll")]
        assert rolls and rolls[-1] == pytest.approx(10.0, abs=0.5)
        assert "offboard: MAV_RESULT_ACCEPTED" in res.stdout
        res = cli(v, "watch", "--for", "2", "--period", "0.5")
        assert res.returncode == 0 and "Jx_hat" in res.stdout
        res = cli(v, "disarm")
        assert res.returncode == 1 and "MAV_RESULT_DENIED" in res.stdout
        assert command_ack(conn, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
        wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1
                 and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=25)
        conn.close()
    finally:
        v.stop()


@pytest.mark.waits
def test_cli_excite_starts_and_stops_the_square_wave(vehicle):
    res = cli(vehicle, "excite", "start")
    assert res.returncode == 0 and "MAV_RESULT_ACCEPTED" in res.stdout
    assert cli(vehicle, "params", "get", "REF_MODE").stdout.strip() == "REF_MODE = 2"
    res = cli(vehicle, "excite", "stop")
    assert res.returncode == 0
    assert cli(vehicle, "params", "get", "REF_MODE").stdout.strip() == "REF_MODE = 0"
