"""Link loss, faults and kills: each detected, reported, failed safe, and nothing lost."""
import queue
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from simlink.framing import MavStream
from gcs_tools.logread import read_log

from conftest import ROOT, SCENARIOS, ensure_stopped, run_sitl
from gcs_fixtures import gcs_connection, start_vehicle, wait_for, wait_text


def start(module, *argv, **kw):
    return subprocess.Popen([sys.executable, "-u", "-m", module, *argv], cwd=ROOT, text=True, **kw)


class Lines:
    """A child's stderr lines with the wall time they arrived."""

    def __init__(self, stream):
        self.q: "queue.Queue[tuple[float, str]]" = queue.Queue()
        self.all: list[tuple[float, str]] = []
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream):
        for line in stream:
            self.q.put((time.monotonic(), line.rstrip()))

    def expect(self, text, timeout=10.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                t, line = self.q.get(timeout=0.1)
            except queue.Empty:
                continue
            self.all.append((t, line))
            if text in line:
                return t, line
        raise AssertionError(f"never saw {text!r}; got {[l for _, l in self.all[-10:]]}")


def sample_msgs(t_us):
    return (M.MAVLink_hil_sensor_message(t_us, 0, 0, -9.81, 0, 0, 0, 0, 0, 0, 1013, 0, 488, 15, 0x1FFF, 0),
            M.MAVLink_hil_state_quaternion_message(t_us, [1, 0, 0, 0], 0, 0, 0, 0, 0, 488000, 0, 0, 0, 0, 0, 0, 0, 0))


def answer(link, t_us, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for m in link.receive(0.2):
            if m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.time_usec == t_us:
                return m
    raise AssertionError(f"no answer to sample {t_us}")


@pytest.fixture
def plant_server():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(2)
    srv.settimeout(20)
    yield srv
    srv.close()


SLACK_S = 0.15           # the least slack above a detection timeout (an idle machine's scheduling)
JITTERS_PER_SLACK = 5    # on a loaded one: this many of the worst delays measured in the same run


def detection_bound_s(timeout_s: float, jitter_s: float) -> float:
    """The latest a silence timed out after ``timeout_s`` may be seen, wall clock, when this run has
    measured delays up to ``jitter_s`` (a sample's round trip, a sleep's overshoot)."""
    return timeout_s + max(SLACK_S, JITTERS_PER_SLACK * jitter_s)


def test_the_detection_bound_follows_the_measured_jitter():
    assert detection_bound_s(0.1, 0.002) == pytest.approx(0.25)
    assert detection_bound_s(0.1, 0.1) == pytest.approx(0.6)
    assert detection_bound_s(0.5, 0.0) == pytest.approx(0.65)


@pytest.mark.realtime
def test_plant_death_in_real_time_is_detected_within_a_tenth_and_reconnect_is_disarmed(tmp_path, plant_server):
    port = plant_server.getsockname()[1]
    fc = start("fc_firmware.main", "--no-gcs", "--realtime", "--plant", f"127.0.0.1:{port}", "--log",
               str(tmp_path / "fc.tlog"), "--param", "VEH_ARM_START=1", stderr=subprocess.PIPE,
               stdout=subprocess.DEVNULL)
    err = Lines(fc.stderr)
    try:
        conn, _ = plant_server.accept()
        link = MavStream(conn, 1, 51)
        jitter_s = 0.0                              # the worst delay of this run: round trips, sleeps
        for k in range(50):                         # 0.5 s of real-time samples
            link.send(*sample_msgs(k * 10_000))
            t_last = time.monotonic()               # after the last one the plant stops (link open, silent)
            assert answer(link, k * 10_000).mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            t_answer = time.monotonic()
            time.sleep(0.01)
            jitter_s = max(jitter_s, t_answer - t_last, time.monotonic() - t_answer - 0.01)
        t_seen, line = err.expect("no plant sample")
        assert "riding it out" in line               # a stall first: no action
        # the firmware times the silence from its receipt of the last sample, which follows t_last
        bound_s = detection_bound_s(0.1, jitter_s)
        assert 0.099 <= t_seen - t_last <= bound_s, f"detected after {t_seen - t_last:.3f} s (bound {bound_s:.3f} s)"
        # COM_PLANT_LOSS_T: a loss; armed at the start, the land detector has not confirmed the ground
        # within 0.5 s, so the vehicle counts as in the air: the failsafe lands, never a disarm
        t_lost, line = err.expect("plant samples lost for 1 s")
        assert "failsafe AUTO.LAND" in line and t_lost - t_last >= 0.99, line
        link.close()                                 # ... and goes away; a new plant connects
        err.expect("plant link closed")
        conn2, _ = plant_server.accept()
        link2 = MavStream(conn2, 1, 51)
        for k in range(5):
            link2.send(*sample_msgs(k * 10_000))
            m = answer(link2, k * 10_000)
            assert not m.mode & M.MAV_MODE_FLAG_SAFETY_ARMED and list(m.controls[:4]) == [0.0] * 4
        link2.close()
    finally:
        fc.send_signal(signal.SIGTERM)
        fc.wait(timeout=10)
    events = [text for _, text in read_log(tmp_path / "fc.tlog").events]
    assert any("plant link lost: disarmed" in e for e in events)


def test_lockstep_stall_is_reported_and_flight_resumes_without_losing_a_sample(tmp_path):
    plant = start("sitl_plant.main", str(SCENARIOS / "fig4.toml"), "--port", "0", "--duration", "3",
                  "--stall-report-s", "0.5", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    addr = plant.stdout.readline().split()[1]
    log = tmp_path / "fc.tlog"
    fc = start("fc_firmware.main", "--no-gcs", "--once", "--plant", addr, "--scenario", str(SCENARIOS / "fig4.toml"),
               "--log", str(log), stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
    err = Lines(plant.stderr)
    try:
        err.expect("real-time factor")               # flying
        fc.send_signal(signal.SIGSTOP)
        err.expect("lockstep stalled")
        _, line = err.expect("lockstep stalled")      # reported again while frozen
        fc.send_signal(signal.SIGCONT)
        assert plant.wait(timeout=30) == 0 and fc.wait(timeout=30) == 0
    finally:
        for p in (plant, fc):
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.kill()
                p.wait()
    assert "simulation time frozen" in line
    d = read_log(log)
    assert list(d.time_us) == list(range(0, 3_000_000, 10_000))      # nothing skipped, nothing lost


def test_firmware_death_is_reported_by_the_plant(tmp_path):
    plant = start("sitl_plant.main", str(SCENARIOS / "fig4.toml"), "--port", "0", "--duration", "60",
                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    addr = plant.stdout.readline().split()[1]
    fc = start("fc_firmware.main", "--no-gcs", "--once", "--plant", addr, "--scenario", str(SCENARIOS / "fig4.toml"),
               stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
    err = Lines(plant.stderr)
    try:
        err.expect("real-time factor")
        fc.kill()
        err.expect("firmware link lost")
        assert plant.wait(timeout=10) == 4
    finally:
        for p in (plant, fc):
            ensure_stopped(p)


@pytest.mark.realtime
def test_silent_firmware_in_real_time_stops_the_motors(tmp_path):
    plant = start("sitl_plant.main", "--port", "0", "--duration", "30", "--realtime", stdout=subprocess.PIPE,
                  stderr=subprocess.PIPE)
    addr = plant.stdout.readline().split()[1]
    host, port = addr.split(":")
    link = MavStream(socket.create_connection((host, int(port)), timeout=5), 1, 1)
    err = Lines(plant.stderr)
    try:
        for _ in range(30):                          # a firmware that answers, armed, then goes quiet
            for m in link.receive(0.5):
                if m.get_type() == "HIL_STATE_QUATERNION":
                    link.send(M.MAVLink_hil_actuator_controls_message(m.time_usec, [0.5] * 16, 128, 0))
        t_quiet = time.monotonic()
        t_seen, _ = err.expect("motors stopped")
        # the last command held for the actuator timeout (0.5 s), then stopped (real time: a bound)
        assert 0.45 <= t_seen - t_quiet <= 1.0, t_seen - t_quiet
    finally:
        link.close()
        plant.kill()
        plant.wait()


def test_sigkill_mid_flight_leaves_a_complete_readable_log(tmp_path, plant_server):
    port = plant_server.getsockname()[1]
    log = tmp_path / "fc.tlog"
    fc = start("fc_firmware.main", "--no-gcs", "--plant", f"127.0.0.1:{port}", "--log", str(log), "--param",
               "VEH_ARM_START=1", stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
    try:
        conn, _ = plant_server.accept()
        link = MavStream(conn, 1, 51)
        for k in range(37):
            link.send(*sample_msgs(k * 10_000))
            answer(link, k * 10_000)
        fc.kill()
        fc.wait(timeout=10)
        link.close()
    finally:
        ensure_stopped(fc)
    d = read_log(log)
    assert list(d.time_us) == [k * 10_000 for k in range(37)]


def test_gcs_heartbeat_loss_triggers_hold(tmp_path):
    scen = tmp_path / "hb.toml"
    scen.write_text('[scenario]\nduration_s = 1e6\n[firmware.params]\nVEH_ARM_START = 1\n'
                    'GCS_HB_LOSS_T = 1.0\nGCS_LOSS_ACT = 1\n')
    v = start_vehicle(scen, tmp_path)
    try:
        conn = gcs_connection(v)
        conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)   # heard once, then silent
        text = wait_text(conn, lambda t: "GCS heartbeat lost" in t, timeout=5)
        assert "failsafe HOLD" in text
        hb = wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1 and (m.custom_mode >> 16) & 0xFF == 4)
        assert hb.custom_mode >> 24 == 3
        conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert "regained" in wait_text(conn, lambda t: "GCS link" in t)
        conn.close()
    finally:
        v.stop()


FAULTS = """[scenario]\nduration_s = 14.0\nseed = 5
[sensors]\ngyro_noise_rad_s = 0.002\ngyro_bias_rad_s = [0.002, -0.002, 0.0]\nattitude_noise_rad = 1e-4
[[events]]\nt_s = 4.0\ntype = "motor_fault"\nmotor = 1\nthrust_scale = 0.7
[[events]]\nt_s = 8.0\ntype = "inertia"\njx_kg_m2 = 0.03\njy_kg_m2 = 0.03
[firmware.params]\nVEH_ARM_START = 1\nATT_MODE = {mode}\nREF_MODE = 2\nMRAC_BIAS = {bias}\n"""


@pytest.mark.parametrize("mode", [0, 1, 2])
def test_motor_fault_noise_bias_and_inertia_change(tmp_path, mode):
    f = tmp_path / f"faults{mode}.toml"
    f.write_text(FAULTS.format(mode=mode, bias=int(mode == 2)))   # MRAC needs its bias term for a weak motor
    res = run_sitl(f, tmp_path / f"faults{mode}.tlog")
    assert res.returncode == 0, res.stderr
    d = read_log(tmp_path / f"faults{mode}.tlog")
    t = d.t
    roll, pitch = np.degrees(d["roll_rad"]), np.degrees(d["pitch_rad"])
    assert np.abs(roll).max() < 30 and np.abs(pitch).max() < 30           # upright throughout
    events = " | ".join(text for _, text in d.events)
    assert "motor 1 thrust x0.7" in events and "inertia Jx=0.03" in events
    # tracking recovers: at the end of each plateau after the faults the angle is back on its reference
    err = np.abs(pitch - np.degrees(d["pitch_ref_rad"]))
    plateau_ends = [k for k in range(1, len(t)) if d["pitch_ref_rad"][k] != d["pitch_ref_rad"][k - 1]]
    late = [err[k - 1] for k in plateau_ends if t[k] > 11.0]
    assert late and max(late) < (3.0 if mode == 0 else 0.5)
    if mode == 1:      # MIAC re-tunes to the new inertia despite the weak motor
        assert d["roll_j_hat"][-1] == pytest.approx(0.03, rel=0.1)
