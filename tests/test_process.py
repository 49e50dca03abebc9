"""simlink.process: the statistics percentiles and SIGTERM as one clean stop."""
import math
import random
from fractions import Fraction

from simlink.process import done_text, percentiles_us, slow_tail


def nearest_rank(values, q):
    """The nearest-rank percentile: the smallest value with at least q of the values at or below it."""
    v = sorted(values)
    return v[max(1, math.ceil(Fraction(q) * len(v))) - 1]


def test_percentiles_1_to_100_are_the_ranks():
    p = percentiles_us("x", [k * 1000 for k in range(1, 101)])      # 1..100 us, in ns
    assert p == {"x_p50": 50.0, "x_p99": 99.0, "x_p999": 100.0, "x_max": 100.0}
    p = percentiles_us("x", [k * 1000 for k in range(1, 2001)])     # 1..2000 us: p99.9 = 1998
    assert (p["x_p99"], p["x_p999"], p["x_max"]) == (1980.0, 1998.0, 2000.0)


def test_percentiles_match_the_nearest_rank_definition():
    rng = random.Random(7)
    for n in (1, 2, 3, 7, 10, 99, 100, 101, 1000, 12345):
        values = [rng.randrange(0, 10**7) for _ in range(n)]
        p = percentiles_us("t", iter(values))                         # any iterable (a deque, a generator)
        for key, q in (("p50", "1/2"), ("p99", "99/100"), ("p999", "999/1000"), ("max", 1)):
            assert p[f"t_{key}"] == nearest_rank(values, q) / 1e3, (n, key)


def test_percentiles_of_nothing_are_zero():
    assert percentiles_us("e", []) == {"e_p50": 0.0, "e_p99": 0.0, "e_p999": 0.0, "e_max": 0.0}


def test_the_slow_tail_counts_values_above_each_bound():
    values_ns = [100_000] * 50 + [600_000, 1_500_000, 1_500_000, 2_000_000, 7_000_000]
    assert slow_tail("c", values_ns) == {"c_over_500us": 5, "c_over_1000us": 4, "c_over_2000us": 1,
                                         "c_over_5000us": 1}
    assert slow_tail("c", []) == {"c_over_500us": 0, "c_over_1000us": 0, "c_over_2000us": 0, "c_over_5000us": 0}


# -- SIGTERM (and Ctrl-C) as one clean stop ------------------------------------------------------------
import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402

import pytest  # noqa: E402

from conftest import ensure_stopped  # noqa: E402

CHILD = r"""
import sys, time
from simlink.process import Terminate, stop_on_sigterm, stopping
stop_on_sigterm()
try:
    print("READY", flush=True)            # in the try: a signal right after it is the loop's to handle
    if "--normal-end" in sys.argv:
        time.sleep(0.2)
    else:
        while True:
            time.sleep(0.01)
except Terminate as exc:
    sys.stderr.write(f"stopped by {exc}\n")
except KeyboardInterrupt:
    sys.stderr.write("interrupted\n")
finally:
    if "--normal-end" in sys.argv:
        stopping()
    print("CLEANUP", flush=True)          # the parent signals again now, while the cleanup runs
    sys.stdin.readline()                  # ... and tells us when it has
    data = list(range(300_000, 0, -1))
    for _ in range(5):
        sorted(data)                      # a slow summary, as the firmware's 100 000-sample statistics
    sys.stderr.write("done: summary\n")
"""


def _child(*argv: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", CHILD, *argv], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("first", [signal.SIGTERM, signal.SIGINT])
def test_second_signal_during_cleanup_is_ignored(first):
    """kill -- -PGID: the shell gets SIGTERM, then its parent sends one more while it closes."""
    proc = _child()
    try:
        assert proc.stdout.readline().strip() == "READY"
        proc.send_signal(first)
        assert proc.stdout.readline().strip() == "CLEANUP"
        for _ in range(3):
            proc.send_signal(signal.SIGTERM)
        proc.send_signal(signal.SIGINT)
        os.kill(proc.pid, 0)                        # still alive: the signals were handled, not fatal
        _, err = proc.communicate("go\n", timeout=60)
    finally:
        ensure_stopped(proc)
    assert proc.returncode == 0, err
    assert "Traceback" not in err, err
    assert err.count("done: summary") == 1
    assert err.count("stopped by SIGTERM" if first == signal.SIGTERM else "interrupted") == 1


def test_sigterm_after_stopping_began_is_ignored():
    """A normal end that has begun closing (stopping()) is not cut short by a first, late SIGTERM."""
    proc = _child("--normal-end")
    try:
        assert proc.stdout.readline().strip() == "READY"
        assert proc.stdout.readline().strip() == "CLEANUP"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate("go\n", timeout=60)
    finally:
        ensure_stopped(proc)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "stopped by" not in err, err
    assert err.count("done: summary") == 1


def _ignored_by_the_kernel(pid: int) -> set[int]:
    """The signals whose disposition is SIG_IGN in process ``pid`` (its /proc status mask)."""
    with open(f"/proc/{pid}/status") as f:
        mask = int(next(line for line in f if line.startswith("SigIgn:")).split()[1], 16)
    return {n for n in range(1, 65) if mask >> (n - 1) & 1}


@pytest.mark.parametrize("how", ["signal", "normal-end"])
def test_once_stopping_the_kernel_ignores_sigterm_and_sigint(how):
    """Not only the Python handler: the interpreter removes its handlers while it shuts down, and a
    launcher's SIGTERM arriving then (after the child's summary) used to kill it with -15."""
    proc = _child(*(["--normal-end"] if how == "normal-end" else []))
    try:
        assert proc.stdout.readline().strip() == "READY"
        assert not {signal.SIGTERM, signal.SIGINT} & _ignored_by_the_kernel(proc.pid)
        if how == "signal":
            proc.send_signal(signal.SIGTERM)
        assert proc.stdout.readline().strip() == "CLEANUP"
        assert {signal.SIGTERM, signal.SIGINT} <= _ignored_by_the_kernel(proc.pid)
        _, err = proc.communicate("go\n", timeout=60)
    finally:
        ensure_stopped(proc)
    assert proc.returncode == 0, err


def test_restore_handlers_undoes_stop_on_sigterm_and_stopping_for_a_caller_that_goes_on():
    """A command's main called in a process that goes on (a test) leaves no SIG_IGN behind for the
    children it starts later (SIG_IGN is inherited across exec)."""
    from simlink.process import restore_handlers, stop_on_sigterm, stopping
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    kernel_before = {signal.SIGTERM, signal.SIGINT} & _ignored_by_the_kernel(os.getpid())   # a nohup'd run ignores SIGINT
    old = stop_on_sigterm()
    try:
        assert old == before
        stopping()
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN == signal.getsignal(signal.SIGINT)
    finally:
        restore_handlers(old)
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before
    assert {signal.SIGTERM, signal.SIGINT} & _ignored_by_the_kernel(os.getpid()) == kernel_before   # as it was


def test_a_sigterm_inside_a_gcs_fault_barrier_still_stops_the_process():
    """The GCS links count a handler's fault and fly on (``except Exception``); the stop that SIGTERM
    raises in the middle of one must pass through: the signal is spent once raised (later ones are
    ignored), so swallowed it would leave the process flying."""
    from fc_firmware.mavlink.gcs_links import GcsLinks
    from simlink.process import Terminate, restore_handlers, stop_on_sigterm

    class Protocol:
        def telemetry(self, now_us):
            os.kill(os.getpid(), signal.SIGTERM)      # arrives while the links are sending
            return []

    links = GcsLinks(Protocol(), lambda text: None)   # type: ignore[arg-type]
    links.links.append(object())                       # type: ignore[arg-type]  (a link: telemetry is sent)
    old = stop_on_sigterm()
    try:
        with pytest.raises(Terminate):
            links.send_telemetry(0)
        assert links.faults == 0
    finally:
        restore_handlers(old)


def test_the_closing_line_names_the_vehicle_only_when_given_and_keeps_its_fields_parseable():
    stats = {"iterations": 200, "compute_us_mean": 110.04, "sched": "normal"}
    assert done_text(stats) == "done: iterations=200, compute_us_mean=110, sched=normal"
    line = done_text(stats, 2)
    assert line == "done: vehicle=2, iterations=200, compute_us_mean=110, sched=normal"
    fields = dict(item.split("=", 1) for item in line.removeprefix("done: ").split(", "))
    assert fields == {"vehicle": "2", "iterations": "200", "compute_us_mean": "110", "sched": "normal"}

