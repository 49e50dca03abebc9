"""A flood of GCS traffic in real time: no missed samples, setpoint latency within one loop period; a
hostile flood (20 000 PARAM_SET of unknown names and random COMMAND_LONG a second) does not starve the loop."""
import json
import math
import socket
import subprocess
import sys
import multiprocessing as mp
import time

import numpy as np
import pytest

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from conftest import ROOT, SCENARIOS
from fc_firmware.mavlink.commands import CMD_APPLY_INERTIA, CMD_EXCITE
from simlink.rotation import quat_to_euler
from gcs_fixtures import free_port, wait_for
from test_stalls import SCENARIO as HOVER_5M

RATE = int(__import__("os").environ.get("FLOOD_RATE", "10000"))   # messages per second
FLOOD_S = 9.0


def mixed_frames():
    """Mixed valid traffic: requests, heartbeats, telemetry-like."""
    mav = M.MAVLink(None, 200, 190)
    return [M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav),
            M.MAVLink_param_request_read_message(1, 1, b"ATT_POLE", -1).pack(mav),
            M.MAVLink_mission_request_list_message(1, 1, 0).pack(mav),
            M.MAVLink_named_value_float_message(0, b"NOISE", 1.0).pack(mav)]


def hostile_frames():
    """PARAM_SET of unknown names and COMMAND_LONG with random ids and parameters (none that arms,
    disarms or changes the mode, the target or the control law: the flight must stay what it is), seeded."""
    mav = M.MAVLink(None, 200, 190)
    rng = __import__("random").Random(3)
    keep_out = {M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_TAKEOFF,
                M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_DO_FLIGHTTERMINATION, M.MAV_CMD_MISSION_START,
                M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, M.MAV_CMD_NAV_LOITER_UNLIM,
                M.MAV_CMD_DO_PAUSE_CONTINUE, M.MAV_CMD_DO_ORBIT, M.MAV_CMD_DO_LAND_START,
                M.MAV_CMD_DO_SET_MISSION_CURRENT, CMD_APPLY_INERTIA, CMD_EXCITE}
    frames = []
    for k in range(512):
        if k % 2:
            frames.append(M.MAVLink_param_set_message(1, 1, f"NOPE_{k:05d}".encode(), rng.uniform(-1e3, 1e3),
                                                      M.MAV_PARAM_TYPE_REAL32).pack(mav))
        else:
            cmd = rng.choice([c for c in range(0, 600) if c not in keep_out])
            frames.append(M.MAVLink_command_long_message(1, 1, cmd, 0, *(rng.uniform(-1e4, 1e4) for _ in range(7)))
                          .pack(mav))
    return frames


def flood(port, stop, count, rate=RATE, duration_s=FLOOD_S, hostile=False):
    """``rate`` msgs/s for ``duration_s`` at most.

    Runs in its own process, so the measuring test is not delayed by sharing the GIL with it."""
    frames = hostile_frames() if hostile else mixed_frames()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0 = time.monotonic()
    n = 0
    while not stop.is_set() and time.monotonic() - t0 < duration_s:
        s.sendto(frames[n % len(frames)], ("127.0.0.1", port))
        n += 1
        ahead = n / rate - (time.monotonic() - t0)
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
        latencies, lags, computed = [], [], []
        rng = __import__("random").Random(7)

        def shows(roll_deg):
            def pred(m):                       # every ATTITUDE_TARGET read: how late this process read it
                lags.append(time.monotonic() - m.time_boot_ms * 1e-3)
                return abs(math.degrees(quat_to_euler(*m.q)[0]) - roll_deg) < 0.05
            return pred

        for k in range(60):                    # OFFBOARD is not needed to see the reference: STABILIZED uses sticks
            roll = 2.0 + (k % 2) * 3.0
            t0 = time.monotonic()
            conn.mav.manual_control_send(1, 0, int(roll / 25.0 * 1000), 500, 0, 0)
            m = wait_for(conn, "ATTITUDE_TARGET", shows(roll), timeout=2)
            latencies.append(time.monotonic() - t0)
            computed.append((t0, m.time_boot_ms * 1e-3))
            time.sleep(0.1 + rng.uniform(0.0, 0.01))       # a random phase within the 10 ms loop period
        stop.set()
        th.join()
        assert count.value >= 0.9 * RATE * (0.5 + 60 * 0.1)     # the flood really ran at ~10 k/s meanwhile
    finally:
        conn.close()
        run.wait(timeout=60)
    fc, plant = json.loads(fc_stats.read_text()), json.loads(plant_stats.read_text())
    # no sample missed that the plant sent in time: one the host kept the plant from sending for a whole
    # period arrives with the next, and the firmware answers the newer (stale_samples)
    assert fc["missed_samples"] <= plant["sent_a_period_late"], (fc, plant)
    latencies.sort()
    print(f"flood {count.value} msgs; setpoint latency ms: p50 {1e3 * latencies[len(latencies) // 2]:.2f} "
          f"p90 {1e3 * latencies[int(0.9 * len(latencies))]:.2f} max {1e3 * latencies[-1]:.2f}; fc stats {fc}")
    # every datagram of the flood was read (within the links' time budget, GCS_RX_BUDGET_US) or, the socket's
    # buffer full, dropped and counted by the kernel
    assert fc["gcs_datagrams"] + fc["gcs_kernel_dropped"] >= count.value, fc
    # applied at the next iteration, so within one loop period -- the period this loop actually ran
    # at, T plus its worst tick jitter in this run (the firmware's own statistic; the jitter itself is
    # bounded by bench/realtime.py): timed by the firmware from reading each setpoint to sending the
    # plant the answer computed with it. End to end: from sending each setpoint to the iteration whose
    # telemetry shows it, that iteration's time (ATTITUDE_TARGET.time_boot_ms, simulation time, which
    # in real time runs with the wall clock) put on this process's clock by the least lag seen over
    # all ATTITUDE_TARGETs read -- so what the host delays this process's reads by under the flood
    # (a loaded runner's) is not counted, the firmware's read behind the flood is. The wait for the
    # next iteration is T/2 on average; a setpoint held for one extra iteration would put the median
    # at 1.5 T, so the median must stay below T.
    period_s = 0.01
    jitter_s = fc["period_error_us_max"] * 1e-6
    assert fc["setpoints_timed"] >= 60, fc
    assert fc["setpoint_latency_us_max"] * 1e-6 <= period_s + jitter_s, (fc["setpoint_latency_us_max"], jitter_s)
    offset_s = min(lags)
    waits = sorted(t_computed + offset_s - t_sent for t_sent, t_computed in computed)
    print(f"to the iteration showing it, ms: p50 {1e3 * waits[len(waits) // 2]:.2f} max {1e3 * waits[-1]:.2f}")
    assert waits[len(waits) // 2] < period_s, (waits, offset_s)


def machine_jitter_s(n=200, period_s=0.01):
    """This machine's scheduling jitter now: p99 of how late a 10 ms sleep wakes up."""
    late = []
    for _ in range(n):
        t0 = time.monotonic()
        time.sleep(period_s)
        late.append(time.monotonic() - t0 - period_s)
    late.sort()
    return late[int(0.99 * n)]


SETTLE_S = 1.5           # after reaching 4.9 m, before the flood
HOLD_M, TILT_MAX_DEG = 0.5, 10.0


@pytest.mark.realtime
def test_a_hostile_flood_does_not_starve_the_loop(tmp_path):
    """20 000 PARAM_SET (unknown names) + random COMMAND_LONG a second for 4 s, in a 5 m hover (onboard
    estimator, position hold): the control step comes first, the GCS links get their time budget and no
    more. The loop keeps its period (p99 of the sample spacing error within a bound from this machine's
    jitter, measured just before), the plant never stops the motors, the vehicle holds its position and
    height within 0.5 m and its tilt within 10 deg; the input beyond the budget is counted."""
    rate, flood_s = 20_000, 4.0
    jitter_s = machine_jitter_s()
    plant_stats, fc_stats, log = tmp_path / "p.json", tmp_path / "f.json", tmp_path / "f.tlog"
    scenario = tmp_path / "hover5.toml"
    scenario.write_text(HOVER_5M)                   # tests/test_stalls.py's hover at 5 m
    gcs, api, fw_gcs, fw_api = (free_port() for _ in range(4))
    run = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "run", str(scenario), "--realtime",
                            "--duration", "16", "--gcs", "--gcs-remote-port", str(gcs), "--api-remote-port", str(api),
                            "--gcs-port", str(fw_gcs), "--api-port", str(fw_api), "--log", str(log),
                            "--plant-stats", str(plant_stats), "--fc-stats", str(fc_stats), "--progress-s", "1e9"],
                           cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}", source_system=255, dialect="common")
    try:
        wait_for(conn, "GLOBAL_POSITION_INT", lambda m: m.relative_alt >= 4900, timeout=60)
        time.sleep(SETTLE_S)
        stop, count = mp.Event(), mp.Value("l", 0)
        th = mp.Process(target=flood, args=(fw_gcs, stop, count, rate, flood_s, True))
        th.start()
        th.join()
        assert count.value >= 0.9 * rate * flood_s       # the flood really ran at ~20 k/s
    finally:
        conn.close()
        _, err = run.communicate(timeout=60)
    fc, plant = json.loads(fc_stats.read_text()), json.loads(plant_stats.read_text())
    from gcs_tools.logread import read_log
    d = read_log(log)
    height = -d["down_true_m"]
    hover = d.t >= d.t[np.argmax(height >= 4.9)] + SETTLE_S        # from the flood's start to the end
    north, east = d["north_true_m"][hover], d["east_true_m"][hover]
    drift = float(np.hypot(north - north[0], east - east[0]).max())
    height_err = float(np.abs(height[hover] - 5.0).max())
    tilt = float(np.degrees(np.maximum(np.abs(d["roll_true_rad"][hover]), np.abs(d["pitch_true_rad"][hover]))).max())
    bound_us = 2000 + 3 * jitter_s * 1e6
    print(f"hostile flood {count.value} msgs in {flood_s} s; machine jitter p99 {jitter_s * 1e3:.2f} ms; "
          f"fc period error p50/p99/max {fc['period_error_us_p50']:.0f}/{fc['period_error_us_p99']:.0f}/"
          f"{fc['period_error_us_max']:.0f} us (bound p99 {bound_us:.0f}), datagrams read {fc['gcs_datagrams']}, "
          f"budget exhausted {fc['gcs_budget_exhausted']}, kernel dropped {fc['gcs_kernel_dropped']}, "
          f"late answers {fc['late_answers']}, plant missed {plant['missed_commands']}, "
          f"motor stops {plant['motor_stops']}; over {hover.sum()} iterations: drift {drift:.3f} m, "
          f"height error {height_err:.3f} m, max tilt {tilt:.2f} deg")
    assert plant["motor_stops"] == 0, (plant, err[-2000:])
    assert fc["gcs_budget_exhausted"] > 0 or fc["gcs_datagrams"] >= count.value, fc   # the budget was what bounded it
    assert fc["period_error_us_p99"] <= bound_us, fc
    assert hover.sum() >= (flood_s + 1.0) * 100            # the window covers the flood
    assert drift <= HOLD_M and height_err <= HOLD_M and tilt <= TILT_MAX_DEG
