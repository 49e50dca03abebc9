"""The firmware on peer plants that speak PX4's simulator protocol (the firmware as the TCP client).

* a stand-in of this project's own that serves its physics the way RotorPy does (always runs);
* RotorPy's PX4Multirotor itself, its PX4 SIH quad-X preset (skipped if rotorpy is not installed:
  ``python3 -m pip install --no-deps 'rotorpy==3.0.0'``).

Both on free loopback ports; every process started is stopped.
"""
from __future__ import annotations

import json
import socket
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, SCENARIOS, ensure_stopped
from gcs_tools.logread import read_log
from peer_plant import RotorPyLikePlant


def start_firmware(port: int, scenario, log, *extra: str) -> subprocess.Popen:
    """``quadsitl fc`` connecting to a plant on 127.0.0.1:``port`` (no GCS links), exiting with the link."""
    cmd = [sys.executable, "-m", "gcs_tools.cli", "fc", "--plant", f"127.0.0.1:{port}", "--scenario", str(scenario),
           "--once", "--no-gcs", "--log", str(log), "--progress-s", "1000", *extra]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def step_metrics(d, axis: str, t_step: float, amp_deg: float) -> tuple[float, float, float]:
    """(overshoot %, 2 % settling time s, final error deg) of a step at ``t_step``."""
    x = np.degrees(d[f"{axis}_rad"])
    after = d.t >= t_step
    over = (x[after].max() - amp_deg) / amp_deg * 100.0
    outside = np.nonzero(np.abs(x[after] - amp_deg) > 0.02 * amp_deg)[0]
    settle = d.t[after][outside[-1]] - t_step if len(outside) else 0.0
    return over, settle, x[-1] - amp_deg


@pytest.mark.realtime
def test_firmware_flies_a_plant_that_waits_only_10_ms_per_step(tmp_path):
    """The stand-in steps after 10 ms of wall time with or without an answer (motors stopped), as
    RotorPy does: the firmware answers every sample in time, and the quad-X flies a 5 deg step.
    "In time" is a wall-clock deadline, so the test runs with the realtime ones, alone: beside a
    CPU-bound test run a host can deschedule any process for longer than 10 ms (what a late answer
    then costs: tests/test_stall_rules.py on synthetic time, tests/test_delay_robustness.py in lockstep)."""
    scenario = tmp_path / "peer_step.toml"
    scenario.write_text('[scenario]\nduration_s = 3.0\n[plant]\nairframe = "rotorpy_x"\n'
                        '[firmware.params]\nVEH_ARM_START = 1\nREF_MODE = 1\nREF_AXES = 1\n'
                        'REF_AMP_DEG = 5.0\nREF_START_S = 0.5\n')
    plant = RotorPyLikePlant(scenario, steps=300)
    plant.start()
    log = tmp_path / "peer.tlog"
    fw = start_firmware(plant.port, scenario, log)
    try:
        plant.join(120.0)
        _, err = fw.communicate(timeout=60)
    finally:
        ensure_stopped(fw)
    assert fw.returncode == 0, err[-3000:]
    assert plant.steps_done == 300 and plant.heartbeats >= 3        # at connect and every simulated second
    assert plant.unanswered == 0 and plant.stale == 0, (plant.unanswered, plant.stale)
    d = read_log(log)
    assert len(d.t) == 300
    over, settle, final = step_metrics(d, "roll", 0.5, 5.0)
    print(f"stand-in peer: 5 deg roll step overshoot {over:.2f} %, settling {settle:.2f} s, final {final:+.3f} deg")
    assert over <= 1.5 and settle <= 1.2 and abs(final) < 0.1
    assert np.degrees(np.abs(d["pitch_rad"])).max() < 0.05
    assert "sample spacing" in err      # RotorPy's float time: the firmware reports it once and flies on


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.realtime
def test_firmware_flies_rotorpy_px4_multirotor(tmp_path):
    """RotorPy 3.0.0's PX4Multirotor (1 kg quad-X, PX4 motor order, 50 ms motor lag) hosting the
    firmware with the matching airframe, unmodified (its gyro gives the rates): MIAC self-tunes from
    10 % and the ±5 deg square waves on roll and pitch are tracked. RotorPy waits 10 ms of wall time
    for each answer, so "every step answered" is a wall-clock bound: the test runs alone, with the
    realtime ones (a loaded run once left one step of 400 unanswered; the same flight in lockstep:
    tests/test_rotorpy_flight.py)."""
    pytest.importorskip("rotorpy", reason="rotorpy not installed: python3 -m pip install --no-deps 'rotorpy==3.0.0'")
    from rotorpy.vehicles.px4_sihsim_quadx_params import quad_params     # RotorPy's inertia, for the check

    port, duration = _free_port(), 4.0
    stats = tmp_path / "rotorpy.json"
    peer = subprocess.Popen([sys.executable, "-m", "gcs_tools.rotorpy_peer", "--port", str(port), "--duration",
                             str(duration), "--stats", str(stats)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = tmp_path / "rotorpy.tlog"
    # RotorPy's HIL_STATE_QUATERNION rates are FLU: the body rates from its HIL_SENSOR gyro (FRD)
    fw = start_firmware(port, SCENARIOS / "rotorpy_x_fig7.toml", log, "--param", "EST_RATES_SRC=1")
    try:
        _, peer_err = peer.communicate(timeout=300)
        _, err = fw.communicate(timeout=60)
    finally:
        ensure_stopped(peer, fw)
    assert peer.returncode == 0, peer_err[-3000:]
    assert fw.returncode == 0, err[-3000:]
    s = json.loads(stats.read_text())
    print("rotorpy:", s)
    assert s["steps"] == round(duration / 0.01) and s["unanswered"] == 0 and s["stale_answers"] == 0
    assert abs(s["final_altitude_m"] - 2.0) < 0.1                     # it hovered where it started
    d = read_log(log)
    for axis, j_true in (("roll", quad_params["Ixx"]), ("pitch", quad_params["Iyy"])):
        j_hat = d[f"{axis}_j_hat"][-1]
        print(f"rotorpy: {axis} J_hat {j_hat:.5f} (true {j_true})")
        assert abs(j_hat - j_true) / j_true < 0.05
        x, ref = np.degrees(d[f"{axis}_rad"]), np.degrees(d[f"{axis}_ref_rad"])
        assert np.abs(x).max() < 7.0                                   # no flip: within the square wave
        settled = (d.t % 1.0 > 0.8) & (d.t > 1.0)                     # the end of each half period
        assert np.abs(x - ref)[settled].max() < 1.0
