"""Stock clients fly it: MAVProxy (headless, through stdin) and MAVSDK-Python (bundled mavsdk_server)."""
import os
import queue
import signal
import subprocess
import sys
import threading
import time

import pytest

from conftest import ROOT, SCENARIOS
from gcs_fixtures import run_mavsdk_flow, start_vehicle

#: a client session on a 1x vehicle (``quadsitl up``, lockstep paced at real time) that mostly waits:
#: it runs beside the lockstep part (tests/run_suite.py)
pytestmark = pytest.mark.waits


@pytest.fixture
def vehicle(tmp_path):
    v = start_vehicle(SCENARIOS / "hover.toml", tmp_path)
    yield v
    v.stop()


class Console:
    """MAVProxy with stdin/stdout pipes; lines read on a thread (``param_ftp``: its parameter fetch over
    MAVLink FTP at start-up, else the classic protocol)."""

    def __init__(self, url, state_dir, param_ftp=False):
        self.proc = subprocess.Popen(["mavproxy.py", f"--master={url}", "--nowait",
                                      *([] if param_ftp else ["--cmd=set param_ftp 0"]),
                                      f"--state-basedir={state_dir}", f"--logfile={state_dir}/mav.tlog"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, cwd=state_dir, start_new_session=True)
        self.lines: "queue.Queue[str]" = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line.rstrip())

    def send(self, cmd):
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()

    def expect(self, text, timeout=20.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                continue
            self.seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"MAVProxy never printed {text!r}; last lines: {self.seen[-15:]}")

    def close(self):
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(timeout=10)
            except (subprocess.TimeoutExpired, BrokenPipeError):
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


def test_mavproxy_connects_fetches_and_sets_params_and_shows_est_jx(vehicle, tmp_path):
    con = Console(vehicle.gcs_url, tmp_path)
    try:
        con.expect("Detected vehicle 1:1")
        con.expect("STABILIZED")
        line = con.expect("Received", timeout=30)
        assert "parameters" in line
        con.send("param show ATT_POLE")
        assert float(con.expect("ATT_POLE").split()[-1]) == pytest.approx(0.9)
        con.send("param set ATT_POLE 0.87")
        time.sleep(1.0)
        con.send("param show ATT_POLE")
        assert float(con.expect("ATT_POLE").split()[-1]) == pytest.approx(0.87)
        con.send("watch NAMED_VALUE_FLOAT")
        line = con.expect("EST_JX")
        assert "NAMED_VALUE_FLOAT" in line and "value" in line
        con.send("unwatch")
    finally:
        con.close()                      # exits, or is killed if it lingers: nothing is left running
    assert con.proc.poll() is not None
    res = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "params", "get", "ATT_POLE", "--url",
                          vehicle.gcs_url], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert res.stdout.strip() == "ATT_POLE = 0.87"


def test_mavsdk_connects_streams_params_and_flies_offboard_attitude():
    r = run_mavsdk_flow()
    assert r["connected"] and r["armed"] and r["offboard_started"] and r["offboard_stopped"]
    assert r["ATT_POLE"] == pytest.approx(0.9)
    assert r["SUP_ERR_DEG"] == pytest.approx(11.0) and r["REF_AXES"] == 3
    assert r["roll_in_offboard_deg"] == pytest.approx(8.0, abs=0.5)
    assert r["flight_mode"] == "OFFBOARD"


def test_mavsdk_geofence_example_upload_with_a_zero_radius_circle_is_accepted():
    r = run_mavsdk_flow("geofence")
    assert r["uploaded"] and r["armed"]
