"""The real-time plant's wait to each deadline (sitl_plant.realtime_wait): on the socket, then one short
sleep, never polled; checked on synthetic time (a fake clock and a fake link)."""
import argparse
from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_plant import main as plant_main
from sitl_plant import scenario as scenario_mod
from sitl_plant.realtime_wait import FINE_WAIT_NS, WaitKind, next_wait

POLL_COST_NS = 5_000          # what a read that does not wait costs on the fake clock


def test_a_long_wait_is_on_the_socket_to_the_fine_margin_then_slept_to_the_deadline():
    assert next_wait(9_000_000) == (WaitKind.SOCKET, 9_000_000 - FINE_WAIT_NS)
    assert next_wait(FINE_WAIT_NS) == (WaitKind.SLEEP, FINE_WAIT_NS)
    assert next_wait(1) == (WaitKind.SLEEP, 1)


@pytest.mark.parametrize("remaining_ns", [0, -1, -20_000_000])
def test_the_deadline_reached_or_passed_is_a_step(remaining_ns):
    assert next_wait(remaining_ns).kind is WaitKind.STEP


def test_the_waits_of_a_period_end_at_the_deadline_with_two_wake_ups():
    """Followed from a full period with nothing arriving: the waits add up to the deadline exactly, in
    two wake-ups."""
    for period_ns in (10_000_000, 4_000_000, FINE_WAIT_NS, 1_000_000):
        now, sleeps = 0, 0
        while (w := next_wait(period_ns - now)).kind is not WaitKind.STEP:
            assert w.ns > 0
            now += w.ns
            sleeps += 1
        assert now == period_ns
        assert sleeps == (2 if period_ns > FINE_WAIT_NS else 1)


class FakeClock:
    def __init__(self) -> None:
        self.ns = 1_000_000_000
        self.sleeps = 0

    def monotonic_ns(self) -> int:
        return self.ns

    def monotonic(self) -> float:
        return self.ns / 1e9

    def perf_counter_ns(self) -> int:
        return self.ns

    def sleep(self, s: float) -> None:
        self.sleeps += 1
        self.ns += round(s * 1e9)


class FakeFirmware:
    """The plant's link: answers each sample ``answer_after_ns`` after it was sent."""

    def __init__(self, clock: FakeClock, answer_after_ns: int) -> None:
        self.clock = clock
        self.answer_after_ns = answer_after_ns
        self.queue: list[tuple[int, object]] = []      # (arrival, message)
        self.sent_ns: list[int] = []
        self.waits_on_socket = 0
        self.reads = 0

    def send(self, *msgs) -> None:
        for m in msgs:
            if m.get_type() == "HIL_STATE_QUATERNION":
                self.sent_ns.append(self.clock.ns)
                answer = mavlink2.MAVLink_hil_actuator_controls_message(m.time_usec, [0.5] * 4 + [0.0] * 12, 1, 0)
                self.queue.append((self.clock.ns + self.answer_after_ns, answer))

    def receive(self, timeout_s, spin_s: float = 0.0) -> list:
        self.reads += 1
        if timeout_s:            # a wait on the socket: woken by the next arrival, or at its timeout
            self.waits_on_socket += 1
            first = min((t for t, _ in self.queue), default=None)
            end = self.clock.ns + round(timeout_s * 1e9)
            self.clock.ns = end if first is None or first > end else max(first, self.clock.ns)
        else:
            self.clock.ns += POLL_COST_NS
        ready = [m for t, m in self.queue if t <= self.clock.ns]
        self.queue = [(t, m) for t, m in self.queue if t > self.clock.ns]
        return ready


def fly_realtime(monkeypatch, answer_after_ns: int, duration_s: float = 0.2):
    clock = FakeClock()
    monkeypatch.setattr(plant_main, "time", SimpleNamespace(
        monotonic_ns=clock.monotonic_ns, monotonic=clock.monotonic, perf_counter_ns=clock.perf_counter_ns,
        sleep=clock.sleep))
    ap = argparse.ArgumentParser()
    plant_main.add_arguments(ap)
    args = ap.parse_args(["default", "--realtime", "--duration", str(duration_s)])
    sc = scenario_mod.load(scenario_mod.resolve(args.scenario))
    proc = plant_main.PlantProcess(sc, args)
    link = FakeFirmware(clock, answer_after_ns)
    proc.run_realtime(link)
    return proc, link, clock, sc.sample_period_us * 1000


@pytest.mark.parametrize("answer_after_ns", [300_000, 5_000_000, 9_000_000])
def test_a_real_time_period_is_waited_never_polled(monkeypatch, answer_after_ns):
    proc, link, clock, period_ns = fly_realtime(monkeypatch, answer_after_ns)
    periods = len(link.sent_ns)
    assert periods == 20
    assert proc.missed_commands == 0                 # every answer before its deadline was taken
    assert clock.sleeps <= periods                   # one short sleep a period
    assert link.waits_on_socket <= 2 * periods       # the answer, then the socket wait's end
    polls = link.reads - link.waits_on_socket
    assert polls <= periods                          # one read without waiting a period: after the sleep
    start = link.sent_ns[0]
    late = [t - (start + k * period_ns) for k, t in enumerate(link.sent_ns)]
    assert 0 <= min(late) and max(late) <= POLL_COST_NS   # each sample at its deadline (after the read)


def test_an_answer_after_the_deadline_is_a_missed_command(monkeypatch):
    proc, link, _, _ = fly_realtime(monkeypatch, answer_after_ns=12_000_000, duration_s=0.1)
    assert proc.missed_commands == len(link.sent_ns)
