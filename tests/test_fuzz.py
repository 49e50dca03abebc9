"""Fuzzing both links: the firmware keeps flying, answers, misses no lockstep sample and counts errors."""
import json
import os
import socket
import subprocess
import sys
import time

import pytest

from simlink.framing import MavStream
from gcs_tools.logread import read_log

from conftest import ROOT, SCENARIOS, ensure_stopped
from fuzz_frames import frames
from gcs_fixtures import gcs_connection, start_vehicle, wait_for

CI_COUNT = int(os.environ.get("QUADSITL_FUZZ_COUNT", "20000"))


def fuzz_gcs_and_check(tmp_path, count, seed):
    scen = tmp_path / "fz.toml"
    scen.write_text('[scenario]\nduration_s = 1e6\n[firmware.params]\nVEH_ARM_START = 1\nSP_LOSS_T = 60\n')
    v = start_vehicle(scen, tmp_path, "--speed", "4")
    try:
        conn = gcs_connection(v)
        before = wait_for(conn, "SYS_STATUS")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sent = 0
        t0 = time.monotonic()
        for data in frames(seed, count):
            sock.sendto(data, ("127.0.0.1", v.fw_gcs_port))
            sent += 1
            if sent % 500 == 0:
                time.sleep(0.01)                      # bounded rate: ~50 k frames/s at most
        sock.close()
        elapsed = time.monotonic() - t0
        # still alive: heartbeat, parameter answer, SYS_STATUS counting the errors
        while conn.recv_match(blocking=False):
            pass
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout=10)
        conn.mav.param_request_read_send(1, 1, b"ATT_POLE", -1)
        p = wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "ATT_POLE", timeout=10)
        after = wait_for(conn, "SYS_STATUS", timeout=10)
        conn.close()
    finally:
        v.stop()
    d = read_log(tmp_path / "vehicle1.tlog")
    gaps = [b - a for a, b in zip(d.time_us, d.time_us[1:]) if b - a != 10_000]
    return sent, elapsed, p, before, after, gaps, d


def test_fuzz_gcs_port(tmp_path):
    sent, elapsed, p, before, after, gaps, d = fuzz_gcs_and_check(tmp_path, CI_COUNT, seed=1)
    assert sent == CI_COUNT
    assert 0.0 < p.param_value < 1.0                  # ATT_POLE is whatever in-range value survived, never NaN
    assert after.errors_count1 > before.errors_count1 + CI_COUNT // 20     # bad frames counted
    assert after.errors_count3 + after.errors_count4 > before.errors_count3 + before.errors_count4
    assert not gaps, f"lockstep missed samples: {gaps[:5]}"
    assert abs(d["roll_rad"]).max() < 0.7 and d["armed"][-1] in (0.0, 1.0)   # flying or disarmed by command


@pytest.mark.slow
def test_fuzz_gcs_port_full_100k(tmp_path):
    sent, _, p, before, after, gaps, _ = fuzz_gcs_and_check(tmp_path, 100_000, seed=2)
    assert sent == 100_000 and not gaps and after.errors_count1 > before.errors_count1


def test_fuzz_both_ends_of_the_plant_link(tmp_path):
    """Garbage into the plant (as a firmware) and into the firmware (as a plant), interleaved with real traffic."""
    # plant side: a fake firmware that answers every sample but surrounds each answer with fuzz
    stats = tmp_path / "plant.json"
    plant = subprocess.Popen([sys.executable, "-m", "sitl_plant.main", str(SCENARIOS / "fig4.toml"), "--port", "0",
                              "--duration", "2", "--stats", str(stats)], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=open(tmp_path / "plant.err", "w"), text=True)
    from pymavlink.dialects.v20 import common as M
    try:
        host, port = plant.stdout.readline().split()[1].split(":")
        link = MavStream(socket.create_connection((host, int(port)), timeout=5), 1, 1)
        gen = frames(3, CI_COUNT // 4, sysid=1)
        answered = set()
        try:
            while True:
                for m in link.receive(1.0):
                    if m.get_type() != "HIL_STATE_QUATERNION":
                        continue
                    if m.time_usec not in answered:      # a repeat is answered at once, as the firmware does
                        for _ in range(20):
                            link.sock.sendall(next(gen, b""))
                    link.send(M.MAVLink_hil_actuator_controls_message(m.time_usec, [0.5] * 16, 128, 1))
                    answered.add(m.time_usec)
        except ConnectionError:           # the plant finished its 2 s and closed
            pass
        link.close()
        plant.wait(timeout=20)
    finally:
        ensure_stopped(plant)
    s = json.loads(stats.read_text())
    assert s["samples"] == 200 and s["bad_frames"] > 100 and len(answered) == 200
    # firmware side: a fake plant sending samples with fuzz between them
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    fstats = tmp_path / "fc.json"
    fc = subprocess.Popen([sys.executable, "-m", "fc_firmware.main", "--no-gcs", "--once", "--plant",
                           f"127.0.0.1:{srv.getsockname()[1]}", "--stats", str(fstats), "--param", "VEH_ARM_START=1"],
                          cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        srv.settimeout(20)
        conn, _ = srv.accept()
        link = MavStream(conn, 1, 51)
        gen = frames(4, CI_COUNT // 4, sysid=1)
        for k in range(200):
            for _ in range(20):
                link.sock.sendall(next(gen, b""))
            t = k * 10_000
            sample = (M.MAVLink_hil_sensor_message(t, 0, 0, -9.81, 0, 0, 0, 0, 0, 0, 1013, 0, 488, 15, 0x1FFF, 0),
                      M.MAVLink_hil_state_quaternion_message(t, [1, 0, 0, 0], 0, 0, 0, 0, 0, 488000, 0, 0, 0, 0, 0, 0,
                                                             0, 0))
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline:      # as the plant does: re-send until answered
                link.send(*sample)
                if any(m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.time_usec == t for m in link.receive(0.05)):
                    break
            else:
                raise AssertionError(f"firmware did not answer sample {t}")
        link.close()
        assert fc.wait(timeout=20) == 0
    finally:
        srv.close()
        ensure_stopped(fc)
    f = json.loads(fstats.read_text())
    assert f["iterations"] == 200, f                   # one iteration per distinct sample, repeats answered
