"""The test suite as CI runs it: three pytest runs that split the tests not marked ``slow`` by marker.

    python3 tests/run_suite.py [pytest options, e.g. --durations=25]

1. ``lockstep``: the lockstep and synthetic-time tests on both cores (pytest-xdist, ``-n 2 --dist
   loadgroup``: a module's tests that share a module-scoped flight stay on one worker);
2. ``clients``, at the same time: the tests marked ``waits``, four at a time (``--dist loadgroup``).
   Each is a client session (MAVSDK, MAVProxy, DroneKit, pymavlink, the CLI) against its own 1x
   vehicle: lockstep paced at real time (``quadsitl up``), or real time in its own network
   namespace; it mostly waits on the wall clock and its bounds are mission and timeout bounds of
   tens of seconds, not jitter bounds, so it runs beside the CPU-bound first part. The first part
   runs at a lower priority (``nice``) so that the sessions' vehicles keep their period;
3. ``wall-clock``: the other ``realtime`` tests (start-up times, detection windows, floods, stalls)
   one at a time, alone, after the other two: their bounds follow the jitter the run measures.

Bytecode: where the environment says PYTHONDONTWRITEBYTECODE (container images often do), every
Python process of the run would compile the project's modules from source again: each pytest
worker its ~110 test modules (~6 s of CPU), each of the hundreds of firmware, plant and CLI
processes the tests start its ~0.3 s. The runner then lets its parts write bytecode, but into a
temporary directory of its own (PYTHONPYCACHEPREFIX), removed at the end: nothing is written
into the tree or left behind (the libraries' modules are compiled into it too, once per run: a
prefix is where Python then looks for all bytecode). An environment that writes bytecode as
usual is left as it is.

Each part's output is printed as it comes (the second's, which would interleave, once it is done);
a summary line per part at the end. The exit status is the first failing part's (0: all passed).
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from typing import NamedTuple

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BACKGROUND_NICE = 5      # the lockstep part's niceness while the client sessions run beside it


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


def part_env(cache_dir: str) -> dict[str, str]:
    """The parts' environment: this one, but with bytecode written to ``cache_dir`` where it says not to write
    bytecode at all (the module docstring)."""
    env = dict(os.environ)
    if env.pop("PYTHONDONTWRITEBYTECODE", ""):
        env["PYTHONPYCACHEPREFIX"] = cache_dir
    return env


def announce(part: Part, cmd: list[str], note: str = "") -> None:
    print(f"== {part.name}: {' '.join(cmd[1:])}{note}", flush=True)


def main(extra: list[str]) -> int:
    with tempfile.TemporaryDirectory(prefix="quadsitl-bytecode-") as cache_dir:
        return run_parts(extra, part_env(cache_dir))


def run_parts(extra: list[str], env: dict[str, str]) -> int:
    walls: dict[str, tuple[int, float]] = {}
    t0 = time.monotonic()
    with tempfile.TemporaryFile(mode="w+") as out:
        cmd = command(CLIENTS, extra)
        announce(CLIENTS, cmd, f" (beside {LOCKSTEP.name}; its output when it is done)")
        clients = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
        try:
            cmd = command(LOCKSTEP, extra)
            announce(LOCKSTEP, cmd, f" (nice {BACKGROUND_NICE})")
            rc = subprocess.run(cmd, cwd=ROOT, env=env, preexec_fn=lambda: os.nice(BACKGROUND_NICE)).returncode
            walls[LOCKSTEP.name] = (rc, time.monotonic() - t0)
            if clients.poll() is None:
                print(f"== waiting for {CLIENTS.name}", flush=True)
            rc = clients.wait()
            walls[CLIENTS.name] = (rc, time.monotonic() - t0)
        finally:
            if clients.poll() is None:           # interrupted: the sessions stop their own vehicles
                clients.terminate()
                clients.wait()
        out.seek(0)
        print(f"== {CLIENTS.name}'s output", flush=True)
        sys.stdout.write(out.read())
    t1 = time.monotonic()
    cmd = command(WALL_CLOCK, extra)
    announce(WALL_CLOCK, cmd, " (alone)")
    walls[WALL_CLOCK.name] = (subprocess.run(cmd, cwd=ROOT, env=env).returncode, time.monotonic() - t1)
    for part in PARTS:
        rc, wall = walls[part.name]
        print(f"== {part.name}: {'passed' if rc == 0 else f'FAILED (exit {rc})'} in {wall:.0f} s", flush=True)
    return next((rc for rc, _ in walls.values() if rc != 0), 0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
