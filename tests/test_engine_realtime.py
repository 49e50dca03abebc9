"""The in-process engine in real time (gcs_tools.engine.RealTimeFleet): a fleet in one process, paced
to the wall clock. The schedule and its counts on a synthetic clock; the flights against lockstep."""
from __future__ import annotations

import contextlib
import os
import re
import selectors
import signal
import socket
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from conftest import ROOT, SCENARIOS, ensure_stopped
from gcs_tools.engine import FlightFailed, InProcessFlight, RealTimeFleet, VehiclePacing, fly_inprocess, pacing_text
from gcs_tools.inprocess_fleet import STOP_WAIT_S, processes_for, shares
from gcs_tools.pacer import RESYNC_NS, PacerCounts
from gcs_tools.run import inprocess_real_time_note

SCENARIO = SCENARIOS / "default.toml"
DURATION_S = 2.0
PERIOD_NS = 10_000_000            # the default scenario's sample period
SAMPLES = round(DURATION_S * 1e9 / PERIOD_NS)


class SyntheticClock:
    """Wall-clock time that passes only when the engine sleeps or reads the clock (``cost_ns`` per read:
    the work between two reads), and jumps by ``stall_ns`` at the read number ``stall_at``."""

    def __init__(self, cost_ns: int = 0, stall_at: int = -1, stall_ns: int = 0) -> None:
        self.now = 5_000_000_000
        self.cost_ns, self.stall_at, self.stall_ns = cost_ns, stall_at, stall_ns
        self.reads = 0
        self.slept_ns = 0

    def clock(self) -> int:
        self.reads += 1
        self.now += self.cost_ns + (self.stall_ns if self.reads == self.stall_at else 0)
        return self.now

    def sleep(self, s: float) -> None:
        assert s > 0
        ns = round(s * 1e9)
        self.now += ns
        self.slept_ns += ns


def fleet_of(tmp_path, n: int, clock: SyntheticClock) -> RealTimeFleet:
    flights = [InProcessFlight(SCENARIO, str(tmp_path / f"rt-{k}.tlog"), duration_s=DURATION_S, progress_s=1000,
                               instance=k, realtime=True) for k in range(n)]
    return RealTimeFleet(flights, clock.clock, clock.sleep)


@pytest.fixture(scope="module")
def lockstep_logs(tmp_path_factory):
    """Vehicles 1 and 2 of the same scenario, flown in lockstep in process: the reference."""
    d = tmp_path_factory.mktemp("lockstep")
    logs = []
    for k in range(2):
        fly_inprocess(SCENARIO, str(d / f"ls-{k}.tlog"), duration_s=DURATION_S, progress_s=1000, instance=k)
        logs.append((d / f"ls-{k}.tlog").read_bytes())
    return logs


def rt_logs(tmp_path, n: int) -> list[bytes]:
    return [(tmp_path / f"rt-{k}.tlog").read_bytes() for k in range(n)]


# The engine reads the clock once to start its schedule, then four times a round with two vehicles:
# before its wait, after each vehicle's part, at the round's end. Read j of round r (0-based) is
# read number 2 + 4 r + j; the second vehicle's is 4 + 4 r.
def second_vehicles_read(round_: int) -> int:
    return 4 + 4 * round_


def test_a_fleet_on_time_sleeps_the_rest_of_every_period_and_flies_the_lockstep_flights(tmp_path, lockstep_logs):
    c = 100_000                                        # 0.1 ms between reads: 0.4 ms of work a round
    clock = SyntheticClock(cost_ns=c)
    summary = fleet_of(tmp_path, 2, clock).run()
    assert summary.rounds == PacerCounts(SAMPLES, 0, 0, 0)
    assert [v.samples for v in summary.vehicles] == [SAMPLES, SAMPLES]
    assert [v.late for v in summary.vehicles] == [0, 0]
    # round 0 runs at once (due at the start read); round 1 sleeps what round 0 and its own wait read
    # left of the period (P - 5c), every later round P - 4c: the fleet keeps the wall clock
    assert clock.slept_ns == (PERIOD_NS - 5 * c) + (SAMPLES - 2) * (PERIOD_NS - 4 * c)
    assert rt_logs(tmp_path, 2) == lockstep_logs       # simulation time: the same flights, byte for byte



class Interrupted(SyntheticClock):
    """A synthetic clock whose ``sleeps``-th sleep is interrupted (Ctrl-C while the fleet waits)."""

    def __init__(self, sleeps: int) -> None:
        super().__init__(cost_ns=100_000)
        self.sleeps_left = sleeps

    def sleep(self, s: float) -> None:
        self.sleeps_left -= 1
        if self.sleeps_left == 0:
            raise KeyboardInterrupt
        super().sleep(s)


def test_a_fleet_stopped_midway_reports_its_rounds_and_samples_so_far(tmp_path):
    """What a stopped fleet prints (``vehicles 1-2 stopped: ...``) comes from its pacing so far: round 0
    runs at once, rounds 1..9 each after a sleep, and the tenth sleep is interrupted."""
    fleet = fleet_of(tmp_path, 2, Interrupted(sleeps=10))
    assert fleet.pacing() == (PacerCounts(0, 0, 0, 0), [VehiclePacing(0, 0), VehiclePacing(0, 0)])
    with pytest.raises(KeyboardInterrupt):
        fleet.run()
    rounds, vehicles = fleet.pacing()
    assert rounds == PacerCounts(10, 0, 0, 0) and vehicles == [VehiclePacing(10, 0), VehiclePacing(10, 0)]
    assert pacing_text(rounds, vehicles, " (note)") == "late periods 0 of 10 (note), late samples 0 of 20, stalls 0"


def test_a_stall_makes_rounds_late_until_caught_up_and_leaves_the_flights_unchanged(tmp_path, lockstep_logs):
    c, stall, r = 100_000, 35_000_000, 50
    clock = SyntheticClock(cost_ns=c, stall_at=second_vehicles_read(r), stall_ns=stall)
    summary = fleet_of(tmp_path, 2, clock).run()
    # times from round r's due time D: the second vehicle ends at D + 3c + S (35.3 ms, past D + P):
    # late. Rounds r+1 and r+2 run at once, their parts ending at D + 6c + S, 7c + S (past D + 2P) and
    # D + 10c + S, 9c + S (past D + 3P): both late. Round r+3's end at D + 15c + S = 36.5 ms is before
    # D + 4P: caught up, and round r+4 sleeps again.
    assert [v.late for v in summary.vehicles] == [2, 3]
    assert summary.rounds == PacerCounts(SAMPLES, 3, 0, 0)
    assert rt_logs(tmp_path, 2) == lockstep_logs


def test_a_stall_past_the_resync_bound_pauses_the_vehicles_time_instead_of_racing_it(tmp_path, lockstep_logs):
    c, stall, r = 100_000, RESYNC_NS + 300_000_000, 50
    clock = SyntheticClock(cost_ns=c, stall_at=second_vehicles_read(r), stall_ns=stall)
    summary = fleet_of(tmp_path, 2, clock).run()
    # round r+1's wait read comes at D + 5c + S, behind its due time D + P by more than the bound:
    # the schedule skips to its first due time not yet past, ceil((5c + S - P) / P) periods later,
    # instead of racing them
    skipped = -(-(5 * c + stall - PERIOD_NS) // PERIOD_NS)
    assert summary.rounds == PacerCounts(SAMPLES, 1, 1, skipped)
    assert [v.late for v in summary.vehicles] == [0, 1]
    assert rt_logs(tmp_path, 2) == lockstep_logs


def test_vehicles_with_different_sample_periods_are_refused(tmp_path):
    a = InProcessFlight(SCENARIO, str(tmp_path / "a.tlog"), duration_s=0.1, progress_s=1000, realtime=True)
    b = InProcessFlight(SCENARIOS / "x250_step_250hz.toml", str(tmp_path / "b.tlog"), duration_s=0.1,
                        progress_s=1000, instance=1, realtime=True)
    try:
        with pytest.raises(FlightFailed, match="share one sample period"):
            RealTimeFleet([a, b])
    finally:
        a.fw.close()
        b.fw.close()


def test_the_note_says_when_an_inprocess_fleet_did_not_keep_real_time():
    assert inprocess_real_time_note(PacerCounts(1000, 10, 0, 0), 2) is None          # 1 %: kept
    note = inprocess_real_time_note(PacerCounts(1000, 11, 0, 0), 2)
    assert note is not None and "11 of 1000 periods ended after the next was due (1.1 %)" in note
    assert "flights are unchanged" in note and "stall" not in note
    note = inprocess_real_time_note(PacerCounts(1000, 1, 1, 80), 2)                 # any pause is reported
    assert note is not None and f"1 stall longer than {RESYNC_NS / 1e9:g} s paused the vehicles' time (80 periods)" in note
    assert inprocess_real_time_note(PacerCounts(0, 0, 0, 0), 2) is None


def udp_pair() -> tuple[int, list[socket.socket]]:
    """Two consecutive free UDP ports on loopback, bound (the GCS side of two vehicles)."""
    while True:
        a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        a.bind(("127.0.0.1", 0))
        base = a.getsockname()[1]
        b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            b.bind(("127.0.0.1", base + 1))
            return base, [a, b]
        except OSError:
            a.close()
            b.close()


def free_pair() -> int:
    """The first of two consecutive UDP ports free now (for the firmwares' own links)."""
    base, socks = udp_pair()
    for s in socks:
        s.close()
    return base


FLIGHT_S = 4.0


@pytest.mark.realtime
def test_an_inprocess_fleet_flies_in_real_time_with_each_vehicle_on_its_gcs_link(tmp_path):
    """Two vehicles in one process, each with its GCS links: each ground station hears its own
    vehicle's heartbeats and gets an answer to a parameter request (served between the rounds), and
    the 4 s flight takes 4 s of wall clock (late rounds are caught up; the bound is the start-up
    and the machine's jitter, not the rule)."""
    gcs, gcs_socks = udp_pair()
    api, api_socks = udp_pair()
    socks = gcs_socks + api_socks
    try:
        for attempt in range(3):
            fw_gcs, fw_api = free_pair(), free_pair()
            cmd = [sys.executable, "-m", "gcs_tools.cli", "run", "default", "--inprocess", "--realtime",
                   "--instances", "2", "--gcs", "--duration", str(FLIGHT_S), "--log", str(tmp_path / "v.tlog"),
                   "--progress-s", "1000", "--gcs-remote-port", str(gcs), "--api-remote-port", str(api),
                   "--gcs-port", str(fw_gcs), "--api-port", str(fw_api)]
            run = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            try:
                heard = _converse(gcs_socks, fw_gcs, run)
                _, err = run.communicate(timeout=60)
            finally:
                ensure_stopped(run)
            if "Address already in use" not in err:
                break
    finally:
        for s in socks:
            s.close()
    assert run.returncode == 0, err
    for k in range(2):
        assert heard[k]["heartbeats"] >= 2, (k, heard)           # 1 Hz, over ~4 s
        assert heard[k]["param"] == "VEH_PERIOD_US", (k, heard)
    done = next(line for line in err.splitlines() if line.startswith("quadsitl: done:"))
    wall = float(done.split(" s simulated in ")[1].split(" s")[0])
    assert FLIGHT_S - 0.05 <= wall <= FLIGHT_S + 1.0, done
    assert (tmp_path / "v-1.tlog").stat().st_size > 1000 and (tmp_path / "v-2.tlog").stat().st_size > 1000


def _converse(gcs_socks: list[socket.socket], fw_gcs: int, run: subprocess.Popen) -> list[dict]:
    """Listen on each vehicle's GCS port until the run ends: count its heartbeats (system id 1 + k only),
    and once it is heard ask it for one parameter by name."""
    parsers = [mavlink2.MAVLink(None, srcSystem=255, srcComponent=190) for _ in gcs_socks]
    heard: list[dict] = [{"heartbeats": 0, "param": None, "asked": False} for _ in gcs_socks]
    with selectors.DefaultSelector() as sel:
        for k, s in enumerate(gcs_socks):
            sel.register(s, selectors.EVENT_READ, k)
        deadline = time.monotonic() + 60
        while run.poll() is None and time.monotonic() < deadline:
            for key, _ in sel.select(0.2):
                k = key.data
                data = gcs_socks[k].recv(65536)
                for m in parsers[k].parse_buffer(data) or []:
                    if m.get_srcSystem() != 1 + k:
                        continue
                    if m.get_type() == "HEARTBEAT":
                        heard[k]["heartbeats"] += 1
                        if not heard[k]["asked"]:
                            heard[k]["asked"] = True
                            req = mavlink2.MAVLink_param_request_read_message(1 + k, 1, b"VEH_PERIOD_US", -1)
                            gcs_socks[k].sendto(req.pack(parsers[k]), ("127.0.0.1", fw_gcs + k))
                    elif m.get_type() == "PARAM_VALUE":
                        pid = m.param_id
                        heard[k]["param"] = pid.decode() if isinstance(pid, bytes) else pid
    return heard


@pytest.mark.realtime
def test_an_inprocess_fleet_stopped_for_a_second_says_its_time_paused(tmp_path):
    """The whole process stopped (SIGSTOP) for 1 s of a 3 s real-time flight: the schedule restarts
    instead of racing the lost second, the run says so, and the flight is still the lockstep one."""
    log = tmp_path / "rt.tlog"
    cmd = [sys.executable, "-m", "gcs_tools.cli", "run", "default", "--inprocess", "--realtime", "--duration", "3",
           "--log", str(log), "--progress-s", "1000"]
    run = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert run.stderr is not None
        lines = iter(run.stderr.readline, "")
        assert any("in-process, real time" in ln for ln in lines)   # "vehicle 1: ..." once built: flying
        time.sleep(1.0)
        os.kill(run.pid, signal.SIGSTOP)
        time.sleep(1.0)
        os.kill(run.pid, signal.SIGCONT)
        _, err = run.communicate(timeout=60)
    finally:
        ensure_stopped(run)
    assert run.returncode == 0, err
    note = [ln for ln in err.splitlines() if "real time not kept" in ln]
    assert len(note) == 1 and "1 stall longer than" in note[0], err
    reference = tmp_path / "ls.tlog"
    fly_inprocess(SCENARIO, str(reference), duration_s=3.0, progress_s=1000)
    assert log.read_bytes() == reference.read_bytes()


@pytest.mark.parametrize("vehicles, cores, processes", [(1, 2, 1), (8, 2, 1), (9, 2, 2), (16, 2, 2), (40, 2, 2),
                                                         (16, 8, 2), (17, 8, 3), (16, 1, 1)])
def test_a_fleet_takes_a_process_per_eight_vehicles_but_no_more_than_the_cores(vehicles, cores, processes):
    assert processes_for(vehicles, cores) == processes


@pytest.mark.parametrize("vehicles, processes", [(16, 2), (10, 3), (3, 3), (1, 1)])
def test_shares_cover_every_vehicle_once_in_order_and_differ_by_at_most_one(vehicles, processes):
    parts = shares(vehicles, processes)
    assert len(parts) == processes and [k for part in parts for k in part] == list(range(vehicles))
    assert max(map(len, parts)) - min(map(len, parts)) <= 1


def test_a_fleet_in_two_worker_processes_flies_each_vehicle_as_lockstep_does(tmp_path):
    """Nine vehicles (two processes on two cores or more; one process on one core): every log
    byte-identical to the lockstep in-process flight of its instance, the run's counts over all of
    them. Real time paces the flight, but nothing here depends on how well it kept time."""
    n, duration = 9, 1.0
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "run", "default", "--inprocess", "--realtime",
                        "--instances", str(n), "--duration", str(duration), "--log", str(tmp_path / "rt.tlog"),
                        "--progress-s", "1000"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    done = next(line for line in r.stderr.splitlines() if line.startswith("quadsitl: done:"))
    processes = processes_for(n, os.cpu_count() or 1)
    assert (f"{n} vehicles ({processes} processes) in real time" if processes > 1 else f"{n} vehicles in real time") in done
    samples = round(duration * 1e9 / PERIOD_NS)
    assert f" of {n * samples}, stalls" in done
    assert (f"of {processes * samples} (the {processes} processes' periods together), late" if processes > 1
            else f"of {samples}, late") in done
    for k in (0, 4, 5, 8):                       # both ends of both shares
        ref = tmp_path / f"ls-{k}.tlog"
        fly_inprocess(SCENARIO, str(ref), duration_s=duration, progress_s=1000, instance=k)
        assert (tmp_path / f"rt-{k + 1}.tlog").read_bytes() == ref.read_bytes(), k


def test_a_vehicle_whose_gcs_port_is_taken_fails_the_fleet_naming_it_and_leaves_nothing_running(tmp_path):
    """Ten vehicles (two worker processes where there are two cores), vehicle 7's GCS port taken: the
    run exits 1 naming it, and no process of the run (its cmdline names tmp_path) is left."""
    gcs = free_pair()
    while not all(_free(gcs + k) for k in range(20)):     # the ten vehicles' GCS and API link ports
        gcs = free_pair()
    api = gcs + 10
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", gcs + 6))               # vehicle 7's GCS link port
    try:
        r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "run", "default", "--inprocess", "--realtime",
                            "--instances", "10", "--gcs", "--duration", "2", "--log", str(tmp_path / "rt.tlog"),
                            "--gcs-port", str(gcs), "--api-port", str(api), "--gcs-remote-port", str(api),
                            "--api-remote-port", str(api)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    finally:
        taken.close()
    assert r.returncode == 1, r.stderr
    assert (f"error: vehicle 7's GCS links (UDP 127.0.0.1:{gcs + 6} and :{api + 6}): [Errno 98] Address already in use"
            in r.stderr), r.stderr
    left = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split()
    assert not left


def _free(port: int) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


@pytest.mark.parametrize("options, code, said", [
    (["--speed", "2"], 2, "--inprocess cannot take --speed 2 (it flies in real time)"),
    (["--plant-port", "4560"], 2, "--inprocess cannot take --plant-port"),
    (["--instances", "2", "--scenario", "default", "--scenario", "x250_step_250hz"], 2,
     "share one sample period, got 4000 us (x250_step_250hz); 10000 us (default)"),
    (["--instances", "2", "--instance-base", "254"], 2, "error: instance 255: must be 0..254"),
    (["--instances", "0"], 2, "no vehicles (--instances must be at least 1)"),
])
def test_up_inprocess_refuses_what_it_cannot_fly_before_opening_anything(tmp_path, options, code, said):
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "up", "--inprocess", "--duration", "1",
                        "--log-dir", str(tmp_path), "--gcs-port", "0", "--api-port", "0", *options],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == code and said in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not list(tmp_path.iterdir())     # no log, no snapshot begun


TWO_WORKERS = pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="a fleet takes two processes only on two cores")


def _start_nine(tmp_path, duration: str = "30") -> subprocess.Popen:
    """Nine vehicles in real time: two worker processes (vehicles 1-5 and 6-9) under this command."""
    cmd = [sys.executable, "-m", "gcs_tools.cli", "run", "default", "--inprocess", "--realtime", "--instances", "9",
           "--duration", duration, "--log", str(tmp_path / "rt.tlog"), "--progress-s", "1000", "--no-expect"]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _read_until(run: subprocess.Popen, text: str, seen: list[str]) -> None:
    assert run.stderr is not None
    for line in iter(run.stderr.readline, ""):
        seen.append(line)
        if text in line:
            return
    raise AssertionError("".join(seen[-20:]))


@contextlib.contextmanager
def _nine_flying(tmp_path):
    """The nine vehicles flying for a second: (the command, its stderr lines so far, its two
    workers); stopped at the end whatever the test did."""
    run = _start_nine(tmp_path)
    seen: list[str] = []
    try:
        _read_until(run, "vehicle 9: in-process", seen)
        time.sleep(1.0)
        workers = _workers_of(run)
        assert len(workers) == 2, workers
        yield run, seen, workers
    finally:
        ensure_stopped(run)


def _workers_of(run: subprocess.Popen) -> list[int]:
    """The command's worker processes, in the order they were forked."""
    return sorted(int(p) for p in subprocess.run(["pgrep", "-P", str(run.pid)], capture_output=True,
                                                 text=True).stdout.split())


def _stop_and_time(run: subprocess.Popen) -> tuple[str, float]:
    """SIGTERM to the command alone: the rest of its stderr, and how long it took to end."""
    t0 = time.monotonic()
    run.send_signal(signal.SIGTERM)
    _, err = run.communicate(timeout=30)
    return err, time.monotonic() - t0


def _nothing_left(tmp_path) -> list[str]:
    return subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split()


# The two tests below bound nothing but a hang (a stop that did not happen lets the 30 s flight run
# out): they wait on the wall clock, as the client sessions do, and run beside the lockstep part.
@TWO_WORKERS
@pytest.mark.realtime
@pytest.mark.waits
@pytest.mark.parametrize("when", ["building", "flying"])
def test_a_fleet_in_workers_stops_on_a_sigterm_to_its_command_alone(tmp_path, when):
    """SIGTERM to the command only (a supervisor's, `kill PID`; not the terminal's Ctrl-C to the
    whole group): every worker stops, while they build or while they fly, and the run says so."""
    run = _start_nine(tmp_path / when)
    seen: list[str] = []
    try:
        _read_until(run, "vehicle 1: in-process" if when == "building" else "vehicle 9: in-process", seen)
        if when == "flying":
            time.sleep(1.5)
        err, stopped_s = _stop_and_time(run)
    finally:
        ensure_stopped(run)
    assert run.returncode == 130 and "interrupted" in err, "".join(seen) + err
    assert stopped_s < 15.0, stopped_s           # a hang guard: the 30 s flight did not run out
    assert not _nothing_left(tmp_path / when)
    if when == "flying":                         # each worker says how its vehicles kept real time until then
        for label, n in (("vehicles 1-5", 5), ("vehicles 6-9", 4)):
            line = next(ln for ln in err.splitlines() if ln.startswith(f"quadsitl: {label} stopped: late periods"))
            counts = re.search(r"late periods \d+ of (\d+), late samples \d+ of (\d+), stalls \d+$", line)
            assert counts, line
            rounds, samples = int(counts[1]), int(counts[2])
            # every round flies each vehicle one period; the round the stop cut short, some of them
            assert rounds > 0 and n * rounds <= samples <= n * (rounds + 1), line


@TWO_WORKERS
@pytest.mark.realtime
@pytest.mark.waits
def test_a_stop_reaches_a_stopped_worker_too_and_every_vehicle_closes_its_log(tmp_path):
    """One worker SIGSTOPped (a debugger, a job-control stop), then SIGTERM to the command: the
    stopped worker is continued and stops as the other does, every firmware's closing line printed
    (none killed after the stop's wait)."""
    with _nine_flying(tmp_path) as (run, seen, workers):
        os.kill(workers[1], signal.SIGSTOP)
        time.sleep(0.5)
        err, stopped_s = _stop_and_time(run)
    assert run.returncode == 130, err
    assert sum(line.startswith("fc: done:") for line in seen + err.splitlines()) == 9, err
    assert stopped_s < STOP_WAIT_S, stopped_s         # not the kill after the wait
    assert not _nothing_left(tmp_path)


@TWO_WORKERS
@pytest.mark.realtime
@pytest.mark.waits
@pytest.mark.parametrize("sig, why", [(signal.SIGKILL, "died (exit -9)"),
                                      (signal.SIGTERM, "was stopped by a signal to it")])
def test_a_worker_that_dies_or_is_stopped_alone_fails_the_fleet_at_once_naming_its_vehicles(tmp_path, sig, why):
    """A worker killed, or sent SIGTERM by itself (the command was not: it is no interruption of
    the fleet's), fails the fleet (exit 1), naming the worker's vehicles; the other worker stops too."""
    with _nine_flying(tmp_path) as (run, _, workers):
        os.kill(workers[1], sig)       # the second: vehicles 6-9
        t0 = time.monotonic()
        _, err = run.communicate(timeout=30)
        failed_s = time.monotonic() - t0
    assert run.returncode == 1, err
    assert f"error: the worker process of vehicles 6-9 {why}" in err, err
    assert failed_s < 15.0, failed_s
    assert not _nothing_left(tmp_path)
