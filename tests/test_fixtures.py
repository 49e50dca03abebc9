"""The ground-station fixtures' own behaviour: a started vehicle is seen up as soon as it says so."""
from __future__ import annotations

import subprocess
import sys

import pytest

from gcs_fixtures import BOOTED, EXITED, HUNG, boot_outcome

GUARD_S = 30.0      # a hang guard: each outcome is known within milliseconds


def _up_like(code: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


@pytest.mark.parametrize("code, outcome", [
    # the firmware's first status line and up's own line in one read, then silence
    ("import sys; sys.stdout.write('t=   0.00 s\\nvehicle 1: GCS udpin:127.0.0.1:1\\n'); sys.stdout.flush(); "
     "sys.stdin.readline()", BOOTED),
    # the line split over two writes
    ("import sys, time; sys.stdout.write('vehi'); sys.stdout.flush(); time.sleep(0.05); "
     "sys.stdout.write('cle 1: GCS\\n'); sys.stdout.flush(); sys.stdin.readline()", BOOTED),
    ("import sys; print('error: address in use', flush=True); sys.exit(1)", EXITED),
    ("import sys; print('t=   0.00 s', flush=True); sys.stdin.readline()", HUNG),
])
def test_a_vehicle_is_seen_up_as_soon_as_its_line_is_there(code, outcome):
    proc = _up_like(code)
    try:
        assert boot_outcome(proc, timeout_s=GUARD_S if outcome != HUNG else 1.0) == outcome
    finally:
        proc.kill()
        proc.wait()
