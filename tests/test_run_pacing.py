"""`quadsitl run` in real time says when the machine did not keep real time, before its verdict.

The decision is pure (``gcs_tools.run.real_time_note`` on each plant's samples and late commands);
a flight whose firmware is stopped for a while shows it end to end, with the plant's own counts.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from gcs_tools.run import LATE_FRACTION_KEPT, PlantPacing, real_time_note

from conftest import ROOT, SCENARIOS, ensure_stopped


def test_a_run_that_kept_real_time_gets_no_note():
    assert real_time_note([PlantPacing(2000, 0)], 1, 2) is None
    at_bound = round(LATE_FRACTION_KEPT * 2000)
    assert real_time_note([PlantPacing(2000, at_bound), PlantPacing(2000, 0)], 1, 2) is None
    assert real_time_note([], 1, 2) is None
    assert real_time_note([PlantPacing(0, 0)], 1, 2) is None


def test_one_vehicle_over_the_bound_is_enough_and_the_note_names_the_worst():
    fleet = [PlantPacing(2000, 3), PlantPacing(2000, 21), PlantPacing(1000, 400)]
    note = real_time_note(fleet, 5, 2)
    assert note is not None
    assert "the plants had no command in time for 424 of 5000 samples (8.5 %" in note
    assert "worst vehicle 7: 40.0 %" in note           # the third of vehicles 5, 6, 7
    assert "3 vehicles" in note and "2 cores here" in note
    assert real_time_note([PlantPacing(2000, 0), PlantPacing(2000, 21)], 1, 2) is not None   # 1.05 %


def test_a_single_vehicle_note_names_no_worst():
    note = real_time_note([PlantPacing(300, 30)], 1, 2)
    assert note is not None and "the plant had no command in time for 30 of 300 samples (10.0 %)" in note
    assert "worst" not in note and "1 vehicle the CPU" in note


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in out]


@pytest.mark.realtime
def test_a_stopped_firmware_makes_run_say_real_time_was_not_kept(tmp_path):
    """The firmware frozen for 0.4 s in a 3 s real-time flight: the plant counts the commands that came
    after their period (its "done:" line), and run prints the note with exactly those counts, read from
    the stats the plant wrote into a directory of the run's own (no --plant-stats), which is gone
    afterwards."""
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    cmd = [sys.executable, "-m", "gcs_tools.cli", "run", str(SCENARIOS / "fig4.toml"), "--realtime",
           "--duration", "3", "--log", str(tmp_path / "rt.tlog"), "--progress-s", "1000"]
    run = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        fc = None
        plant_argv: list[str] = []
        while fc is None and time.monotonic() < deadline and run.poll() is None:
            for pid in _children(run.pid):
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    argv = f.read().decode().split("\0")
                if "fc_firmware.main" in argv:
                    fc = pid
                elif "sitl_plant.main" in argv:
                    plant_argv = argv
            time.sleep(0.05)
        assert fc is not None, "no firmware started"
        stats = plant_argv[plant_argv.index("--stats") + 1]       # the run's own directory, in TMPDIR
        assert stats.startswith(str(tmp_path / "quadsitl-pacing-")), plant_argv
        time.sleep(1.0)
        os.kill(fc, signal.SIGSTOP)
        time.sleep(0.4)
        os.kill(fc, signal.SIGCONT)
        _, err = run.communicate(timeout=60)
    finally:
        ensure_stopped(run)
    assert run.returncode == 0, err
    done = next(line for line in err.splitlines() if line.startswith("plant: done:"))
    fields = dict(item.split("=", 1) for item in done.removeprefix("plant: done: ").split(", "))
    samples, late = int(fields["samples"]), int(fields["missed_commands"])
    assert late > LATE_FRACTION_KEPT * samples, done          # 0.4 s of 3 s: about 13 %
    note = [line for line in err.splitlines() if "real time not kept" in line]
    assert len(note) == 1, err
    assert f"the plant had no command in time for {late} of {samples} samples" in note[0]
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith("quadsitl-pacing-")]
