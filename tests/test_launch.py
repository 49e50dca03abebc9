"""Launching: `quadsitl run` / `quadsitl up` refuse a bad --param before any process starts, and
notice a child that dies while they wait for it (no 60 s accept timeout)."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from conftest import ROOT

BOUND_S = 5.0          # the least bound: the checks take well under a second on an idle machine
HANG_S = 60.0          # the old hang (the plant's accept timeout) the bounds must tell apart
STARTUPS_PER_BOUND = 4  # a refusal at once: a few start-ups of the command line, as measured in this run


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loopback_ports() -> list[str]:
    """Free GCS ports, so a (wrongly) started vehicle never talks to anybody else's tests."""
    return ["--gcs-port", "0", "--api-port", "0", "--gcs-remote-port", str(free_udp_port()),
            "--api-remote-port", str(free_udp_port())]


def quadsitl(*argv: str, cwd=ROOT, timeout: float = 30.0) -> tuple[int | None, str, float]:
    """(exit code or None if it had to be killed, stderr, wall seconds); nothing is left running."""
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", *argv], cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout)
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate()
        rc = None
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)         # children of a run that went wrong
        except ProcessLookupError:
            pass
    return rc, err, time.monotonic() - t0


def at_once_s(startup_s: float) -> float:
    """The wall-clock bound of "at once" given the command line's start-up measured now (a loaded
    machine starts slower): a few start-ups, at least :data:`BOUND_S`, always well below the hang."""
    return min(max(BOUND_S, STARTUPS_PER_BOUND * startup_s), HANG_S / 4)


def test_the_bound_follows_the_start_up_and_stays_below_the_hang():
    assert at_once_s(0.3) == BOUND_S
    assert at_once_s(2.0) == 8.0
    assert at_once_s(40.0) == HANG_S / 4 < HANG_S


@pytest.fixture(scope="module")
def bound_s() -> float:
    """:func:`at_once_s` of the start-up of ``quadsitl run --help`` (the same imports), the quicker of two."""
    return at_once_s(min(quadsitl("run", "--help")[2] for _ in range(2)))


def command(kind: str, *extra: str) -> list[str]:
    if kind == "run":
        return ["run", "fig4", "--log", os.devnull, "--progress-s", "1000", *extra]
    return ["up", "--plant-port", "0", *extra]           # logs in ./logs (the test's tmp dir)


BAD_PARAMS = [
    ("BOGUS=1", ["BOGUS", "unknown parameter"]),
    ("ATT_POLE=1.5", ["ATT_POLE", "outside allowed range [0, 0.999]"]),
    ("VEH_PERIOD_US=5000.5", ["VEH_PERIOD_US", "expected an integer"]),
    ("ATT_POLE=fast", ["ATT_POLE", "not a number"]),
    ("ATT_POLE", ["ATT_POLE", "NAME=VALUE"]),
]


@pytest.mark.realtime
@pytest.mark.parametrize("kind", ["run", "up"])
@pytest.mark.parametrize("param,expected", BAD_PARAMS, ids=[p for p, _ in BAD_PARAMS])
def test_bad_param_exits_2_at_once_naming_it(tmp_path, kind, param, expected, bound_s):
    rc, err, wall = quadsitl(*command(kind, "--param", param, *loopback_ports()), cwd=tmp_path)
    assert rc == 2, err
    assert wall < bound_s, f"{wall:.1f} s (bound {bound_s:.1f} s)"
    assert "--param" in err
    for text in expected:
        assert text in err, err
    assert "plant:" not in err and "fc:" not in err        # no process was started
    assert not (tmp_path / "logs").exists()


def test_param_checked_after_the_scenario_and_accepted_when_valid(tmp_path):
    from gcs_tools.run import ConfigError, validate
    from sitl_plant.scenario import ScenarioError
    path = ROOT / "sitl_plant" / "scenarios" / "fig4.toml"
    validate(path, ["att_pole=0.5", "VEH_PERIOD_US=10000", "REF_MODE=0"])   # names as the firmware reads them
    with pytest.raises(ConfigError, match=r"--param 'VEH_PERIOD_US=5000\.5': VEH_PERIOD_US: expected an integer"):
        validate(path, ["VEH_PERIOD_US=5000.5"])
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant]\nnope = 1\n")
    with pytest.raises(ScenarioError, match="nope"):
        validate(bad, ["ATT_POLE=0.5"])


@pytest.mark.realtime
@pytest.mark.parametrize("kind", ["run", "up"])
def test_firmware_dying_at_start_fails_at_once(tmp_path, kind):
    """The firmware cannot open its GCS link (port taken) and exits 3: reported at once, plant stopped."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        extra = ["--gcs-port", str(port), "--api-port", "0", "--gcs-remote-port", str(free_udp_port()),
                 "--api-remote-port", str(free_udp_port())]
        if kind == "run":
            extra.append("--gcs")
        rc, err, wall = quadsitl(*command(kind, *extra), cwd=tmp_path, timeout=90)
    assert rc == 1, err
    assert wall < HANG_S / 4, f"{wall:.1f} s"    # not the plant's 60 s accept timeout
    assert "firmware exited with code 3" in err, err
    assert "Traceback" not in err


def _child(code: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)


@pytest.mark.realtime
def test_waiting_for_the_plant_notices_a_dead_firmware(bound_s):
    from gcs_tools.run import ChildFailed, ChildLines, wait_for_line
    plant = _child("import time; print('LISTENING 127.0.0.1:1', flush=True); time.sleep(60)")
    fc = subprocess.Popen([sys.executable, "-c", "import sys; sys.exit(3)"])
    try:
        lines = ChildLines(plant.stdout)
        assert wait_for_line(lines, "LISTENING", [("plant", plant)], timeout_s=30).split()[1] == "127.0.0.1:1"
        t0 = time.monotonic()
        with pytest.raises(ChildFailed, match="firmware exited with code 3") as info:
            wait_for_line(lines, "CONNECTED", [("plant", plant), ("firmware", fc)], timeout_s=30)
        assert time.monotonic() - t0 < bound_s
        assert "CONNECTED" in str(info.value) or "connect" in str(info.value)
        assert plant.poll() is None                   # the caller stops the survivors
    finally:
        for p in (plant, fc):
            p.kill()
            p.wait()


def test_waiting_for_the_plant_returns_its_line_and_reports_its_death():
    from gcs_tools.run import ChildFailed, ChildLines, wait_for_line
    plant = _child("import time; time.sleep(0.3); print('noise'); print('CONNECTED a:b', flush=True); time.sleep(60)")
    fc = _child("import time; time.sleep(60)")
    dead = _child("import sys; print('LISTEN', flush=True); sys.exit(5)")
    try:
        line = wait_for_line(ChildLines(plant.stdout), "CONNECTED", [("plant", plant), ("firmware", fc)], timeout_s=30)
        assert line.strip() == "CONNECTED a:b"
        with pytest.raises(ChildFailed, match="plant exited with code 5"):
            wait_for_line(ChildLines(dead.stdout), "LISTENING", [("plant", dead)], timeout_s=30)
        with pytest.raises(ChildFailed, match="within 0.2 s"):          # a child alive but silent: a bound
            wait_for_line(ChildLines(fc.stdout), "LISTENING", [("firmware", fc)], timeout_s=0.2)
    finally:
        for p in (plant, fc, dead):
            p.kill()
            p.wait()


class FlushedText:
    """A text stream that keeps what had been flushed (all a pipe's reader would see)."""

    def __init__(self) -> None:
        self.written, self.flushed = "", ""

    def write(self, text: str) -> int:
        self.written += text
        return len(text)

    def flush(self) -> None:
        self.flushed = self.written


def _flushed(out: FlushedText, text: str, guard_s: float = 30.0) -> bool:
    deadline = time.monotonic() + guard_s              # a hang guard: the lines come in milliseconds
    while text not in out.flushed and time.monotonic() < deadline:
        time.sleep(0.01)
    return text in out.flushed


def test_a_childs_lines_pass_on_as_they_come_also_into_a_pipe():
    """What ``run`` and ``up`` pass on of a child's stdout reaches their own at once, not when a pipe's
    buffer fills (a CI log, ``| tee``): the lines queued until the release, and each later one."""
    from gcs_tools.run import ChildLines
    child = subprocess.Popen([sys.executable, "-c", "import sys; print('READY'); print('queued', flush=True); "
                              "sys.stdin.readline(); print('t=   1.00 s', flush=True); sys.stdin.readline()"],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert child.stdin is not None
    try:
        lines = ChildLines(child.stdout)
        assert lines.get(30) == "READY\n"
        out = FlushedText()
        lines.release(out)                                  # type: ignore[arg-type]
        assert _flushed(out, "queued\n")
        child.stdin.write("go\n")
        child.stdin.flush()
        assert _flushed(out, "queued\nt=   1.00 s\n")      # the child still running: no end-of-file flush
    finally:
        child.kill()
        child.wait()


def test_sigterm_to_the_process_group_stops_everything_cleanly(tmp_path):
    """`kill -- -PGID` (service managers, CI runners): every process gets SIGTERM at once, and the
    launcher's own stop must not cut the children's closing short."""
    import re
    import threading
    proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "run", "default", "--duration", "200",
                             "--log", str(tmp_path / "x.tlog"), "--progress-s", "1000"], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    lines: list[str] = []
    flown = threading.Event()

    def read():
        for line in proc.stderr:
            lines.append(line)
            m = re.match(r"plant: t=(\d+\.\d) s", line)
            if m and float(m.group(1)) >= 20.0:
                flown.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert flown.wait(120), "".join(lines[-20:])
        os.killpg(proc.pid, signal.SIGTERM)
        rc = proc.wait(timeout=60)
        reader.join(10)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    err = "".join(lines)
    assert "Traceback" not in err, err[-3000:]
    assert rc == 130, err[-3000:]                                 # docs/running.md: 130 interrupted
    assert len(re.findall(r"^fc: done: ", err, re.M)) == 1, err[-3000:]
    assert len(re.findall(r"^plant: done: ", err, re.M)) == 1, err[-3000:]
    assert re.search(r"^quadsitl: stopped: plant exit 0, firmware exit 0$", err, re.M), err[-3000:]
