"""A fleet starts flying together: the plant's start gate, the supervisor's boot, a firmware held calmly."""
from __future__ import annotations

import io
import json
import socket
import subprocess
import sys
import time

import pytest

from conftest import ROOT, SCENARIOS, ensure_stopped
from gcs_tools.logread import read_log
from sitl_plant import scenario
from sitl_plant.start_gate import hold

HOLD_S = 1.5            # the firmware held at a real-time plant's gate: longer than COM_PLANT_LOSS_T (1 s)


def test_the_start_gate_opens_at_go_and_reports_other_lines():
    said: list[str] = []
    assert hold(io.StringIO("hello\nGO\nafter\n"), said.append)
    assert len(said) == 1 and "ignored 'hello'" in said[0]


def test_the_start_gate_stops_when_stdin_closes_first():
    said: list[str] = []
    assert not hold(io.StringIO("nonsense\n"), said.append)
    assert "stdin closed before GO" in said[-1]


def _plant(*extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-u", "-m", "sitl_plant.main", str(SCENARIOS / "default.toml"),
                             "--port", "0", "--start-gate", *extra], cwd=ROOT, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _line(proc: subprocess.Popen, prefix: str) -> str:
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.startswith(prefix), line
    return line.split()[1]


def test_a_held_plant_sends_nothing_and_stops_cleanly_when_its_supervisor_is_gone():
    plant = _plant()
    try:
        host, _, port = _line(plant, "LISTENING").rpartition(":")
        with socket.create_connection((host, int(port)), timeout=10) as fw:
            _line(plant, "CONNECTED")
            assert plant.stdin is not None
            plant.stdin.close()                                  # the supervisor died before GO
            plant.wait(timeout=30)
            assert plant.stderr is not None
            err = plant.stderr.read()
            fw.settimeout(5)
            assert fw.recv(4096) == b""                          # closed without a single sample
    finally:
        ensure_stopped(plant)
    assert plant.returncode == 6 and "stdin closed before GO" in err, err


def test_a_lockstep_fleet_is_built_before_any_vehicle_flies(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "run", "default", "--instances", "2",
                           "--duration", "2", "--log", str(tmp_path / "f.tlog"), "--progress-s", "1"],
                          cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=300)
    out = proc.stdout.splitlines()
    assert proc.returncode == 0, proc.stdout[-3000:]
    held = [k for k, ln in enumerate(out) if "held at the start gate" in ln]
    built = [k for k, ln in enumerate(out) if ln.startswith("quadsitl: 2 vehicles built in")]
    flying = [k for k, ln in enumerate(out) if "GO: the clock starts" in ln or "real-time factor" in ln
              or "armed" in ln]
    assert len(held) == 2 and len(built) == 1 and flying, proc.stdout[-3000:]
    assert max(held) < min(flying)                # both connected and held before either plant sent a sample
    period_ms = scenario.load(SCENARIOS / "default.toml").sample_period_us / 1e3
    phases = sorted(ln.rsplit("(", 1)[1] for ln in out if "GO: the clock starts" in ln)
    assert phases == [f"{0:.2f} ms after GO)", f"{period_ms / 2:.2f} ms after GO)"]    # spread over the period
    for k in (1, 2):
        assert read_log(tmp_path / f"f-{k}.tlog").t[-1] >= 1.98      # both vehicles flew the whole flight
    status = [ln for ln in out if "Jx_hat=" in ln]               # the firmwares' status lines, interleaved
    for k in (1, 2):                                             # each names its vehicle: t = 0, 1 s (2 s: the end)
        assert sum(ln.startswith(f"vehicle {k}: t=") for ln in status) >= 2, status
    assert all(ln.startswith(("vehicle 1: t=", "vehicle 2: t=")) for ln in status), status
    for who in ("fc", "plant"):                                  # and so do their closing lines
        done = sorted(ln.split(",")[0] for ln in out if ln.startswith(f"{who}: done: "))
        assert done == [f"{who}: done: vehicle=1", f"{who}: done: vehicle=2"], done


@pytest.mark.realtime
def test_a_firmware_held_at_a_real_time_plant_neither_stalls_nor_fails_safe_and_flies_after_go(tmp_path):
    duration_s = 2.0
    plant = _plant("--realtime", "--duration", str(duration_s), "--stats", str(tmp_path / "p.json"))
    fc = None
    try:
        address = _line(plant, "LISTENING")
        fc = subprocess.Popen([sys.executable, "-u", "-m", "fc_firmware.main", "--plant", address, "--scenario",
                               str(SCENARIOS / "default.toml"), "--realtime", "--once", "--no-gcs", "--progress-s",
                               "1e9", "--log", str(tmp_path / "f.tlog")], cwd=ROOT, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True)
        _line(plant, "CONNECTED")
        time.sleep(HOLD_S)                                   # held longer than COM_PLANT_LOSS_T
        assert plant.stdin is not None
        plant.stdin.write("GO\n")
        plant.stdin.close()
        plant.wait(timeout=60)
        _, fc_err = fc.communicate(timeout=30)
    finally:
        ensure_stopped(plant, *([fc] if fc else []))
    assert plant.returncode == 0 and fc.returncode == 0, fc_err[-2000:]
    held = fc_err[:fc_err.index("s: armed")]            # the default scenario arms at its first sample
    assert "no plant sample for" not in held, held                        # the wait was no stall
    assert "lost" not in fc_err and "failsafe" not in fc_err, fc_err[-2000:]    # nor a loss, then or after GO
    assert read_log(tmp_path / "f.tlog").t[-1] >= duration_s - 0.02       # flew after GO to the end
    stats = json.loads((tmp_path / "p.json").read_text())
    assert stats["wall_s"] < duration_s + HOLD_S / 2        # the plant's clock started at GO, not at the connection


@pytest.mark.parametrize("command", ["run", "up"])
@pytest.mark.parametrize("instances", [1, 3])
def test_a_fleets_plants_and_firmwares_are_told_to_name_their_vehicle(tmp_path, command, instances):
    """Several vehicles print into one output: each plant and firmware of a fleet names its vehicle
    (``--name-vehicle``, with the plant's own instance); a vehicle alone does not."""
    import argparse
    from gcs_tools import run as run_mod, up as up_mod
    ap = argparse.ArgumentParser()
    path = SCENARIOS / "default.toml"
    if command == "run":
        run_mod.add_arguments(ap)
        a = ap.parse_args(["default", "--instances", str(instances), "--log", str(tmp_path / "r.tlog")])
        vehicles = [run_mod.Run(a).vehicle(path, scenario.load(path), k) for k in range(instances)]
    else:
        up_mod.add_arguments(ap)
        a = ap.parse_args(["--instances", str(instances), "--log-dir", str(tmp_path)])
        vehicles = [up_mod.vehicle_argv(a, path, k) for k in range(instances)]
    for k, v in enumerate(vehicles):
        fw = v.firmware("127.0.0.1:4560")
        assert ("--name-vehicle" in v.plant, "--name-vehicle" in fw) == (instances > 1, instances > 1), (v.plant, fw)
        assert v.plant[v.plant.index("--instance") + 1] == fw[fw.index("--instance") + 1] == str(k)

