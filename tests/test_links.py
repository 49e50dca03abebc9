"""Both ends of the HIL link with a fake peer: bad input never crashes, is counted, and nothing is lost."""
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.logger.flightlog import ARRAYS
from simlink.framing import MavStream
from gcs_tools.logread import read_log
from gcs_tools.run import LATE_FRACTION_KEPT
from simlink.hil import ARMED_BIT

from conftest import ROOT, SCENARIOS, ensure_stopped, run_sitl


def start(module, *argv, **kw):
    return subprocess.Popen([sys.executable, "-u", "-m", module, *argv], cwd=ROOT, text=True, **kw)


def receive_until(link: MavStream, kind: str, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for m in link.receive(0.5):
            if m.get_type() == kind:
                return m
    raise AssertionError(f"no {kind} within {timeout} s")


def test_plant_survives_malformed_frames_and_bad_controls(tmp_path):
    stats = tmp_path / "plant.json"
    plant = start("sitl_plant.main", str(SCENARIOS / "fig4.toml"), "--port", "0", "--duration", "0.05",
                  "--stats", str(stats), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        addr = plant.stdout.readline().split()[1]
        host, port = addr.split(":")
        link = MavStream(socket.create_connection((host, int(port)), timeout=5), 1, 1)
        mav = link.mav
        nan_sent = clamp_sent = False
        seen = set()
        for k in range(5):
            m = receive_until(link, "HIL_STATE_QUATERNION")
            while m.time_usec in seen:                 # the plant re-sends a sample it got no answer for
                m = receive_until(link, "HIL_STATE_QUATERNION")
            t = m.time_usec
            seen.add(t)
            assert t == k * 10_000
            good = mavlink2.MAVLink_hil_actuator_controls_message(t, [0.5] * 16, ARMED_BIT, 1).pack(mav)
            link.sock.sendall(good[:7])                                                  # truncated frame
            link.sock.sendall(b"\xfd\x09garbage\x00\xff" + bytes(range(256)) * 2)      # garbage
            link.sock.sendall(good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]]))            # bad CRC
            if k == 1:
                link.send(mavlink2.MAVLink_hil_actuator_controls_message(t, [math.nan] + [0.5] * 15, ARMED_BIT, 1))
                nan_sent = True
            if k == 2:
                link.send(mavlink2.MAVLink_hil_actuator_controls_message(t, [7.0, -3.0] + [0.5] * 14, ARMED_BIT, 1))
                clamp_sent = True
            if k in (0, 3, 4):
                link.send(mavlink2.MAVLink_hil_actuator_controls_message(t, [0.5] * 16, ARMED_BIT, 1))
        assert nan_sent and clamp_sent
        _, err = plant.communicate(timeout=20)
    finally:
        ensure_stopped(plant)
    assert plant.returncode == 0, err
    s = json.loads(stats.read_text())
    assert s["samples"] == 5
    assert s["rejected_nonfinite"] == 1 and s["clamped"] == 1
    assert s["bad_frames"] >= 5
    assert "non-finite controls" in err and "clamped" in err


def fake_plant_samples(conn: MavStream, times_us, bad=()):
    """Send samples; ``bad`` times carry a NaN quaternion. Returns the answers' controls by time."""
    answers = {}
    for t in times_us:
        q = [math.nan, 0, 0, 0] if t in bad else [1.0, 0.0, 0.0, 0.0]
        conn.send(mavlink2.MAVLink_hil_sensor_message(t, 0, 0, -9.81, 0, 0, 0, 0, 0, 0, 1013, 0, 488, 15, 0x1FFF, 0),
                  mavlink2.MAVLink_hil_state_quaternion_message(t, q, 0, 0, 0, 0, 0, 488000, 0, 0, 0, 0, 0, 0, 0, 0))
        conn.sock.sendall(b"\xfe\x05\x00junk" + bytes(range(40)))
        m = receive_until(conn, "HIL_ACTUATOR_CONTROLS")
        assert m.time_usec == t
        answers[t] = tuple(m.controls[:4])
    return answers


@pytest.fixture
def fake_plant_server():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    yield srv
    srv.close()


def test_firmware_survives_bad_samples_and_holds_last_command(tmp_path, fake_plant_server):
    port = fake_plant_server.getsockname()[1]
    log, stats = tmp_path / "fc.tlog", tmp_path / "fc.json"
    fc = start("fc_firmware.main", "--no-gcs", "--plant", f"127.0.0.1:{port}", "--once", "--log", str(log),
               "--stats", str(stats), "--param", "VEH_ARM_START=1", stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    try:
        fake_plant_server.settimeout(20)
        conn, _ = fake_plant_server.accept()
        link = MavStream(conn, 1, 51)
        times = [k * 10_000 for k in range(10)]
        answers = fake_plant_samples(link, times, bad={50_000})
        assert answers[50_000] == answers[40_000]              # held
        assert all(0.0 < c < 1.0 for c in answers[90_000])       # still flying
        link.close()
        _, err = fc.communicate(timeout=20)
    finally:
        ensure_stopped(fc)
    assert fc.returncode == 0, err
    s = json.loads(stats.read_text())
    assert s["iterations"] == 10 and s["bad_samples"] == 1
    d = read_log(log)
    assert len(d.time_us) == 9 and 50_000 not in d.time_us
    assert any("invalid sample" in text for _, text in d.events)


def test_a_plant_gone_while_the_firmware_answers_is_a_closed_link_not_an_error(tmp_path, fake_plant_server):
    """A plant that sends a sample and goes away (a fleet's plant ending its flight while its firmware
    is still behind): the firmware's answer reaches a closed socket and its next send fails (EPIPE or
    ECONNRESET). That is the plant link closing, as an end of stream is: with --once the firmware
    exits 0 with "plant link closed", not 3 with a broken pipe."""
    port = fake_plant_server.getsockname()[1]
    fc = start("fc_firmware.main", "--no-gcs", "--plant", f"127.0.0.1:{port}", "--once", "--log",
               str(tmp_path / "fc.tlog"), stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    try:
        fake_plant_server.settimeout(20)
        conn, _ = fake_plant_server.accept()
        link = MavStream(conn, 1, 51)
        receive_until(link, "HEARTBEAT")     # what the firmware sent at connect is read: the close is a FIN
        link.send(mavlink2.MAVLink_hil_state_quaternion_message(0, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0, 0, 488000,
                                                                0, 0, 0, 0, 0, 0, 0, 0))
        link.close()                         # gone before the answer: it and the heartbeat after it hit a closed peer
        _, err = fc.communicate(timeout=20)
    finally:
        ensure_stopped(fc)
    assert fc.returncode == 0 and "plant link closed" in err and "error:" not in err, err


def test_log_complete_after_sigterm(tmp_path, fake_plant_server):
    port = fake_plant_server.getsockname()[1]
    log = tmp_path / "fc.tlog"
    fc = start("fc_firmware.main", "--no-gcs", "--plant", f"127.0.0.1:{port}", "--log", str(log),
               "--param", "VEH_ARM_START=1", stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    try:
        fake_plant_server.settimeout(20)
        conn, _ = fake_plant_server.accept()
        link = MavStream(conn, 1, 51)
        fake_plant_samples(link, [k * 10_000 for k in range(25)])
        fc.send_signal(signal.SIGTERM)
        _, err = fc.communicate(timeout=20)
        link.close()
    finally:
        ensure_stopped(fc)
    assert fc.returncode == 0, err
    d = read_log(log)
    assert list(d.time_us) == [k * 10_000 for k in range(25)]


def test_lockstep_logs_are_byte_identical(tmp_path):
    """Run to run, and whether the processes poll for each other or block (--spin-us)."""
    logs = []
    for i, extra in enumerate([(), (), ("--spin-us", "0"), ("--spin-us", "500"), ("--spin-us", "auto")]):
        log = tmp_path / f"run{i}.tlog"
        res = run_sitl(SCENARIOS / "default.toml", log, "--duration", "2", *extra)
        assert res.returncode == 0, res.stderr
        logs.append(log.read_bytes())
    assert len(logs[0]) > 200 * 100
    assert all(log == logs[0] for log in logs[1:])


def test_both_processes_poll_adaptively_by_default(tmp_path):
    """The default --spin-us is auto in both processes, and each reports what its policy learned."""
    fc, plant = tmp_path / "fc.json", tmp_path / "plant.json"
    res = run_sitl(SCENARIOS / "default.toml", tmp_path / "a.tlog", "--duration", "1",
                   "--fc-stats", str(fc), "--plant-stats", str(plant))
    assert res.returncode == 0, res.stderr
    for stats in (json.loads(fc.read_text()), json.loads(plant.read_text())):
        assert stats["spin_us"] == "auto"
        assert stats["spin_hits"] + stats["spin_misses"] + stats["spin_blocked"] >= 100   # one wait per sample at least
        assert 0 < stats["spin_budget_us"] <= 2000


def test_run_reports_a_dead_plant(tmp_path):
    """The plant dies mid-flight: run exits non-zero with a clear message and stops the firmware."""
    proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "run", str(SCENARIOS / "default.toml"),
                             "--log", str(tmp_path / "x.tlog"), "--realtime", "--progress-s", "1000"],
                            cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    try:
        time.sleep(2.0)
        # this run's own plant (its child): other tests fly default.toml at the same time under pytest-xdist
        out = subprocess.run(["pgrep", "-P", str(proc.pid), "-f", "sitl_plant.main"],
                             capture_output=True, text=True).stdout.split()
        children = [int(p) for p in out]
        assert children, "plant process not found"
        for pid in children:
            os.kill(pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=30)
    finally:
        ensure_stopped(proc)
    assert proc.returncode != 0
    assert "plant exited with code" in err


@pytest.mark.realtime
def test_realtime_run_paces_to_the_wall_clock(tmp_path):
    """Real time is tested for bounds: 2 simulated s take about 2 wall s and the control result holds.
    Both processes ran under SCHED_FIFO where this machine permits it (simlink.sched), and said so."""
    log, fc_stats, plant_stats = tmp_path / "rt.tlog", tmp_path / "fc.json", tmp_path / "plant.json"
    t0 = time.monotonic()
    res = run_sitl(SCENARIOS / "fig4.toml", log, "--duration", "2", "--realtime", "--fc-stats", str(fc_stats),
                   "--plant-stats", str(plant_stats))
    wall = time.monotonic() - t0
    assert res.returncode == 0, res.stderr
    assert 1.95 <= wall <= 6.0
    d = read_log(log)
    assert len(d.time_us) >= 195                       # at most a few samples missed on a busy machine
    assert abs(d["roll_rad"][-1]) < 0.1
    permitted = subprocess.run([sys.executable, "-c", "from simlink import sched; print(sched.enter().policy)"],
                               cwd=ROOT, capture_output=True, text=True, timeout=60).stdout.strip()
    got = [json.loads(f.read_text())["sched"] for f in (fc_stats, plant_stats)]
    assert got == [permitted, permitted]
    pacing = json.loads(plant_stats.read_text())       # the note on real time follows the plant's own counts
    kept = pacing["missed_commands"] <= LATE_FRACTION_KEPT * pacing["samples"]
    assert ("real time not kept" not in res.stderr) == kept, res.stderr
    assert res.stderr.count("scheduling: ") == 2, res.stderr


def test_motors_stay_at_zero_until_armed(tmp_path, fake_plant_server):
    port = fake_plant_server.getsockname()[1]
    fc = start("fc_firmware.main", "--no-gcs", "--plant", f"127.0.0.1:{port}", "--once", stderr=subprocess.PIPE,
               stdout=subprocess.DEVNULL)
    try:
        fake_plant_server.settimeout(20)
        conn, _ = fake_plant_server.accept()
        link = MavStream(conn, 1, 51)
        answers = fake_plant_samples(link, [k * 10_000 for k in range(20)])
        link.close()
        fc.communicate(timeout=20)
    finally:
        ensure_stopped(fc)
    assert all(c == (0.0, 0.0, 0.0, 0.0) for c in answers.values())


def test_log_is_readable_by_mavlogdump(flown):
    log = flown("fig4")
    res = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "DEBUG_FLOAT_ARRAY",
                          str(log)], capture_output=True, text=True, timeout=120)
    if res.returncode != 0 or "DEBUG_FLOAT_ARRAY" not in res.stdout:   # older layouts ship it as a script
        script = subprocess.run([sys.executable, "-c", "import pymavlink, os; print(os.path.dirname(pymavlink.__file__))"],
                                capture_output=True, text=True).stdout.strip()
        res = subprocess.run([sys.executable, os.path.join(script, "tools", "mavlogdump.py"), "--types",
                              "DEBUG_FLOAT_ARRAY", str(log)], capture_output=True, text=True, timeout=120)
    lines = [ln for ln in res.stdout.splitlines() if "DEBUG_FLOAT_ARRAY" in ln]
    assert res.returncode == 0, res.stderr
    truth_mode_arrays = len(ARRAYS) - 1               # all but the estimation array (EST_SOURCE 0)
    assert len(lines) == truth_mode_arrays * 500      # every array every iteration, 500 iterations


def test_sigterm_to_run_stops_every_child(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "run", str(SCENARIOS / "default.toml"),
                             "--log", str(tmp_path / "x.tlog"), "--realtime", "--progress-s", "1000"],
                            cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    try:
        log = tmp_path / "x.tlog"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 100 * 2 * 250):
            time.sleep(0.1)                           # at least 100 iterations flown
        kids = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
        assert len(kids) == 2
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        ensure_stopped(proc)
    assert proc.returncode == 130 and "stopping" in err
    time.sleep(0.2)
    for pid in kids:
        assert not os.path.exists(f"/proc/{pid}") or open(f"/proc/{pid}/stat").read().split()[2] == "Z"
    d = read_log(tmp_path / "x.tlog")
    assert len(d.time_us) > 100                       # the log holds the flight up to the stop


def test_sequence_numbers_advance_in_the_log(flown):
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(str(flown("fig4")), dialect="common")
    seqs = []
    while len(seqs) < 300:
        m = conn.recv_match()                     # every message, in order: each takes the next number
        if m is None:
            break
        seqs.append(m.get_seq())
    conn.close()
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:])), seqs[:10]
