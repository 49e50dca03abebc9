"""A flood of GCS traffic in real time: no missed samples, setpoint latency within one loop period."""
import json
import math
import socket
import subprocess
import sys
import multiprocessing as mp
import time

import pytest

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from conftest import ROOT, SCENARIOS
from fc_firmware.mavlink.gcs_links import BUDGET as GCS_BUDGET
from gcs_fixtures import free_port, wait_for

RATE = int(__import__("os").environ.get("FLOOD_RATE", "10000"))   # messages per second
FLOOD_S = 9.0


def flood(port, stop, count):
    """RATE msgs/s of mixed valid traffic (requests, heartbeats, telemetry-like) for FLOOD_S at most.

    Runs in its own process, so the measuring test is not delayed by sharing the GIL with it."""
    mav = M.MAVLink(None, 200, 190)
    frames = [M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav),
              M.MAVLink_param_request_read_message(1, 1, b"ATT_POLE", -1).pack(mav),
              M.MAVLink_mission_request_list_message(1, 1, 0).pack(mav),
              M.MAVLink_named_value_float_message(0, b"NOISE", 1.0).pack(mav)]
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0 = time.monotonic()
    n = 0
    while not stop.is_set() and time.monotonic() - t0 < FLOOD_S:
        s.sendto(frames[n % len(frames)], ("127.0.0.1", port))
        n += 1
        ahead = n / RATE - (time.monotonic() - t0)
        if ahead > 0.001:
            time.sleep(ahead)
    s.close()
    count.value = n


@pytest.mark.realtime
def test_flood_in_real_time_misses_no_sample_and_keeps_setpoint_latency(tmp_path):
    plant_stats, fc_stats = tmp_path / "p.json", tmp_path / "f.json"
    gcs, api, fw_gcs, fw_api = (free_port() for _ in range(4))
    run = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "run", str(SCENARIOS / "default.toml"), "--realtime",
                            "--duration", "16", "--gcs", "--gcs-remote-port", str(gcs), "--api-remote-port", str(api),
                            "--gcs-port", str(fw_gcs), "--api-port", str(fw_api), "--log", str(tmp_path / "f.tlog"),
                            "--plant-stats", str(plant_stats), "--fc-stats", str(fc_stats), "--progress-s", "1e9",
                            "--param", "REF_MODE=0"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           text=True)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}", source_system=255, dialect="common")
    try:
        wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout=30)
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE_TARGET,
                                   10_000, 0, 0, 0, 0, 0)
        stop, count = mp.Event(), mp.Value("l", 0)
        th = mp.Process(target=flood, args=(fw_gcs, stop, count))
        th.start()
        time.sleep(0.5)
        latencies = []
        rng = __import__("random").Random(7)
        for k in range(60):                    # OFFBOARD is not needed to see the reference: STABILIZED uses sticks
            roll = 2.0 + (k % 2) * 3.0
            t0 = time.monotonic()
            conn.mav.manual_control_send(1, 0, int(roll / 25.0 * 1000), 500, 0, 0)
            wait_for(conn, "ATTITUDE_TARGET", lambda m: abs(math.degrees(
                math.atan2(2 * (m.q[0] * m.q[1] + m.q[2] * m.q[3]), 1 - 2 * (m.q[1] ** 2 + m.q[2] ** 2))) - roll) < 0.05,
                timeout=2)
            latencies.append(time.monotonic() - t0)
            time.sleep(0.1 + rng.uniform(0.0, 0.01))     # a random phase within the 10 ms loop period
        stop.set()
        th.join()
        assert count.value >= 0.9 * RATE * (0.5 + 60 * 0.1)     # the flood really ran at ~10 k/s meanwhile
    finally:
        conn.close()
        run.wait(timeout=60)
    fc = json.loads(fc_stats.read_text())
    assert fc["missed_samples"] == 0
    latencies.sort()
    print(f"flood {count.value} msgs; setpoint latency ms: p50 {1e3 * latencies[len(latencies) // 2]:.2f} "
          f"p90 {1e3 * latencies[int(0.9 * len(latencies))]:.2f} max {1e3 * latencies[-1]:.2f}; fc stats {fc}")
    # every datagram of the flood was read in the poll it arrived for, none waited for a later one --
    # unless the loop itself was stalled (by the host) longer than the per-poll budget lasts at this rate
    assert fc["gcs_datagrams"] >= count.value, fc
    budget_s = GCS_BUDGET / RATE
    assert fc["gcs_backlogged_polls"] == 0 or fc["period_error_us_max"] * 1e-6 > budget_s, fc
    # applied at the next iteration, so within one loop period -- the period this loop actually ran
    # at, T plus its worst tick jitter in this run (the firmware's own statistic; the jitter itself is
    # bounded by bench/realtime.py): timed by the firmware from reading each setpoint to sending the
    # plant the answer computed with it. End to end (the test's own clock, which adds transport both
    # ways and this process's scheduling under the flood): about T/2 + 1 ms on average; a setpoint
    # held for one extra iteration would put the median at 1.5 T, so the median must stay below T.
    period_s = 0.01
    jitter_s = fc["period_error_us_max"] * 1e-6
    assert fc["setpoints_timed"] >= 60, fc
    assert fc["setpoint_latency_us_max"] * 1e-6 <= period_s + jitter_s, (fc["setpoint_latency_us_max"], jitter_s)
    assert latencies[len(latencies) // 2] < period_s, latencies
