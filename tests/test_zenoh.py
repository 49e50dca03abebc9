"""Live telemetry over zenoh: bridge process, subscribers in another process, fleets, robustness."""
import json
import math
import subprocess
import sys
import threading
import time

import pytest

from conftest import ROOT
from gcs_fixtures import free_port, gcs_connection, start_vehicle, wait_for

zenoh = pytest.importorskip("zenoh")    # a declared dependency: present in every install


class Subscriber:
    """A zenoh peer (this process) connected to the bridge, collecting JSON samples by key."""

    def __init__(self, endpoint, key="quadsitl/**"):
        from gcs_tools.bridge import zenoh_config
        self.session = zenoh.open(zenoh_config("peer", [], [endpoint]))
        self.samples: list[tuple[str, dict]] = []
        self.lock = threading.Lock()
        self.sub = self.session.declare_subscriber(key, self._on)

    def _on(self, s):
        try:
            d = json.loads(s.payload.to_string())
        except ValueError:
            return                       # our own malformed setpoints, on quadsitl/**
        with self.lock:
            self.samples.append((str(s.key_expr), d))

    def of(self, key):
        with self.lock:
            return [d for k, d in self.samples if k == key]

    def wait(self, key, pred, timeout=30.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for d in self.of(key):
                if pred(d):
                    return d
            time.sleep(0.1)
        raise AssertionError(f"no matching sample on {key} within {timeout} s; last: {self.of(key)[-3:]}")

    def put(self, key, payload):
        self.session.put(key, payload)

    def close(self):
        self.sub.undeclare()
        self.session.close()


def start_bridge(vehicles, *extra):
    port = free_port(__import__("socket").SOCK_STREAM)
    endpoint = f"tcp/127.0.0.1:{port}"
    urls = []
    for v in vehicles:
        urls += ["--url", f"udpin:127.0.0.1:{v.api_port}"]
    proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "bridge", *urls, "--zenoh-listen", endpoint,
                             *extra], cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    deadline = time.monotonic() + 60.0        # the bridge's start-up (interpreter, zenoh) on a loaded machine
    while True:                               # until its zenoh endpoint accepts connections
        try:
            __import__("socket").create_connection(("127.0.0.1", port), timeout=0.5).close()
            return proc, endpoint
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                stop(proc)
                raise AssertionError(f"the bridge did not listen on {endpoint}: {proc.stderr.read()[-3000:]}")
            time.sleep(0.05)


def stop(proc):
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def scenario(tmp_path, name, jx=0.01, step_at=None, step_to=None, excite=True):
    text = f'[scenario]\nduration_s = 1e6\n[plant]\njx_kg_m2 = {jx}\n'
    if step_at is not None:
        text += f'[[events]]\nt_s = {step_at}\ntype = "inertia"\njx_kg_m2 = {step_to}\n'
    text += '[firmware.params]\nVEH_ARM_START = 1\n' + ('REF_MODE = 2\n' if excite else '')
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    return f


def test_inertia_samples_follow_the_step_with_sim_time_and_no_gaps(tmp_path):
    v = start_vehicle(scenario(tmp_path, "z1", step_at=6.0, step_to=0.03), tmp_path, "--speed", "2")
    bridge, endpoint = start_bridge([v])
    sub = Subscriber(endpoint, "quadsitl/*/inertia")
    try:
        sub.wait("quadsitl/1/inertia", lambda d: d["time_s"] > 10.0 and abs(d["jx"] / 0.03 - 1) < 0.05)
    finally:
        sub.close()
        stop(bridge)
        v.stop()
    samples = sub.of("quadsitl/1/inertia")
    t = [d["time_s"] for d in samples]
    steps = [round(b - a, 3) for a, b in zip(t, t[1:])]
    assert len(samples) > 20 and all(s == pytest.approx(0.2) for s in steps), steps    # 5 Hz, no gaps
    before = [d["jx"] for d in samples if 4.0 < d["time_s"] < 6.0]
    assert before and all(abs(j / 0.01 - 1) < 0.05 for j in before)
    assert samples[-1]["mode"] == "fixed" and set(samples[-1]) >= {"sysid", "time_s", "jx", "jy", "mode", "converged"}


def test_three_vehicles_publish_their_own_estimates(tmp_path):
    inertias = {1: 0.01, 2: 0.02, 3: 0.03}
    scens = [str(scenario(tmp_path, f"v{k}", jx=j)) for k, j in inertias.items()]
    cmd_extra = ["--instances", "3"] + [x for s in scens for x in ("--scenario", s)] + ["--speed", "2"]
    from gcs_fixtures import Vehicle
    gcs, api, fw_gcs, fw_api = (free_port_block(3) for _ in range(4))
    plant = free_port_block(3, tcp=True)
    proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "up", *cmd_extra, "--log-dir", str(tmp_path),
                             "--gcs-remote-port", str(gcs), "--api-remote-port", str(api), "--gcs-port", str(fw_gcs),
                             "--api-port", str(fw_api), "--plant-port", str(plant)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    fleet = [Vehicle(proc, gcs + k, api + k, fw_gcs + k) for k in range(3)]
    bridge, endpoint = start_bridge(fleet)
    sub = Subscriber(endpoint, "quadsitl/*/inertia")
    try:
        for sysid, j in inertias.items():
            sub.wait(f"quadsitl/{sysid}/inertia", lambda d, j=j: d["time_s"] > 3 and abs(d["jx"] / j - 1) < 0.03)
    finally:
        sub.close()
        stop(bridge)
        fleet[0].stop()
    keys = {k for k, _ in sub.samples}
    assert keys == {"quadsitl/1/inertia", "quadsitl/2/inertia", "quadsitl/3/inertia"}


def free_port_block(n, tcp=False):
    """A base port with n consecutive free loopback ports (fleets offset ports by instance)."""
    import random
    import socket
    kind = socket.SOCK_STREAM if tcp else socket.SOCK_DGRAM
    for _ in range(200):
        base = random.randint(20000, 60000)
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, kind)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no block of free ports")


def test_vehicle_loss_and_return_late_subscriber_and_bad_setpoints(tmp_path):
    scen = scenario(tmp_path, "rb", excite=False)
    v = start_vehicle(scen, tmp_path)
    bridge, endpoint = start_bridge([v], "--setpoints")
    try:
        time.sleep(3.0)
        sub = Subscriber(endpoint)                     # joins late: samples still arrive
        try:
            sub.wait("quadsitl/1/attitude", lambda d: "roll_deg" in d, timeout=10)
            sub.wait("quadsitl/1/motors", lambda d: len(d["omega_rad_s"]) == 4, timeout=10)
            sub.wait("quadsitl/1/status", lambda d: d["link"] == "up" and d["armed"], timeout=10)
            # reverse path: malformed and invalid setpoints are rejected and counted
            for bad in ("{not json", json.dumps([1, 2]), json.dumps({"roll_deg": "ten"}),
                        json.dumps({"roll_deg": 60.0}), json.dumps({"thrust": 3}), json.dumps({"rol_deg": 1})):
                sub.put("quadsitl/1/setpoint", bad)
            st = sub.wait("quadsitl/bridge/status", lambda d: d["setpoints_rejected"] >= 6, timeout=10)
            assert st["setpoints_forwarded"] == 0
            # a valid stream is forwarded as SET_ATTITUDE_TARGET and flies in OFFBOARD
            conn = gcs_connection(v)
            stream = threading.Event()

            def pump():
                while not stream.is_set():
                    sub.put("quadsitl/1/setpoint", json.dumps({"roll_deg": 6.0, "thrust": 0.5}))
                    time.sleep(0.05)
            th = threading.Thread(target=pump, daemon=True)
            th.start()
            time.sleep(0.5)
            conn.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
            assert wait_for(conn, "COMMAND_ACK", lambda m: m.command == 176).result == 0
            time.sleep(1.5)
            while conn.recv_match(blocking=False):
                pass
            roll = math.degrees(wait_for(conn, "ATTITUDE").roll)
            stream.set()
            th.join()
            conn.close()
            assert roll == pytest.approx(6.0, abs=0.5)
            st = sub.wait("quadsitl/bridge/status", lambda d: d["setpoints_forwarded"] > 10, timeout=5)
            assert st["setpoints_rejected"] == 6
            # the vehicle disappears and comes back on the same ports
            gcs, api, fw = v.gcs_port, v.api_port, v.fw_gcs_port
            v.stop()
            sub.wait("quadsitl/1/status", lambda d: d["link"] == "lost", timeout=10)
            from gcs_fixtures import Vehicle
            proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "up", "--scenario", str(scen), "--log-dir",
                                     str(tmp_path), "--gcs-remote-port", str(gcs), "--api-remote-port", str(api),
                                     "--gcs-port", str(fw), "--api-port", str(free_port()),
                                     "--plant-port", str(free_port(__import__("socket").SOCK_STREAM))],
                                    cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            v = Vehicle(proc, gcs, api, fw)
            n_before = len(sub.of("quadsitl/1/inertia"))
            sub.wait("quadsitl/1/status", lambda d: d["link"] == "up" and d["time_s"] < 5, timeout=20)
            deadline = time.monotonic() + 10
            while len(sub.of("quadsitl/1/inertia")) <= n_before + 3 and time.monotonic() < deadline:
                time.sleep(0.1)
            assert len(sub.of("quadsitl/1/inertia")) > n_before + 3
        finally:
            sub.close()
    finally:
        stop(bridge)
        v.stop()


def test_bridge_checks_setpoints_against_the_vehicles_own_limits(tmp_path):
    """SP_TILT_MAX=10 on the vehicle: the bridge reads it, rejects 20 deg, forwards 5 deg, and follows a PARAM_SET."""
    v = start_vehicle(scenario(tmp_path, "lim", excite=False), tmp_path, "--param", "SP_TILT_MAX=10")
    bridge, endpoint = start_bridge([v], "--setpoints")
    sub = Subscriber(endpoint, "quadsitl/bridge/status")
    key, status = "quadsitl/1/setpoint", "quadsitl/bridge/status"
    try:
        st = sub.wait(status, lambda d: d.get("limits", {}).get("1", {}).get("from_vehicle"), timeout=15)
        assert st["limits"]["1"]["SP_TILT_MAX"] == 10.0 and st["limits"]["1"]["SP_YAWR_MAX"] == 90.0
        sub.put(key, json.dumps({"roll_deg": 20.0}))
        st = sub.wait(status, lambda d: d["setpoints_rejected"] == 1, timeout=5)
        assert "SP_TILT_MAX 10" in st["last_rejection"] and st["setpoints_forwarded"] == 0
        sub.put(key, json.dumps({"roll_deg": 5.0}))
        sub.wait(status, lambda d: d["setpoints_forwarded"] == 1 and d["setpoints_rejected"] == 1, timeout=5)
        conn = gcs_connection(v)                         # a GCS raises the limit: the vehicle broadcasts PARAM_VALUE
        conn.mav.param_set_send(1, 1, b"SP_TILT_MAX", 25.0, 9)    # MAV_PARAM_TYPE_REAL32
        conn.close()
        sub.wait(status, lambda d: d.get("limits", {}).get("1", {}).get("SP_TILT_MAX") == 25.0, timeout=5)
        sub.put(key, json.dumps({"roll_deg": 20.0}))
        sub.wait(status, lambda d: d["setpoints_forwarded"] == 2 and d["setpoints_rejected"] == 1, timeout=5)
    finally:
        sub.close()
        stop(bridge)
        v.stop()

def test_router_mode_and_watch_zenoh(tmp_path):
    """The bridge as a zenoh router, a client subscriber, and `quadsitl watch --zenoh` (all on loopback)."""
    v = start_vehicle(scenario(tmp_path, "rt"), tmp_path, "--speed", "2")
    bridge, endpoint = start_bridge([v], "--zenoh-mode", "router")
    try:
        from gcs_tools.bridge import zenoh_config
        got = []
        session = zenoh.open(zenoh_config("client", [], [endpoint]))
        sub = session.declare_subscriber("quadsitl/1/inertia", lambda s: got.append(json.loads(s.payload.to_string())))
        deadline = time.monotonic() + 20
        while not got and time.monotonic() < deadline:
            time.sleep(0.1)
        sub.undeclare()
        session.close()
        assert got and got[0]["sysid"] == 1
        res = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "watch", "--zenoh", "--zenoh-connect", endpoint,
                              "--for", "3", "--period", "1"], capture_output=True, text=True, cwd=ROOT, timeout=60)
        assert res.returncode == 0 and "vehicle 1:" in res.stdout and "Jx_hat" in res.stdout
    finally:
        stop(bridge)
        v.stop()


def test_a_vehicle_that_dies_is_reported_and_the_others_keep_flying(tmp_path):
    log = tmp_path / "f.tlog"
    proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "run", "default", "--instances", "2", "--realtime",
                             "--duration", "6", "--log", str(log), "--progress-s", "1e9"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while not (tmp_path / "f-2.tlog").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)
        pids = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
        plants = [p for p in pids if "sitl_plant.main" in open(f"/proc/{p}/cmdline").read().replace("\0", " ")]
        assert len(plants) == 2
        os_kill = __import__("os").kill
        os_kill(int(plants[0]), 9)                         # vehicle 1's plant dies
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1
    assert "vehicle 1: plant exited with code" in err and "the others keep flying" in err
    from gcs_tools.logread import read_log
    assert read_log(tmp_path / "f-2.tlog").t[-1] >= 5.9          # vehicle 2 flew to the end
