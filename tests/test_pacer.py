"""The in-process real-time engine's round schedule (gcs_tools.pacer), on synthetic time."""
from __future__ import annotations

import pytest

from gcs_tools.pacer import RESYNC_NS, Pacer, PacerCounts

PERIOD = 10_000_000


def test_rounds_on_time_wait_for_their_due_time_and_are_not_late():
    p = Pacer(PERIOD, start_ns=1_000)
    assert p.wait_ns(1_000) == 0                 # round 0 is due at the start
    assert p.finished(1_000 + 300_000) is False
    assert p.wait_ns(1_000 + 300_000) == PERIOD - 300_000
    assert p.finished(1_000 + PERIOD + 250_000) is False
    assert p.due_ns == 1_000 + 2 * PERIOD
    assert p.counts == PacerCounts(rounds=2, late=0, resyncs=0, skipped=0)


def test_a_round_that_ends_after_the_next_is_due_is_late_and_the_next_runs_at_once():
    p = Pacer(PERIOD, start_ns=0)
    p.wait_ns(0)
    assert p.finished(PERIOD + 1) is True        # one nanosecond into the next period
    assert p.wait_ns(PERIOD + 1) == 0            # due already: no sleep
    assert p.finished(PERIOD + 2) is False       # ended before round 2 was due: caught up
    assert p.wait_ns(PERIOD + 2) == PERIOD - 2   # back on the schedule: no time lost or shifted
    assert p.counts == PacerCounts(2, 1, 0, 0)


def test_an_end_exactly_at_the_next_due_time_is_on_time():
    p = Pacer(PERIOD, start_ns=0)
    assert p.finished(PERIOD) is False


def test_a_short_stall_is_caught_up_round_by_round():
    p = Pacer(PERIOD, start_ns=0)
    p.finished(0)
    now = 5 * PERIOD + 7                         # stalled: rounds 1..5 due meanwhile
    caught_up = 0
    while p.wait_ns(now) == 0:
        p.finished(now)
        caught_up += 1
    assert caught_up == 5 and p.due_ns == 6 * PERIOD
    assert p.counts.late == 4 and p.counts.resyncs == 0     # rounds 1..4 ended after their successor was due


def test_a_stall_longer_than_the_resync_bound_skips_ahead_on_the_schedules_own_grid():
    p = Pacer(PERIOD, start_ns=7)
    p.finished(7)
    now = 7 + PERIOD + RESYNC_NS + 3 * PERIOD + 5   # round 1 due at 7 + PERIOD: behind by RESYNC_NS + 3 periods + 5 ns
    passed = RESYNC_NS // PERIOD + 4                # to the first due time not yet past
    assert p.wait_ns(now) == PERIOD - 5             # sleep to it: the phase (7 ns) kept
    assert p.due_ns == 7 + (1 + passed) * PERIOD and (p.due_ns - 7) % PERIOD == 0
    assert p.counts == PacerCounts(1, 0, 1, passed)
    assert p.finished(p.due_ns + 1) is False


def test_just_at_the_resync_bound_is_still_caught_up():
    p = Pacer(PERIOD, start_ns=0)
    assert p.wait_ns(RESYNC_NS) == 0 and p.due_ns == 0 and p.counts.resyncs == 0


@pytest.mark.parametrize("period", [0, -1])
def test_a_period_that_is_not_positive_is_refused(period):
    with pytest.raises(ValueError, match="period must be positive"):
        Pacer(period, 0)
