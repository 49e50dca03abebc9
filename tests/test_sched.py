"""Real-time scheduling of a vehicle paced to the wall clock (simlink.sched): which runs ask for
SCHED_FIFO, what a process gets where it is not permitted, and that the launchers pass it on."""
from __future__ import annotations

import argparse
import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_tools import run as run_mod
from gcs_tools import up as up_mod
from sitl_plant import scenario as scenario_mod
from simlink import sched

from conftest import ROOT, SCENARIOS


@pytest.mark.parametrize("choice, paced, instances, wanted", [
    ("auto", True, 1, True),          # one vehicle on the wall clock: it sleeps most of each period
    ("auto", False, 1, False),        # unpaced lockstep takes every core it is given
    ("auto", True, 2, False),         # a fleet may need more cores than there are
    ("auto", True, 16, False),
    ("fifo", False, 1, True),
    ("fifo", True, 16, True),
    ("normal", True, 1, False),
])
def test_which_runs_ask_for_sched_fifo(choice, paced, instances, wanted):
    assert sched.fifo_wanted(choice, paced, instances) is wanted


def test_an_unknown_choice_is_an_error():
    with pytest.raises(ValueError, match="--sched 'rt'"):
        sched.fifo_wanted("rt", True, 1)


@pytest.mark.parametrize("error, policy, says", [
    (PermissionError(errno.EPERM, "Operation not permitted"), "normal", "not permitted"),
    (OSError(errno.EINVAL, "Invalid argument"), "normal", "refused: Invalid argument"),
    (None, "fifo", "SCHED_FIFO, priority 1"),
])
def test_enter_falls_back_to_the_normal_scheduler_as_px4_does(monkeypatch, error, policy, says):
    calls = []

    def setscheduler(pid, pol, param):
        calls.append((pid, pol, param.sched_priority))
        if error is not None:
            raise error
    monkeypatch.setattr(os, "sched_setscheduler", setscheduler)
    got = sched.enter()
    assert (got.policy, says in got.text()) == (policy, True), got
    assert calls == [(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, sched.FIFO_PRIORITY)]


def test_enter_on_a_system_without_sched_fifo(monkeypatch):
    monkeypatch.delattr(os, "SCHED_FIFO")
    assert sched.enter() == sched.Scheduling("normal", "normal (this system has no SCHED_FIFO)")


PROBE = """
import os, sys
from simlink import sched
got = sched.enter()
pid = os.fork()
if pid == 0:
    os._exit(0 if os.sched_getscheduler(0) == os.SCHED_OTHER else 1)
child_normal = os.waitpid(pid, 0)[1] == 0
print(got.policy, os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO, child_normal)
"""


def test_enter_in_a_process_of_its_own():
    """Where this machine permits it, the process runs under SCHED_FIFO and its children do not;
    where not, it runs on under the normal scheduler."""
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    policy, is_fifo, child_normal = out.stdout.split()
    assert (is_fifo, child_normal) == (str(policy == "fifo"), "True")


def _parsed(add_arguments, argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser()
    add_arguments(ap)
    return ap.parse_args(argv)


@pytest.mark.parametrize("argv, fifo", [
    (["default", "--realtime"], True),
    (["default"], False),                                   # unpaced lockstep
    (["default", "--realtime", "--instances", "2"], False),
    (["default", "--realtime", "--sched", "normal"], False),
    (["default", "--sched", "fifo"], True),
])
def test_run_passes_sched_fifo_to_both_processes(argv, fifo, tmp_path):
    a = _parsed(run_mod.add_arguments, [*argv, "--log", str(tmp_path / "run.tlog")])
    path = SCENARIOS / "default.toml"
    v = run_mod.Run(a).vehicle(path, scenario_mod.load(path))
    assert ("--sched-fifo" in v.plant, "--sched-fifo" in v.firmware("127.0.0.1:4560")) == (fifo, fifo)


@pytest.mark.parametrize("argv, fifo", [
    ([], True),                                             # paced lockstep at 1x, as Gazebo paces PX4
    (["--realtime"], True),
    (["--speed", "0"], False),                              # as fast as possible
    (["--instances", "4"], False),
    (["--instances", "4", "--sched", "fifo"], True),
])
def test_up_passes_sched_fifo_to_both_processes(argv, fifo, tmp_path):
    a = _parsed(up_mod.add_arguments, [*argv, "--log-dir", str(tmp_path)])
    v = up_mod.vehicle_argv(a, Path(SCENARIOS / "hover.toml"), 0)
    assert ("--sched-fifo" in v.plant, "--sched-fifo" in v.firmware("127.0.0.1:4560")) == (fifo, fifo)


def test_inprocess_refuses_sched_fifo(tmp_path, capsys):
    a = _parsed(run_mod.add_arguments, ["default", "--inprocess", "--sched", "fifo", "--log", str(tmp_path / "x.tlog")])
    path = SCENARIOS / "default.toml"
    rc, _ = run_mod.run_inprocess(a, path, scenario_mod.load(path))
    assert rc == 2 and "--sched fifo" in capsys.readouterr().err
