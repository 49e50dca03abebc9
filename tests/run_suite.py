"""The test suite as CI runs it: three pytest runs that split the tests not marked ``slow`` by marker.

    python3 tests/run_suite.py [pytest options, e.g. --durations=25]

1. ``lockstep``: the lockstep and synthetic-time tests on both cores (pytest-xdist, ``-n 2 --dist
   loadgroup``: a module's tests that share a module-scoped flight stay on one worker), from start
   to end at a lower priority (``nice``), its output as it comes;
2. ``clients``, beside it: the tests marked ``waits``, four at a time (``--dist loadgroup``).
   Each is a client session (MAVSDK, MAVProxy, DroneKit, pymavlink, the CLI) against its own 1x
   vehicle: lockstep paced at real time (``quadsitl up``), or real time in its own network
   namespace; it mostly waits on the wall clock and its bounds are mission and timeout bounds of
   tens of seconds, not jitter bounds;
3. ``wall-clock``, beside the first once the second is done: the other ``realtime`` tests
   (start-up times, detection windows, floods, stalls) one at a time. Their bounds follow the
   jitter the same run measures, as they must on any loaded runner, and the part beside them
   runs at the lower priority.

The real-time parts never run together, and neither competes with the lockstep part as an
equal. The second's and third's output, which would interleave with the first's, is printed once
the first is done; then a summary line per part. The exit status is the first failing part's (0:
all passed).
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from typing import NamedTuple

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BACKGROUND_NICE = 5      # the lockstep part's niceness: the real-time parts beside it keep their period


class Part(NamedTuple):
    name: str
    marks: str               # pytest -m expression
    options: tuple[str, ...]
    only_marked: str = ""    # collect only the test files that use this marker ("": all of them)


LOCKSTEP = Part("lockstep", "not slow and not realtime and not waits", ("-n", "2", "--dist", "loadgroup"))
CLIENTS = Part("clients", "waits and not slow", ("-n", "4", "--dist", "loadgroup"), only_marked="waits")
WALL_CLOCK = Part("wall-clock", "realtime and not waits and not slow", (), only_marked="realtime")
PARTS = (LOCKSTEP, CLIENTS, WALL_CLOCK)


def files_marked(mark: str) -> list[str]:
    """The test files that use ``pytest.mark.<mark>`` (as a decorator or a module's ``pytestmark``): the
    only ones a part selecting that marker needs to collect. Collecting all of them costs each pytest
    process (each xdist worker too) about 10 s of CPU, mostly imports."""
    tests = os.path.join(ROOT, "tests")
    return sorted(os.path.join("tests", f) for f in os.listdir(tests) if f.startswith("test_") and f.endswith(".py")
                  and f"pytest.mark.{mark}" in open(os.path.join(tests, f), encoding="utf-8").read())


def command(part: Part, extra: list[str]) -> list[str]:
    files = files_marked(part.only_marked) if part.only_marked else []
    return [sys.executable, "-m", "pytest", "-m", part.marks, "-q", *part.options, *extra, *files]


def announce(part: Part, cmd: list[str], note: str = "") -> None:
    print(f"== {part.name}: {' '.join(cmd[1:])}{note}", flush=True)


def background() -> None:
    """In the lockstep part's process (inherited by its workers and their children): a lower priority."""
    os.nice(BACKGROUND_NICE)


def main(extra: list[str]) -> int:
    walls: dict[str, tuple[int, float]] = {}
    t0 = time.monotonic()
    with tempfile.TemporaryFile(mode="w+") as clients_out, tempfile.TemporaryFile(mode="w+") as wall_out:
        cmd = command(LOCKSTEP, extra)
        announce(LOCKSTEP, cmd, f" (nice {BACKGROUND_NICE}; its output as it comes)")
        lockstep = subprocess.Popen(cmd, cwd=ROOT, preexec_fn=background)
        foreground = None
        try:
            for part, out in ((CLIENTS, clients_out), (WALL_CLOCK, wall_out)):
                cmd = command(part, extra)
                announce(part, cmd, f" (beside {LOCKSTEP.name}; its output when it is done)")
                foreground = subprocess.Popen(cmd, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
                walls[part.name] = (foreground.wait(), time.monotonic() - t0)
                print(f"== {part.name}: done", flush=True)
            walls[LOCKSTEP.name] = (lockstep.wait(), time.monotonic() - t0)
        finally:
            for proc in (foreground, lockstep):  # interrupted: the sessions stop their own vehicles
                if proc is not None and proc.poll() is None:
                    proc.terminate()
                    proc.wait()
        for part, out in ((CLIENTS, clients_out), (WALL_CLOCK, wall_out)):
            out.seek(0)
            print(f"== {part.name}'s output", flush=True)
            sys.stdout.write(out.read())
    for part in PARTS:
        rc, wall = walls[part.name]
        print(f"== {part.name}: {'passed' if rc == 0 else f'FAILED (exit {rc})'} after {wall:.0f} s", flush=True)
    return next((walls[part.name][0] for part in PARTS if walls[part.name][0] != 0), 0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
