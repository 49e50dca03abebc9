"""A running `quadsitl up` vehicle on free loopback ports, for ground-station tests."""
from __future__ import annotations

import io
import json
import os
import selectors
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from conftest import ROOT  # noqa: E402


def free_port(kind=socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@dataclass
class Vehicle:
    proc: subprocess.Popen
    gcs_port: int          # where a GCS listens (the firmware sends here)
    api_port: int          # where an offboard API listens
    fw_gcs_port: int       # the firmware's own GCS link port

    @property
    def gcs_url(self) -> str:
        return f"udpin:127.0.0.1:{self.gcs_port}"

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


PORT_RACE = "Address already in use"
START_ATTEMPTS = 3
BOOT_TIMEOUT_S = 120.0          # a hang guard, not a bound


def start_vehicle(scenario, log_dir, *extra, api_port: int | None = None) -> Vehicle:
    """``quadsitl up`` on free loopback ports, returned once it is up (its ``vehicle 1: ...`` line).
    ``api_port``: where the offboard API listens (default a free port; a client with a fixed port,
    such as MAVSDK's examples on 14540, runs in a private network namespace). A port found free can
    be taken by another process before the vehicle binds it (tests run side by side, and every UDP
    socket that sends unbound gets an ephemeral port): then ``up`` exits naming the address in use,
    and the vehicle is started again on other ports."""
    attempt = 0
    while True:
        attempt += 1
        gcs, api, fw_gcs, fw_api = (free_port() for _ in range(4))
        api = api if api_port is None else api_port
        plant = [] if "--inprocess" in extra else ["--plant-port", str(free_port(socket.SOCK_STREAM))]
        cmd = [sys.executable, "-m", "gcs_tools.cli", "up", "--scenario", str(scenario), "--log-dir", str(log_dir),
               "--gcs-remote-port", str(gcs), "--api-remote-port", str(api), "--gcs-port", str(fw_gcs),
               "--api-port", str(fw_api), *plant, *extra]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        v = Vehicle(proc, gcs, api, fw_gcs)
        if boot_outcome(proc) != EXITED or attempt == START_ATTEMPTS:
            return v
        err = proc.stderr.read() if proc.stderr else ""
        if PORT_RACE not in err:               # another failure: the caller reports it
            proc.stderr = io.StringIO(err)
            return v


BOOTED, EXITED, HUNG = "booted", "exited", "hung"


def boot_outcome(proc: subprocess.Popen, timeout_s: float = BOOT_TIMEOUT_S) -> str:
    """Wait for ``up``'s first ``vehicle N:`` line: BOOTED, EXITED (end of its output without one) or
    HUNG (neither within ``timeout_s``; the caller's own checks then report it). Reads the pipe's bytes
    as they come: a buffered ``readline`` after ``select`` would miss a line that arrived in the same
    read as the one before it (the firmware's first status line, written into the same pipe, and
    ``up``'s own), and wait for output that may not come for minutes (``up`` runs its firmware with
    status lines off)."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    deadline = time.monotonic() + timeout_s
    pending = b""
    with selectors.DefaultSelector() as sel:
        sel.register(fd, selectors.EVENT_READ)
        while time.monotonic() < deadline:
            if not sel.select(timeout=min(1.0, max(deadline - time.monotonic(), 0.0))):
                continue
            chunk = os.read(fd, 1 << 16)
            if not chunk:                      # end of file: it exited
                proc.wait()
                return EXITED
            *lines, pending = (pending + chunk).split(b"\n")
            if any(line.startswith(b"vehicle ") for line in lines):
                return BOOTED
    return HUNG


RCVBUF_BYTES = 4 << 20     # seconds of telemetry (the kernel caps it at net.core.rmem_max)


def gcs_connection(v: Vehicle, timeout: float = 20.0):
    """A pymavlink GCS connection that has seen the vehicle's heartbeat. Its socket buffer holds
    seconds of telemetry: a test pauses reading (a CLI command runs, a sleep), and with the default
    buffer (about 270 datagrams) the kernel would drop what comes next, an answer among it."""
    conn = mavutil.mavlink_connection(v.gcs_url, source_system=255, source_component=190, dialect="common")
    conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if m is not None and m.get_srcComponent() == 1:
            conn.target_system, conn.target_component = m.get_srcSystem(), 1
            return conn
    conn.close()
    if v.proc.poll() is None:
        v.stop()
    raise AssertionError(f"no heartbeat from the vehicle on {v.gcs_url}; up stderr: {v.proc.stderr.read()[-4000:]}")


def drain(conn) -> None:
    """Read and drop what has come in: a ground station reads its link all along."""
    while conn.recv_match(blocking=False):
        pass


def command_ack(conn, cmd, *params, timeout=5.0):
    """COMMAND_LONG to the vehicle; its COMMAND_ACK's result. What came while the test did not read
    is read first, so an ACK of an earlier identical command is not taken for this one's."""
    drain(conn)
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(conn.target_system, conn.target_component, cmd, 0, *p)
    return wait_for(conn, "COMMAND_ACK", lambda m: m.command == cmd, timeout).result


def wait_for(conn, kind, pred=lambda m: True, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=kind, blocking=True, timeout=0.2)
        if m is not None and pred(m):
            return m
    raise AssertionError(f"no matching {kind} within {timeout} s")


READY = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_PREARM_CHECK


def wait_ready(conn, timeout=20.0):
    """The SYS_STATUS that reports the vehicle ready to fly a position mode: position known and the
    pre-arm checks passing (what MAVSDK's health flags and QGroundControl's "Ready To Fly" read)."""
    return wait_for(conn, "SYS_STATUS", lambda m: m.onboard_control_sensors_health & READY == READY, timeout)


def wait_text(conn, pred=lambda text: True, timeout=5.0):
    """The next whole STATUSTEXT (MAVLink 2 chunks with one id reassembled) whose text matches."""
    parts: dict[int, list[str]] = {}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
        if m is None:
            continue
        if m.id == 0:
            text = m.text
        else:
            parts.setdefault(m.id, []).append(m.text)
            if len(m.text) == 50:          # more chunks follow
                continue
            text = "".join(parts.pop(m.id))
        if pred(text):
            return text
    raise AssertionError(f"no matching STATUSTEXT within {timeout} s")


def run_mavsdk_flow(flow: str | None = None, timeout: float = 180.0) -> dict:
    """Run a flow of tests/mavsdk_flight.py (MAVSDK-Python with its own mavsdk_server and vehicle)
    in a private network namespace, so its fixed UDP ports meet nothing else; its RESULT line."""
    return run_private("tests/mavsdk_flight.py" + (f" {flow}" if flow else ""), timeout)


def run_private(script: str, timeout: float = 180.0) -> dict:
    """``python3 SCRIPT ARGS`` in a private network namespace (only loopback); its RESULT line."""
    script = f"{sys.executable} {script}"
    proc = subprocess.Popen(["unshare", "-n", "sh", "-c", f"ip link set lo up && exec {script}"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
    lines = [ln for ln in out.splitlines() if ln.startswith("RESULT ")]
    assert lines, f"no result; stderr: {err[-3000:]}"
    result = json.loads(lines[-1][7:])
    assert "error" not in result, result
    return result
