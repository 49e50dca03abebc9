"""The test suite as CI runs it: three pytest runs that split the tests not marked ``slow`` by marker.

    python3 tests/run_suite.py [pytest options, e.g. --durations=25]

1. ``lockstep``: the lockstep and synthetic-time tests on both cores (pytest-xdist, ``-n 2 --dist
   loadgroup``: a module's tests that share a module-scoped flight stay on one worker; the longest
   modules first, ``tests/conftest.py``'s LONG_FIRST);
2. ``clients``: the ``realtime`` tests marked ``waits``, four at a time. Each is a client session
   (MAVSDK, MAVProxy, pymavlink) against its own 1x vehicle in its own network namespace; it mostly
   waits on the wall clock and its bounds are mission and timeout bounds of tens of seconds;
3. ``wall-clock``: the other ``realtime`` tests (start-up times, detection windows, floods, stalls)
   one at a time, alone: their bounds follow the jitter the run measures.

One after the other: run beside the first part, the second saved no time (measured: the lockstep
part took as much longer as the client sessions took, the sessions' vehicles and MAVSDK servers use
about half a core), so each part has the machine to itself. A summary line per part at the end;
every part runs whatever the one before gave, and the exit status is the first failing part's
(0: all passed).
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from typing import NamedTuple

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Part(NamedTuple):
    name: str
    marks: str               # pytest -m expression
    options: tuple[str, ...]


LOCKSTEP = Part("lockstep", "not slow and not realtime", ("-n", "2", "--dist", "loadgroup"))
CLIENTS = Part("clients", "realtime and waits and not slow", ("-n", "4", "--dist", "worksteal"))
WALL_CLOCK = Part("wall-clock", "realtime and not waits and not slow", ())
PARTS = (LOCKSTEP, CLIENTS, WALL_CLOCK)


def command(part: Part, extra: list[str]) -> list[str]:
    return [sys.executable, "-m", "pytest", "-m", part.marks, "-q", *part.options, *extra]


def main(extra: list[str]) -> int:
    results: list[tuple[Part, int, float]] = []
    for part in PARTS:
        cmd = command(part, extra)
        print(f"== {part.name}: {' '.join(cmd[1:])}", flush=True)
        t0 = time.monotonic()
        rc = subprocess.run(cmd, cwd=ROOT).returncode
        results.append((part, rc, time.monotonic() - t0))
    for part, rc, wall in results:
        print(f"== {part.name}: {'passed' if rc == 0 else f'FAILED (exit {rc})'} in {wall:.0f} s", flush=True)
    return next((rc for _, rc, _ in results if rc != 0), 0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
